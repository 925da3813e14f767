//! [`CanNode`]: the simulated robot's drives and boom board answering the controller's frames.

use std::fmt;

use footfall_hal::bus::{StampedReceive, switch_drive};
use footfall_hal::drives::client::DriveFrame;
use footfall_hal::protocol::ids::Node;
use footfall_hal::protocol::schedule::CYCLE_PERIOD_US;
use footfall_hal::protocol::{
    BoomFeedbackRepr, CommandRepr, DriveFeedbackRepr, EmergencyStopRepr, ErrorCode, HeartbeatRepr,
    JointCommand, Message, NodeState, RawFrame, emergency_stop_of,
};
use footfall_hal::robot::{Boom, FootContacts, JointEncoders, JointMotors};
use footfall_hal::types::{Joint, JointTorques, Leg, Topology};

use crate::robot::SimRobot;
use crate::world::WorldError;

use super::drives::{Heard, SimDrives};
use footfall_hal::drives::description::{DescriptionError, Drive, FootSwitches, RobotBus};
use footfall_hal::types::JointState;

use super::*;

/// The simulated robot's drives and boom board on a CAN bus (or two: a drive hears and sends on
/// its own bus, [`StampedReceive::received_bus`] and [`StampedReceive::transmit_on`]).
pub struct CanNode<C: StampedReceive> {
    can: C,
    sim: SimRobot,
    config: NodeConfig,
    topology: Topology,
    control_period_us: u64,
    periods_since_command: u32,
    timed_out: bool,
    torque_on: bool,
    emergency_stop: Option<EmergencyStopRepr>,
    // The tool's CLEAR took the e-stop off: limp until a torque-off COMMAND, as after the
    // watchdog.
    cleared: bool,
    silent_drives: [bool; 4],
    silent_boom: bool,
    heartbeat_sequence: u8,
    // Per drive, the node's heartbeat count when it last restarted: its sequence counts from
    // there (a drive restarted with `reboot_drive`).
    heartbeat_base: [u8; 4],
    last_heartbeat_us: Option<u64>,
    reset: Option<TrialReset>,
    holding: bool,
    torque_off_periods: u32,
    stats: NodeStats,
    // The robot's drives; `drives` is Some when some joint is not a Footfall drive.
    robot: RobotBus,
    drives: Option<SimDrives>,
    // With `drives`: the Footfall drives' torques of the last COMMAND (None: off), and which
    // joints have had their frame of this cycle.
    footfall_torques: [Option<f32>; 4],
    cycle_marks: [bool; 4],
}

impl<C: StampedReceive> CanNode<C> {
    /// The nodes of `sim` on `can`; torque off until the first COMMAND.
    pub fn new(can: C, sim: SimRobot, config: NodeConfig) -> Self {
        let topology = sim.topology();
        let period_s = sim.world().config().control_period_s;
        // The protocol's cycle is 1 ms; a world with another period keeps its own.
        let control_period_us = match (period_s * 1.0e6).round() {
            us if us.is_finite() && us >= 1.0 => us as u64,
            _ => u64::from(CYCLE_PERIOD_US),
        };
        CanNode {
            can,
            sim,
            config,
            topology,
            control_period_us,
            periods_since_command: 0,
            timed_out: false,
            torque_on: false,
            emergency_stop: None,
            cleared: false,
            silent_drives: [false; 4],
            silent_boom: false,
            heartbeat_sequence: 0,
            heartbeat_base: [0; 4],
            last_heartbeat_us: None,
            reset: None,
            holding: false,
            torque_off_periods: 0,
            stats: NodeStats::default(),
            robot: RobotBus::builtin(topology),
            drives: None,
            footfall_torques: [None; 4],
            cycle_marks: [false; 4],
        }
    }

    /// Plays the drives of `robot` (a bus description) instead of Footfall's own: ODrive axes
    /// and MIT actuators where it says so ([`drives`]), the boom board with the foot switches
    /// if it reads them. The description must be of this robot's joints.
    pub fn with_robot_bus(mut self, robot: RobotBus) -> Result<Self, DescriptionError> {
        robot.validate()?;
        if robot.topology != self.topology {
            return Err(DescriptionError::Buses { count: 0 });
        }
        self.robot = robot;
        self.drives = (!robot.all_footfall()).then(|| SimDrives::new(robot));
        Ok(self)
    }

    /// Sends what every drive and the boom board last said, for states now, each in its own
    /// protocol: a robot put in a new state between trials, read as it stands (the answers of
    /// the rest's last cycle).
    pub fn announce(&mut self) -> Result<(), NodeError<C::Error>> {
        let states = self.joint_states();
        let mut frames = Vec::new();
        if let Some(drives) = &self.drives {
            drives.estimates(|j| states[j.index()], &self.silent_drives, &mut frames);
            drives.replies(|j| states[j.index()], &mut frames);
        }
        for frame in frames {
            self.send_drive(frame)?;
        }
        for &joint in self.topology.joints() {
            let Some(state) = states[joint.index()] else {
                continue;
            };
            if self.robot.joint(joint).drive != Drive::Footfall {
                continue;
            }
            let leg = joint.leg();
            let foot_switch = switch_drive(self.topology, leg) == joint
                && self.sim.read_contact(leg).is_ok_and(|s| s.value);
            match DriveFeedbackRepr::from_state(state, foot_switch, false) {
                Ok(feedback) => self.send(Message::DriveFeedback { joint, feedback })?,
                Err(_) => self.stats.unencodable += 1,
            }
        }
        self.send_boom()
    }

    /// The simulated ODrive and MIT drives, if the robot has any.
    pub fn drives(&self) -> Option<&SimDrives> {
        self.drives.as_ref()
    }

    /// The simulated ODrive and MIT drives, mutably (a test puts an axis in a state: an e-stop
    /// of its own, a procedure).
    pub fn drives_mut(&mut self) -> Option<&mut SimDrives> {
        self.drives.as_mut()
    }

    // The state of each joint now, `None` for a joint absent or silent.
    fn joint_states(&mut self) -> [Option<JointState>; 4] {
        let mut states = [None; 4];
        for &joint in self.topology.joints() {
            if !self.silent_drives[joint.index()] {
                states[joint.index()] = self.sim.read_joint(joint).ok().map(|s| s.value);
            }
        }
        states
    }

    // A frame for the ODrive or MIT drives: handled, its replies sent; true if it was theirs.
    fn on_drive_frame(&mut self, frame: &C::Frame) -> Result<bool, NodeError<C::Error>> {
        let Ok(raw) = RawFrame::from_can(frame) else {
            return Ok(false);
        };
        let states = self.joint_states();
        let mut replies = Vec::new();
        let Some(drives) = self.drives.as_mut() else {
            return Ok(false);
        };
        let heard = drives.hear(
            self.can.received_bus(),
            raw.raw_id(),
            raw.data(),
            |j| states[j.index()],
            &mut replies,
        );
        for reply in replies {
            self.send_drive(reply)?;
        }
        match heard {
            Heard::NotOurs => return Ok(false),
            Heard::Malformed => self.stats.malformed += 1,
            Heard::Drive { joint, cycle } => {
                self.cycle_marks[joint.index()] |= cycle;
                // A torque taken on arrival, as a drive does.
                self.apply_torques();
            }
        }
        Ok(true)
    }

    // With drives of other kinds: the cycle is complete when every joint has had its frame
    // (lockstep advances then).
    fn cycle_complete(&self) -> bool {
        self.topology
            .joints()
            .iter()
            .all(|j| self.cycle_marks[j.index()])
    }

    // With drives of other kinds: every joint's torque now, from the Footfall drives' last
    // COMMAND and the other drives' state.
    fn apply_torques(&mut self) {
        let Some(drives) = &self.drives else {
            return;
        };
        let mut torques = JointTorques::default();
        let mut on = false;
        for &joint in self.topology.joints() {
            let t = match self.robot.joint(joint).drive {
                Drive::Footfall => self.footfall_torques[joint.index()],
                Drive::ODrive { .. } | Drive::Mit { .. } => self
                    .sim
                    .read_joint(joint)
                    .ok()
                    .and_then(|s| drives.joint_torque(joint, s.value)),
            };
            if let Some(t) = t {
                on = true;
                torques.set(joint, t);
            }
        }
        self.torque_on = on && self.sim.set_torques(&torques).is_ok();
        if !self.torque_on {
            let _ = self.sim.torque_off();
        }
        // A torque starts the trial: the robot is let go.
        self.holding &= !self.torque_on;
    }

    /// Restarts trials as `reset` says; the robot starts on its initial step, held until the
    /// first torque COMMAND.
    pub fn with_trial_reset(mut self, reset: TrialReset) -> Result<Self, WorldError> {
        self.sim.set_state(reset.initial)?;
        self.holding = true;
        self.reset = Some(reset);
        Ok(self)
    }

    /// Whether the robot is held on its initial step, waiting for a trial to start.
    pub fn is_holding(&self) -> bool {
        self.holding
    }

    /// Drains received frames (at most [`NodeConfig::max_frames_per_poll`]) and answers each
    /// COMMAND; in lockstep, advances the simulation one period after each. Returns the number
    /// of COMMANDs handled.
    pub fn poll(&mut self) -> Result<u32, NodeError<C::Error>> {
        let mut commands = 0;
        for _ in 0..self.config.max_frames_per_poll {
            let frame = match self.can.receive() {
                Ok(frame) => frame,
                Err(nb::Error::WouldBlock) => break,
                Err(nb::Error::Other(e)) => {
                    self.stats.receive_errors += 1;
                    return Err(NodeError::Can(e));
                }
            };
            let message = Message::from_can(&frame);
            match message {
                Ok(Message::Command(command)) if self.drives.is_some() => {
                    self.on_command(&command)?;
                    commands += self.end_of_frame()?;
                }
                Ok(Message::Command(command)) => {
                    self.on_command(&command)?;
                    commands += 1;
                    if self.config.pacing == Pacing::Lockstep {
                        self.advance()?;
                    }
                }
                Ok(Message::EmergencyStop(stop)) => {
                    self.emergency_stop.get_or_insert(stop);
                    self.remove_torque();
                }
                // The operator's clear, from the tool only (docs/protocol.md, "CLEAR").
                Ok(Message::Clear(clear))
                    if clear.source == Node::Tool
                        && clear.emergency_stop
                        && self.emergency_stop.is_some() =>
                {
                    self.emergency_stop = None;
                    self.cleared = true;
                }
                // Feedback and heartbeats of other nodes, blob traffic: not for the drives.
                Ok(_) => {}
                Err(_) => {
                    // Any frame on the e-stop's identifier stops the drives, malformed or not.
                    if let Some(stop) = emergency_stop_of(&frame) {
                        self.stats.malformed += 1;
                        self.emergency_stop.get_or_insert(stop);
                        self.remove_torque();
                    } else if self.on_drive_frame(&frame)? {
                        commands += self.end_of_frame()?;
                    } else {
                        self.stats.malformed += 1;
                    }
                }
            }
        }
        Ok(commands)
    }

    // With drives of other kinds, after a frame: 1 if it completed the cycle (lockstep advances
    // then), else 0.
    fn end_of_frame(&mut self) -> Result<u32, NodeError<C::Error>> {
        if !self.cycle_complete() {
            return Ok(0);
        }
        self.cycle_marks = [false; 4];
        if self.config.pacing == Pacing::Lockstep {
            self.advance()?;
        }
        Ok(1)
    }

    /// Advances the simulation one control period with the torques held, runs the drive
    /// watchdog and sends the heartbeats that are due (in simulated time).
    pub fn advance(&mut self) -> Result<(), NodeError<C::Error>> {
        if self.drives.is_some() {
            self.start_period()?;
        }
        self.periods_since_command = self.periods_since_command.saturating_add(1);
        if self.periods_since_command >= self.config.watchdog_periods && !self.timed_out {
            self.timed_out = true;
            self.remove_torque();
        }
        if let Some(drives) = self.drives.as_mut() {
            drives.advance(self.config.watchdog_periods);
            // The drives' torques for this period (a MIT drive's PD on the state now).
            self.apply_torques();
        }
        match &self.drives {
            _ if self.holding => {}
            // A MIT drive's PD law at its own rate: every substep, on the true state.
            Some(drives) if self.torque_on && drives.any_motor_mode() => self
                .sim
                .step_with_servo(|joint, state| {
                    drives
                        .in_motor_mode(joint)
                        .then(|| drives.joint_torque(joint, state))
                        .flatten()
                        .map(f64::from)
                })
                .map_err(NodeError::Sim)?,
            _ => self.sim.step().map_err(NodeError::Sim)?,
        }
        self.stats.periods += 1;
        self.torque_off_periods = if self.torque_on {
            0
        } else {
            self.torque_off_periods.saturating_add(1)
        };
        if let Some(reset) = &self.reset
            && !self.holding
            && self.torque_off_periods >= reset.after_torque_off_periods
        {
            self.sim.set_state(reset.initial).map_err(NodeError::Sim)?;
            self.holding = true;
            self.stats.resets += 1;
        }
        let now_us = self.node_time_us();
        let due = self.last_heartbeat_us.is_none_or(|last| {
            now_us.saturating_sub(last) >= u64::from(self.config.heartbeat_period_us)
        });
        if due {
            self.last_heartbeat_us = Some(now_us);
            self.send_heartbeats()?;
        }
        Ok(())
    }

    // With drives of other kinds, at the start of a period: the ODrive axes' estimates (cyclic,
    // one a period), and with no Footfall drive (no COMMAND to answer) the boom board's
    // feedback on its own clock.
    fn start_period(&mut self) -> Result<(), NodeError<C::Error>> {
        let states = self.joint_states();
        let mut frames = Vec::new();
        if let Some(drives) = &self.drives {
            drives.estimates(|j| states[j.index()], &self.silent_drives, &mut frames);
        }
        for frame in frames {
            self.send_drive(frame)?;
        }
        let divider = u64::from(self.config.boom_divider.max(1));
        if !self.robot.any_footfall() && self.stats.periods.is_multiple_of(divider) {
            self.send_boom()?;
        }
        Ok(())
    }

    fn send_boom(&mut self) -> Result<(), NodeError<C::Error>> {
        if self.silent_boom {
            return Ok(());
        }
        let Ok(hip) = self.sim.read_hip() else {
            return Ok(());
        };
        let switches = match self.robot.foot_switches {
            FootSwitches::Drives => None,
            FootSwitches::Boom => Some(
                [Leg::Left, Leg::Right]
                    .map(|leg| self.sim.read_contact(leg).is_ok_and(|s| s.value)),
            ),
        };
        match BoomFeedbackRepr::from_hip(hip.value) {
            Ok(boom) => self.send(Message::BoomFeedback(BoomFeedbackRepr {
                foot_switches: switches,
                ..boom
            })),
            Err(_) => {
                self.stats.unencodable += 1;
                Ok(())
            }
        }
    }

    /// Sample, then apply (`docs/protocol.md`): the feedback of the state now, then the torques.
    fn on_command(&mut self, command: &CommandRepr) -> Result<(), NodeError<C::Error>> {
        let cycle = self.stats.commands;
        self.stats.commands += 1;
        self.periods_since_command = 0;
        // After its watchdog removed torque a drive applies torque again only once a COMMAND
        // has said torque-off: the torques a controller queued before a jammed bus cleared
        // are old, and must not reach the joints (docs/protocol.md, "Drive watchdog").
        // The same after an operator's clear of an e-stop.
        if command.is_torque_off() {
            self.timed_out = false;
            self.cleared = false;
        }
        let limp = self.emergency_stop.is_some() || self.timed_out || self.cleared;
        for &joint in self.topology.joints() {
            if self.silent_drives[joint.index()] || self.robot.joint(joint).drive != Drive::Footfall
            {
                continue;
            }
            let Ok(state) = self.sim.read_joint(joint) else {
                continue;
            };
            let leg = joint.leg();
            let foot_switch = switch_drive(self.topology, leg) == joint
                && self.sim.read_contact(leg).is_ok_and(|s| s.value);
            match DriveFeedbackRepr::from_state(state.value, foot_switch, limp) {
                Ok(feedback) => self.send(Message::DriveFeedback { joint, feedback })?,
                Err(_) => self.stats.unencodable += 1,
            }
        }
        let divider = u64::from(self.config.boom_divider.max(1));
        if cycle.is_multiple_of(divider) {
            self.send_boom()?;
        }
        if self.drives.is_some() {
            for &joint in self.topology.joints() {
                if self.robot.joint(joint).drive == Drive::Footfall {
                    self.cycle_marks[joint.index()] = true;
                    self.footfall_torques[joint.index()] = match command.joint(joint) {
                        JointCommand::Torque(t) if !limp => Some(t.nm()),
                        _ => None,
                    };
                }
            }
            self.apply_torques();
            return Ok(());
        }
        if limp || command.is_torque_off() {
            self.remove_torque();
        } else {
            let mut torques = JointTorques::default();
            for joint in Joint::ALL {
                if let JointCommand::Torque(t) = command.joint(joint) {
                    torques.set(joint, t.nm());
                }
            }
            // A decoded torque is always finite, so the simulated drive accepts it.
            self.torque_on = self.sim.set_torques(&torques).is_ok();
            // A torque command starts the trial: the robot is let go.
            self.holding &= !self.torque_on;
        }
        Ok(())
    }

    // The Footfall drives' torque off (an e-stop, their watchdog); the other drives do not
    // hear these.
    fn remove_torque(&mut self) {
        if self.drives.is_some() {
            self.footfall_torques = [None; 4];
            self.apply_torques();
            return;
        }
        self.torque_on = false;
        // The simulated robot's torque-off cannot fail.
        let _ = self.sim.torque_off();
    }

    fn send_heartbeats(&mut self) -> Result<(), NodeError<C::Error>> {
        let (state, code) = match (self.emergency_stop, self.timed_out) {
            (Some(stop), _) => (NodeState::EmergencyStop, stop.reason),
            (None, true) => (NodeState::Ready, ErrorCode::CommandTimeout),
            (None, false) if self.torque_on => (NodeState::Operational, ErrorCode::None),
            (None, false) => (NodeState::Ready, ErrorCode::None),
        };
        // The simulated nodes cannot tell frames they lost on receive (their driver is any
        // embedded-can one): they report none.
        let heartbeat = HeartbeatRepr {
            state,
            code,
            sequence: self.heartbeat_sequence,
            rx_lost: 0,
        };
        self.heartbeat_sequence = self.heartbeat_sequence.wrapping_add(1);
        let mut frames = Vec::new();
        if let Some(drives) = &self.drives {
            drives.heartbeats(&self.silent_drives, &mut frames);
        }
        for frame in frames {
            self.send_drive(frame)?;
        }
        for &joint in self.topology.joints() {
            if !self.silent_drives[joint.index()]
                && self.robot.joint(joint).drive == Drive::Footfall
            {
                let node = Node::Drive(joint);
                let heartbeat = HeartbeatRepr {
                    sequence: heartbeat
                        .sequence
                        .wrapping_sub(self.heartbeat_base[joint.index()]),
                    ..heartbeat
                };
                self.send(Message::Heartbeat { node, heartbeat })?;
            }
        }
        if !self.silent_boom {
            // The boom board applies no torque: Ready unless stopped.
            let heartbeat = HeartbeatRepr {
                state: match state {
                    NodeState::Operational => NodeState::Ready,
                    s => s,
                },
                code: match code {
                    ErrorCode::CommandTimeout => ErrorCode::None,
                    c => c,
                },
                ..heartbeat
            };
            self.send(Message::Heartbeat {
                node: Node::Boom,
                heartbeat,
            })?;
        }
        Ok(())
    }

    fn send(&mut self, message: Message) -> Result<(), NodeError<C::Error>> {
        self.send_raw(message.emit())
    }

    fn send_raw(&mut self, raw: RawFrame) -> Result<(), NodeError<C::Error>> {
        let Some(frame) = raw.to_can::<C::Frame>() else {
            return Ok(());
        };
        let sent = self.can.transmit(&frame);
        self.count_sent(sent)
    }

    // A drive's frame, on its drive's bus.
    fn send_drive(&mut self, drive: DriveFrame) -> Result<(), NodeError<C::Error>> {
        let Some(frame) = drive.frame.to_can::<C::Frame>() else {
            return Ok(());
        };
        let sent = self.can.transmit_on(drive.bus, &frame);
        self.count_sent(sent)
    }

    fn count_sent(
        &mut self,
        sent: nb::Result<Option<C::Frame>, C::Error>,
    ) -> Result<(), NodeError<C::Error>> {
        match sent {
            Ok(_) => {
                self.stats.frames_sent += 1;
                Ok(())
            }
            Err(nb::Error::WouldBlock) => {
                self.stats.transmit_busy += 1;
                Ok(())
            }
            Err(nb::Error::Other(e)) => Err(NodeError::Can(e)),
        }
    }

    /// Simulated time, µs.
    pub fn sim_time_us(&self) -> u64 {
        self.sim.world().ticks() * self.control_period_us
    }

    /// The nodes' own time, µs: control periods gone through, held ones included (the clock of
    /// the heartbeats). Equal to [`CanNode::sim_time_us`] without a [`TrialReset`].
    pub fn node_time_us(&self) -> u64 {
        self.stats.periods * self.control_period_us
    }

    /// The control period, µs.
    pub fn control_period_us(&self) -> u64 {
        self.control_period_us
    }

    /// The pacing.
    pub fn pacing(&self) -> Pacing {
        self.config.pacing
    }

    /// Makes one drive stop answering (a fault test: cable cut), or answer again.
    pub fn set_drive_silent(&mut self, joint: Joint, silent: bool) {
        self.silent_drives[joint.index()] = silent;
    }

    /// Restarts one drive (a fault test: a brown-out, a watchdog reset) as fast as a drive can:
    /// it sends its boot heartbeat at once (state `Boot`, sequence 0) and counts its heartbeats
    /// from there; its feedback goes on. The controller must not take it for the drive it was.
    pub fn reboot_drive(&mut self, joint: Joint) -> Result<(), NodeError<C::Error>> {
        // An ODrive axis or MIT actuator comes back in its power-up state (idle, rest mode).
        if self.robot.joint(joint).drive != Drive::Footfall
            && let Some(drives) = self.drives.as_mut()
        {
            drives.reboot(joint);
            self.apply_torques();
            return Ok(());
        }
        // The next periodic heartbeat is its second since boot: sequence 1.
        self.heartbeat_base[joint.index()] = self.heartbeat_sequence.wrapping_sub(1);
        let heartbeat = HeartbeatRepr {
            state: NodeState::Boot,
            code: ErrorCode::None,
            sequence: 0,
            rx_lost: 0,
        };
        self.send(Message::Heartbeat {
            node: Node::Drive(joint),
            heartbeat,
        })
    }

    /// Makes the boom board stop answering, or answer again.
    pub fn set_boom_silent(&mut self, silent: bool) {
        self.silent_boom = silent;
    }

    /// The latched emergency stop, if any.
    pub fn emergency_stop(&self) -> Option<EmergencyStopRepr> {
        self.emergency_stop
    }

    /// Whether any drive applies torque.
    pub fn is_torque_on(&self) -> bool {
        self.torque_on
    }

    /// The simulated robot.
    pub fn sim(&self) -> &SimRobot {
        &self.sim
    }

    /// The simulated robot, mutably (a push, a reset between trials).
    pub fn sim_mut(&mut self) -> &mut SimRobot {
        &mut self.sim
    }

    /// What the nodes have seen and done.
    pub fn stats(&self) -> &NodeStats {
        &self.stats
    }

    /// The driver (what it counts: frames lost on receive).
    pub fn can(&self) -> &C {
        &self.can
    }

    /// The driver, mutably.
    pub fn can_mut(&mut self) -> &mut C {
        &mut self.can
    }
}

impl<C: StampedReceive> fmt::Debug for CanNode<C> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("CanNode")
            .field("config", &self.config)
            .field("sim_time_us", &self.sim_time_us())
            .field("torque_on", &self.torque_on)
            .field("emergency_stop", &self.emergency_stop)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}
