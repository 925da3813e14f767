//! The simulator on a CAN bus: the four drives and the boom board of `docs/protocol.md`.
//!
//! [`CanNode`] puts a [`SimRobot`] behind the protocol's robot-side nodes, over any
//! [`embedded_can::nb::Can`] (SocketCAN on `vcan0`, or the in-memory [`MemoryBus`] in tests),
//! so that the firmware controller runs against it through `footfall_hal::bus::BusRobot` with
//! no change to its code.
//!
//! ```text
//!  on each COMMAND (the cycle's sync):
//!    every drive j:  sample the encoder and foot switch  ── DRIVE_FEEDBACK 0x020+j ──►
//!    boom board:     on every 2nd COMMAND, sample hip x, z ── BOOM_FEEDBACK 0x028 ──►
//!    every drive j:  apply the new torque (torque-off slots and a latched e-stop: no torque)
//!  each control period (lockstep: right after each COMMAND; real time: on a 1 ms clock):
//!    the simulation advances one period with the torques held;
//!    the drive watchdog counts periods without a COMMAND (10 → torque off, CommandTimeout);
//!    every node sends its HEARTBEAT 0x700+node every 100 ms of simulated time
//!  on EMERGENCY_STOP from anyone: torque off, latched until the node is rebuilt (power cycle)
//!  with a trial reset (`CanNode::with_trial_reset`): after N periods of torque off, the robot
//!    is put back on its initial step and held there (not simulated) until the next torque COMMAND
//! ```
//!
//! Sample, then apply: the reading answering COMMAND k is the state at the instant COMMAND k
//! arrived, before torque k acts, so the controller's tick k+1 sees the state one period old,
//! exactly as on the real robot. In lockstep the simulator advances one period per COMMAND, so
//! a run is deterministic and as fast as the physics allows.
//!
//! Trials restart without a protocol message: a controller that ends a trial sends torque-off, and
//! after [`TrialReset::after_torque_off_periods`] of it the node does what the operator of the real
//! boom robot does — puts the robot back in the initial posture and holds it still — until the
//! controller starts the next trial with a torque COMMAND (docs/protocol.md, "Trials").
//!
//! [`serve`] runs a node until a stop flag is set: in lockstep it answers COMMANDs as they come, in
//! real time it advances on a 1 ms absolute-deadline clock. `footfall-sim can-node` ([`cli`],
//! feature `socketcan`) is that loop on a SocketCAN interface.

use std::collections::VecDeque;
use std::fmt;
use std::sync::{Arc, Mutex};

pub use footfall_hal::bus::MemoryFrame;
use footfall_hal::bus::{BusConfig, BusRobot, StampedReceive, switch_drive};
use footfall_hal::embedded_can;
use footfall_hal::embedded_can::nb::Can;
use footfall_hal::protocol::ids::Node;
use footfall_hal::protocol::schedule::{
    CYCLE_PERIOD_US, HEARTBEAT_PERIOD_US, frame_bits, worst_case_frame_bits,
};
use footfall_hal::protocol::{
    BoomFeedbackRepr, CommandRepr, DriveFeedbackRepr, EmergencyStopRepr, ErrorCode, HeartbeatRepr,
    JointCommand, Message, NodeState, RawFrame, emergency_stop_of,
};
use footfall_hal::robot::{Boom, FootContacts, JointEncoders, JointMotors};
use footfall_hal::tx::Queued;
use footfall_hal::types::{Instant, Joint, JointTorques, Leg, Topology};

use crate::robot::SimRobot;
use crate::world::{State, WorldError};

#[cfg(all(feature = "socketcan", target_os = "linux"))]
pub mod cli;
pub mod drives;
pub mod variation;

use drives::{Heard, SimDrives};
use footfall_hal::drives::description::{DescriptionError, Drive, FootSwitches, RobotBus};
use footfall_hal::types::JointState;

/// When the simulation advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// One control period per COMMAND received: deterministic, faster than real time.
    Lockstep,
    /// One control period per call of [`CanNode::advance`], which the caller makes on a 1 ms
    /// clock; COMMANDs set the torques held until the next one.
    Realtime,
}

/// How the nodes behave; `Default` is `docs/protocol.md`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NodeConfig {
    /// When the simulation advances.
    pub pacing: Pacing,
    /// Each node's heartbeat period, µs of simulated time (the protocol's 100 ms).
    pub heartbeat_period_us: u32,
    /// The boom board answers every `boom_divider`-th COMMAND (the protocol's 2: 500 Hz).
    pub boom_divider: u32,
    /// Control periods without a COMMAND after which a drive removes torque by itself (the
    /// protocol's 10: longer than the controller's 5 ms stale timeout).
    pub watchdog_periods: u32,
    /// Most frames one [`CanNode::poll`] drains (64, as the controller's client: a cycle
    /// brings one COMMAND; the rest of a flood waits for the next poll).
    pub max_frames_per_poll: usize,
}

impl Default for NodeConfig {
    fn default() -> Self {
        NodeConfig {
            pacing: Pacing::Lockstep,
            heartbeat_period_us: HEARTBEAT_PERIOD_US,
            boom_divider: 2,
            watchdog_periods: 10,
            max_frames_per_poll: 64,
        }
    }
}

/// What the nodes have seen and done.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NodeStats {
    /// COMMAND frames handled.
    pub commands: u64,
    /// Frames handed to the driver.
    pub frames_sent: u64,
    /// Frames the driver refused because its queue was full (dropped, as a real node would).
    pub transmit_busy: u64,
    /// Received frames that did not decode and were ignored.
    pub malformed: u64,
    /// Errors the driver returned on receive.
    pub receive_errors: u64,
    /// Readings that could not be encoded (an angle beyond ±π): not sent, so the controller
    /// sees the reading go stale, as the protocol asks of a node without a valid reading.
    pub unencodable: u64,
    /// Control periods the nodes went through (held ones included).
    pub periods: u64,
    /// Times the robot was put back on its initial step ([`TrialReset`]).
    pub resets: u64,
}

/// How the node restarts trials: what the operator of the real robot does between trials.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialReset {
    /// The initial step the robot is put back on (the trial's start state).
    pub initial: State,
    /// Consecutive control periods of torque off after which the robot is put back and held.
    /// 100 (0.1 s): far longer than the torque-off of a single lost command, far shorter than the
    /// runner's rest between trials (0.5 s by default).
    pub after_torque_off_periods: u32,
}

/// An error of the nodes.
#[derive(Debug)]
pub enum NodeError<E> {
    /// The CAN driver failed.
    Can(E),
    /// The simulation failed (a non-finite state).
    Sim(WorldError),
    /// A reading lies outside what a feedback frame can carry.
    Unencodable,
}

impl<E: fmt::Debug> fmt::Display for NodeError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NodeError::Can(e) => write!(f, "CAN driver error: {e:?}"),
            NodeError::Sim(e) => write!(f, "simulation failed: {e}"),
            NodeError::Unencodable => {
                f.write_str("a reading lies outside the range of its feedback frame")
            }
        }
    }
}

impl<E: fmt::Debug> std::error::Error for NodeError<E> {}

/// The simulated robot's drives and boom board on a CAN bus.
pub struct CanNode<C: Can> {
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

impl<C: Can> CanNode<C> {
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
            self.send_raw(frame)?;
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
            raw.raw_id(),
            raw.data(),
            |j| states[j.index()],
            &mut replies,
        );
        for reply in replies {
            self.send_raw(reply)?;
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
            self.send_raw(frame)?;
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
            self.send_raw(frame)?;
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
        match self.can.transmit(&frame) {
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

    /// The driver.
    pub fn can_mut(&mut self) -> &mut C {
        &mut self.can
    }
}

impl<C: Can> fmt::Debug for CanNode<C> {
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

/// What [`serve`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ServeReport {
    /// The nodes' counters at the end.
    pub stats: NodeStats,
    /// Real-time pacing: periods whose deadline had passed by more than a period when the loop
    /// woke (the simulation fell behind the wall clock).
    pub overruns: u64,
}

/// Runs `node` until `stop` is set (a signal handler's flag) or, if given, `max_periods` control
/// periods have gone by.
///
/// - [`Pacing::Lockstep`]: answers COMMANDs as they arrive, one period each; sleeps `idle` when
///   the bus is quiet, so a waiting node does not spin. On `stop` it answers what has already
///   arrived, then returns.
/// - [`Pacing::Realtime`]: one period per tick of a 1 ms clock on absolute deadlines
///   (`start + k · period`, so sleep errors do not add up); COMMANDs that arrived in between set
///   the torques. A tick woken more than a period late is an overrun; the periods it missed are
///   simulated at once, so simulated time keeps to wall time.
pub fn serve<C: Can>(
    node: &mut CanNode<C>,
    stop: &std::sync::atomic::AtomicBool,
    max_periods: Option<u64>,
    idle: std::time::Duration,
) -> Result<ServeReport, NodeError<C::Error>> {
    use std::sync::atomic::Ordering;
    use std::time::{Duration, Instant};

    let mut report = ServeReport::default();
    let done = |node: &CanNode<C>| max_periods.is_some_and(|n| node.stats().periods >= n);
    match node.pacing() {
        Pacing::Lockstep => {
            while !stop.load(Ordering::Relaxed) && !done(node) {
                if node.poll()? == 0 {
                    std::thread::sleep(idle);
                }
            }
            // Asked to stop: first answer what has already arrived (the controller's last
            // torque-off, say), so that no COMMAND received before the stop goes unanswered.
            while node.poll()? > 0 {}
        }
        Pacing::Realtime => {
            let period = Duration::from_micros(node.control_period_us());
            let start = Instant::now();
            let mut k: u32 = 0;
            while !stop.load(Ordering::Relaxed) && !done(node) {
                k = k.saturating_add(1);
                let deadline = start + period * k;
                let now = Instant::now();
                if let Some(wait) = deadline.checked_duration_since(now) {
                    std::thread::sleep(wait);
                } else if now - deadline > period {
                    report.overruns += 1;
                }
                node.poll()?;
                node.advance()?;
            }
        }
    }
    report.stats = *node.stats();
    Ok(report)
}

/// An error of the [`MemoryBus`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MemoryBusError {
    /// A thread holding the bus panicked.
    Poisoned,
    /// The port is bus-off ([`MemoryBus::set_bus_off`]): it neither sends nor receives until
    /// it recovers.
    BusOff,
    /// No mailbox came free for a frame in 1 ms of a timed bus's time: the wire is jammed.
    Jammed,
}

impl embedded_can::Error for MemoryBusError {
    fn kind(&self) -> embedded_can::ErrorKind {
        embedded_can::ErrorKind::Other
    }
}

/// A port's transmit mailboxes on a timed bus: bxCAN's 3 (the board's controller).
pub const TX_MAILBOXES: usize = 3;

/// Frames a port's receive queue holds on a timed bus before it drops (and counts) the next:
/// a socket's receive buffer, or the board's queues.
pub const RX_QUEUE_FRAMES: usize = 256;

#[derive(Debug, Default)]
struct Wire {
    // Per port: each frame with its arrival (only on a timed bus).
    inboxes: Vec<VecDeque<(MemoryFrame, Option<Instant>)>>,
    log: Vec<MemoryFrame>,
    timing: Option<Timing>,
}

// The timed bus: arbitration by identifier, frames taking their bit time, bounded queues.
#[derive(Debug)]
struct Timing {
    bit_ns: u64,
    clock_ns: u64,
    // Per port (indexed as the inboxes): the frames waiting, and how many mailboxes it has.
    outboxes: Vec<Vec<MemoryFrame>>,
    mailboxes: Vec<usize>,
    lost: Vec<u32>,
    bus_off_until_ns: Vec<u64>,
    // A node that always has this frame pending (a fault test).
    babbler: Option<MemoryFrame>,
    babbled: u64,
    // The frame on the wire past the end of the last run: it arrives at its end.
    in_flight: Option<(MemoryFrame, Option<usize>, u64)>,
}

impl Timing {
    fn is_bus_off(&self, port: usize) -> bool {
        self.bus_off_until_ns
            .get(port)
            .is_some_and(|&until| self.clock_ns < until)
    }
}

impl Wire {
    fn add_port(&mut self, mailboxes: usize) -> usize {
        self.inboxes.push(VecDeque::new());
        if let Some(t) = &mut self.timing {
            t.outboxes.push(Vec::new());
            t.mailboxes.push(mailboxes);
            t.lost.push(0);
            t.bus_off_until_ns.push(0);
        }
        self.inboxes.len() - 1
    }

    // Puts `frame` in every inbox but `from`'s (and the log), stamped `at`.
    fn deliver(&mut self, from: Option<usize>, frame: MemoryFrame, at: Option<Instant>) {
        self.log.push(frame);
        for (i, inbox) in self.inboxes.iter_mut().enumerate() {
            if Some(i) == from {
                continue;
            }
            match &mut self.timing {
                None => inbox.push_back((frame, at)),
                Some(t) if t.is_bus_off(i) => {}
                Some(t) if inbox.len() >= RX_QUEUE_FRAMES => {
                    t.lost[i] = t.lost[i].saturating_add(1)
                }
                Some(_) => inbox.push_back((frame, at)),
            }
        }
    }

    // The timed bus for `duration_ns`: while a frame is pending, the lowest identifier of all
    // the ports' mailboxes (and the babbler's) wins the arbitration and takes the wire for its
    // bits (stuffing included) and the 3-bit interframe space; a frame started runs to its end.
    fn run_for(&mut self, duration_ns: u64) {
        let Some(t) = &mut self.timing else {
            return;
        };
        let end_ns = t.clock_ns + duration_ns;
        loop {
            let Some(t) = &mut self.timing else {
                return;
            };
            if let Some((frame, source, done_ns)) = t.in_flight {
                if done_ns > end_ns {
                    t.clock_ns = end_ns;
                    break;
                }
                t.in_flight = None;
                t.clock_ns = done_ns;
                self.deliver(source, frame, Some(Instant::from_ticks(done_ns / 1_000)));
                continue;
            }
            if t.clock_ns >= end_ns {
                break;
            }
            let mut winner: Option<(u32, Option<(usize, usize)>)> =
                t.babbler.map(|frame| (arbitration_key(&frame), None));
            for (port, outbox) in t.outboxes.iter().enumerate() {
                if t.is_bus_off(port) {
                    continue;
                }
                for (slot, frame) in outbox.iter().enumerate() {
                    let id = arbitration_key(frame);
                    if winner.is_none_or(|(best, _)| id < best) {
                        winner = Some((id, Some((port, slot))));
                    }
                }
            }
            let Some((_, source)) = winner else {
                t.clock_ns = end_ns;
                break;
            };
            let frame = match source {
                Some((port, slot)) => t.outboxes[port].remove(slot),
                None => {
                    t.babbled += 1;
                    t.babbler.expect("the babbler won")
                }
            };
            let bits = RawFrame::from_can(&frame)
                .map(|raw| frame_bits(&raw))
                .unwrap_or_else(|_| worst_case_frame_bits(embedded_can::Frame::dlc(&frame)));
            let done_ns = t.clock_ns + u64::from(bits + INTERFRAME_BITS) * t.bit_ns;
            t.in_flight = Some((frame, source.map(|(port, _)| port), done_ns));
        }
    }
}

// The 3 recessive bits between frames (ISO 11898-1 intermission).
const INTERFRAME_BITS: u32 = 3;

// Which of two frames wins arbitration (the lower key), an extended identifier by its base
// identifier and IDE bit; a queue's order is `footfall_hal::tx::raw_id`'s, the whole identifier.
fn arbitration_key(frame: &MemoryFrame) -> u32 {
    match embedded_can::Frame::id(frame) {
        embedded_can::Id::Standard(id) => u32::from(id.as_raw()),
        // An extended identifier's base identifier arbitrates first; then the IDE bit loses.
        embedded_can::Id::Extended(id) => (id.as_raw() >> 18) << 1 | 1,
    }
}

/// A CAN bus in memory: every frame a port transmits reaches every other port, in order, and
/// the wire's log. Two kinds:
/// - [`MemoryBus::new`]: no time, no arbitration and no loss; a frame arrives as it is sent.
///   It checks the protocol's logic, not timing.
/// - [`MemoryBus::timed`]: a wire at a bit rate that time moves ([`MemoryBus::run_for`]): each
///   port has [`TX_MAILBOXES`] mailboxes (a full set refuses with `WouldBlock`), frames go out
///   by arbitration (lowest identifier first) taking their bit time, arrive stamped with the
///   wire's time, and a receive queue beyond [`RX_QUEUE_FRAMES`] drops and counts
///   ([`StampedReceive::frames_lost`]). Fault tests add a babbling node
///   ([`MemoryBus::set_babbler`]) and take a port bus-off ([`MemoryBus::set_bus_off`]). Not
///   modelled: error frames and their retransmissions, bit errors, acknowledgement.
#[derive(Debug, Clone, Default)]
pub struct MemoryBus {
    wire: Arc<Mutex<Wire>>,
}

impl MemoryBus {
    /// A bus with no ports and no time.
    pub fn new() -> Self {
        MemoryBus::default()
    }

    /// A timed bus at `bits_per_s` (the protocol's 1 Mbit/s: 1,000,000) whose clock starts at
    /// `start_us`, µs (the controller's clock).
    pub fn timed(bits_per_s: u32, start_us: u64) -> Self {
        let wire = Wire {
            timing: Some(Timing {
                bit_ns: 1_000_000_000 / u64::from(bits_per_s.max(1)),
                clock_ns: start_us * 1_000,
                outboxes: Vec::new(),
                mailboxes: Vec::new(),
                lost: Vec::new(),
                bus_off_until_ns: Vec::new(),
                babbler: None,
                babbled: 0,
                in_flight: None,
            }),
            ..Wire::default()
        };
        MemoryBus {
            wire: Arc::new(Mutex::new(wire)),
        }
    }

    /// A new node's port on the bus ([`TX_MAILBOXES`] on a timed bus).
    pub fn port(&self) -> MemoryPort {
        self.port_with_mailboxes(TX_MAILBOXES)
    }

    /// A port with `mailboxes` transmit mailboxes on a timed bus: one port that plays several
    /// nodes (the simulator's drives and boom board) has each node's.
    pub fn port_with_mailboxes(&self, mailboxes: usize) -> MemoryPort {
        let index = match self.wire.lock() {
            Ok(mut wire) => wire.add_port(mailboxes),
            // A poisoned bus: the port never receives.
            Err(_) => usize::MAX,
        };
        MemoryPort {
            wire: Arc::clone(&self.wire),
            index,
        }
    }

    /// Puts a frame on the bus from outside every port (an injector): all ports receive it
    /// (on a timed bus, at the wire's time and without taking it).
    pub fn inject(&self, frame: MemoryFrame) {
        if let Ok(mut wire) = self.wire.lock() {
            let at = wire
                .timing
                .as_ref()
                .map(|t| Instant::from_ticks(t.clock_ns / 1_000));
            wire.deliver(None, frame, at);
        }
    }

    /// Moves a timed bus's clock on by `us` µs, sending what the arbitration lets through (a
    /// bus without time: nothing to do).
    pub fn run_for(&self, us: u64) {
        if let Ok(mut wire) = self.wire.lock() {
            wire.run_for(us * 1_000);
        }
    }

    /// A babbling node on a timed bus: from now on it always has `frame` pending (`None`
    /// silences it). With an identifier below every other it wins every arbitration.
    pub fn set_babbler(&self, frame: Option<MemoryFrame>) {
        if let Ok(mut wire) = self.wire.lock()
            && let Some(t) = &mut wire.timing
        {
            t.babbler = frame;
        }
    }

    /// Frames the babbler has put on the wire.
    pub fn babbled(&self) -> u64 {
        self.wire
            .lock()
            .ok()
            .and_then(|wire| wire.timing.as_ref().map(|t| t.babbled))
            .unwrap_or(0)
    }

    /// Takes `port` bus-off on a timed bus for `us` µs from the wire's now (its error counter
    /// past 255; the recovery of 128 × 11 recessive bits is part of `us`): its mailboxes are
    /// aborted, it sends and receives nothing, and its transmits fail with
    /// [`MemoryBusError::BusOff`] until then.
    pub fn set_bus_off(&self, port: &MemoryPort, us: u64) {
        if let Ok(mut wire) = self.wire.lock() {
            let Wire {
                inboxes, timing, ..
            } = &mut *wire;
            if let Some(t) = timing
                && port.index < t.outboxes.len()
            {
                t.bus_off_until_ns[port.index] = t.clock_ns + us * 1_000;
                t.outboxes[port.index].clear();
                inboxes[port.index].clear();
            }
        }
    }

    /// Frames of `port` not yet arrived: in its mailboxes or on the wire (a bus without time:
    /// none).
    pub fn pending(&self, port: &MemoryPort) -> usize {
        self.wire
            .lock()
            .ok()
            .and_then(|wire| {
                wire.timing.as_ref().and_then(|t| {
                    let on_wire = t
                        .in_flight
                        .is_some_and(|(_, from, _)| from == Some(port.index));
                    t.outboxes
                        .get(port.index)
                        .map(|outbox| outbox.len() + usize::from(on_wire))
                })
            })
            .unwrap_or(0)
    }

    /// Sets a timed bus's clock, µs.
    fn set_clock_us(&self, us: u64) {
        if let Ok(mut wire) = self.wire.lock()
            && let Some(t) = &mut wire.timing
        {
            t.clock_ns = us * 1_000;
        }
    }

    /// Forgets the wire's log, keeping its memory (a long run that does not read it).
    pub fn clear_log(&self) {
        if let Ok(mut wire) = self.wire.lock() {
            wire.log.clear();
        }
    }

    /// Every frame on the wire since the last call, in order.
    pub fn take_log(&self) -> Vec<MemoryFrame> {
        self.wire
            .lock()
            .map(|mut wire| std::mem::take(&mut wire.log))
            .unwrap_or_default()
    }
}

/// One node's connection to a [`MemoryBus`].
#[derive(Debug)]
pub struct MemoryPort {
    wire: Arc<Mutex<Wire>>,
    index: usize,
}

impl Can for MemoryPort {
    type Frame = MemoryFrame;
    type Error = MemoryBusError;

    fn transmit(&mut self, frame: &MemoryFrame) -> nb::Result<Option<MemoryFrame>, Self::Error> {
        let mut wire = self
            .wire
            .lock()
            .map_err(|_| nb::Error::Other(MemoryBusError::Poisoned))?;
        match &mut wire.timing {
            None => wire.deliver(Some(self.index), *frame, None),
            Some(t) if t.is_bus_off(self.index) => {
                return Err(nb::Error::Other(MemoryBusError::BusOff));
            }
            Some(t) => {
                let outbox = t
                    .outboxes
                    .get_mut(self.index)
                    .ok_or(nb::Error::Other(MemoryBusError::Poisoned))?;
                if outbox.len() >= t.mailboxes[self.index] {
                    return Err(nb::Error::WouldBlock);
                }
                outbox.push(*frame);
            }
        }
        Ok(None)
    }

    fn receive(&mut self) -> nb::Result<MemoryFrame, Self::Error> {
        self.receive_stamped(Instant::from_ticks(0))
            .map(|(frame, _)| frame)
    }
}

/// A bus without time cannot tell when a frame arrived: its stamp is the poll's time, or the
/// one the caller gives ([`BusRobot::poll_arrived`], as [`BusPlant`] does). A timed bus stamps
/// each frame with the wire's time at its end.
impl StampedReceive for MemoryPort {
    fn receive_stamped(
        &mut self,
        _now: Instant,
    ) -> nb::Result<(MemoryFrame, Option<Instant>), Self::Error> {
        let mut wire = self
            .wire
            .lock()
            .map_err(|_| nb::Error::Other(MemoryBusError::Poisoned))?;
        wire.inboxes
            .get_mut(self.index)
            .and_then(VecDeque::pop_front)
            .ok_or(nb::Error::WouldBlock)
    }

    fn frames_lost(&self) -> u32 {
        self.wire
            .lock()
            .ok()
            .and_then(|wire| {
                wire.timing
                    .as_ref()
                    .and_then(|t| t.lost.get(self.index).copied())
            })
            .unwrap_or(0)
    }
}

/// The simulated robot as the controller sees it through the bus, in one thread: the
/// simulator's nodes ([`CanNode`], lockstep) and the controller's client ([`BusRobot`]) on a
/// [`MemoryBus`]. Each COMMAND is answered by the drives' readings sampled before it acts, so
/// the controller reads every joint one period old, quantised by the codec (0.1 mrad, 0.01
/// rad/s), and the hip (10 µm, 0.1 mm) from the boom board every second period (500 Hz): the
/// sensing `footfall-controller` gets from `can-node`, without threads or sockets.
pub struct BusPlant {
    robot_bus: RobotBus,
    bus: MemoryBus,
    node: CanNode<MemoryPort>,
    // The controller's port behind a transmit queue, as on the board and the runner.
    robot: BusRobot<Queued<MemoryPort>>,
    period_us: u64,
    now_us: u64,
    // A timed bus at this bit rate ([`BusPlant::timed`]), or none.
    bits_per_s: Option<u32>,
}

impl BusPlant {
    /// `sim` behind the bus, with the protocol's node and client settings.
    pub fn new(sim: SimRobot) -> BusPlant {
        let robot = RobotBus::builtin(sim.topology());
        BusPlant::build(sim, None, robot)
    }

    /// `sim` behind the drives of `robot` (a bus description: ODrive axes, MIT actuators,
    /// Footfall drives), the nodes and the client both set up from it.
    pub fn with_robot_bus(sim: SimRobot, robot: RobotBus) -> Result<BusPlant, DescriptionError> {
        robot.validate()?;
        if robot.topology != sim.topology() {
            return Err(DescriptionError::Buses { count: 0 });
        }
        Ok(BusPlant::build(sim, None, robot))
    }

    /// `sim` behind a timed bus at `bits_per_s` ([`MemoryBus::timed`]; the protocol's
    /// 1,000,000): frames take their bit time and go out by arbitration, and arrive stamped
    /// with the wire's time. For fault tests ([`BusPlant::bus`]: a babbler, a bus-off); the
    /// readings are those of [`BusPlant::new`] while the bus keeps up.
    pub fn timed(sim: SimRobot, bits_per_s: u32) -> BusPlant {
        let robot = RobotBus::builtin(sim.topology());
        BusPlant::build(sim, Some(bits_per_s), robot)
    }

    /// [`BusPlant::timed`] behind the drives of `robot` ([`BusPlant::with_robot_bus`]): one
    /// wire carries every bus of the description.
    pub fn timed_with_robot_bus(
        sim: SimRobot,
        robot: RobotBus,
        bits_per_s: u32,
    ) -> Result<BusPlant, DescriptionError> {
        robot.validate()?;
        if robot.topology != sim.topology() {
            return Err(DescriptionError::Buses { count: 0 });
        }
        Ok(BusPlant::build(sim, Some(bits_per_s), robot))
    }

    fn build(sim: SimRobot, bits_per_s: Option<u32>, robot_bus: RobotBus) -> BusPlant {
        let bus = match bits_per_s {
            None => MemoryBus::new(),
            Some(rate) => MemoryBus::timed(rate, 0),
        };
        let topology = sim.topology();
        // The drives and the boom board, each a node with its own mailboxes.
        let nodes = topology.joints().len() + 1;
        let node = CanNode::new(
            bus.port_with_mailboxes(TX_MAILBOXES * nodes),
            sim,
            NodeConfig::default(),
        );
        // A description `with_robot_bus` checked against this robot.
        let node = match node.with_robot_bus(robot_bus) {
            Ok(node) => node,
            Err(_) => unreachable!("the description was validated for this robot"),
        };
        let period_us = node.control_period_us().max(1);
        let robot = BusRobot::new(Queued::new(bus.port()), BusConfig::with_robot(robot_bus));
        debug_assert_eq!(robot.config().topology(), topology);
        BusPlant {
            robot_bus,
            bus,
            node,
            robot,
            period_us,
            // The controller's clock starts at one period, as the runner's: a stamp of 0 is
            // "never received", and the first answers arrived a period before the first tick.
            now_us: period_us,
            bits_per_s,
        }
    }

    /// The bus (a timed one's babbler and bus-off, the wire's log).
    pub fn bus(&self) -> &MemoryBus {
        &self.bus
    }

    /// The simulator's nodes.
    pub fn node(&self) -> &CanNode<MemoryPort> {
        &self.node
    }

    /// Takes the controller's port bus-off for `us` µs ([`MemoryBus::set_bus_off`]).
    pub fn controller_bus_off(&self, us: u64) {
        self.bus.set_bus_off(self.robot.can().inner(), us);
    }

    /// Puts the robot in `state` behind a fresh bus, nodes and client (as a robot powered up
    /// for the trial: no frame, heartbeat phase or boom phase of the last trial carries over,
    /// so a trial is the same whatever ran before it), and gives the controller its readings of
    /// it as the drives' and the boom's first answers, arrived a period ago.
    pub fn reset(&mut self, state: State) -> Result<(), NodeError<MemoryBusError>> {
        let mut sim = self.node.sim().clone();
        sim.set_state(state).map_err(NodeError::Sim)?;
        let now_us = self.now_us;
        *self = BusPlant::build(sim, self.bits_per_s, self.robot_bus);
        self.now_us = now_us;
        // A timed bus: the first answers go out over the period before the trial.
        self.bus
            .set_clock_us(self.now_us.saturating_sub(self.period_us));
        if self.node.drives().is_some() {
            self.node.announce()?;
        } else {
            let Some((drives, boom)) = quantised_readings(self.node.sim_mut()) else {
                return Err(NodeError::Unencodable);
            };
            for &joint in self.node.sim().topology().joints() {
                let feedback = drives[joint.index()];
                self.send_as_node(Message::DriveFeedback { joint, feedback })?;
            }
            self.send_as_node(Message::BoomFeedback(boom))?;
        }
        // The answers to the last COMMAND of the rest before the trial, as the runner reads
        // them: arrived a period before the trial's first tick.
        let now = self.now();
        if self.bits_per_s.is_some() {
            let sent_us = self.now_us.saturating_sub(self.period_us);
            let elapsed_us = self.bus_clock_us().saturating_sub(sent_us);
            self.bus.run_for(self.period_us.saturating_sub(elapsed_us));
            let _ = self.robot.poll(now);
        } else {
            let sent = Instant::from_ticks(self.now_us.saturating_sub(self.period_us));
            let _ = self.robot.poll_arrived(now, sent);
        }
        self.bus.clear_log();
        Ok(())
    }

    fn bus_clock_us(&self) -> u64 {
        self.bus
            .wire
            .lock()
            .ok()
            .and_then(|wire| wire.timing.as_ref().map(|t| t.clock_ns / 1_000))
            .unwrap_or(self.now_us)
    }

    fn send_as_node(&mut self, message: Message) -> Result<(), NodeError<MemoryBusError>> {
        let frame = message
            .emit()
            .to_can::<MemoryFrame>()
            .ok_or(NodeError::Unencodable)?;
        // On a timed bus the mailboxes may be full: the wire runs until one is free.
        for _ in 0..100 {
            match self.node.can_mut().transmit(&frame) {
                Ok(_) => return Ok(()),
                Err(nb::Error::Other(e)) => return Err(NodeError::Can(e)),
                Err(nb::Error::WouldBlock) => self.bus.run_for(10),
            }
        }
        Err(NodeError::Can(MemoryBusError::Jammed))
    }

    fn now(&self) -> Instant {
        Instant::from_ticks(self.now_us)
    }

    /// The controller's client (the HAL robot the controller reads and commands).
    pub fn robot(&mut self) -> &mut BusRobot<Queued<MemoryPort>> {
        &mut self.robot
    }

    /// The simulated robot.
    pub fn sim(&self) -> &SimRobot {
        self.node.sim()
    }

    /// One period: the node answers the COMMAND the client sent (sampling, then applying it),
    /// the simulation advances, and the client receives the answers at the new time, stamped
    /// with their arrival: when they were sent, at the COMMAND (one period old, as on the
    /// real bus, where the drives answer within a frame time of the COMMAND).
    pub fn step(&mut self) -> Result<(), NodeError<MemoryBusError>> {
        if self.bits_per_s.is_some() {
            return self.step_timed();
        }
        let sent = self.now();
        let commands = self.node.poll()?;
        if commands == 0 {
            // No COMMAND this period: time passes for the nodes all the same.
            self.node.advance()?;
        }
        self.now_us += self.period_us;
        let now = self.now();
        let _ = self.robot.poll_arrived(now, sent);
        self.bus.clear_log();
        Ok(())
    }
}

impl BusPlant {
    // One period on a timed bus: the wire runs until the controller's mailboxes and its queue
    // are empty (its cycle is out: 10 µs steps, the queue refilling the mailboxes after each as
    // the board's transmit interrupt does) or the period is over, the nodes answer what reached them,
    // and the wire runs the rest of the period; the client then reads what arrived, stamped by
    // the wire. A COMMAND that did not get through is a period without one for the drives.
    fn step_timed(&mut self) -> Result<(), NodeError<MemoryBusError>> {
        let start_us = self.now_us;
        let end_us = start_us + self.period_us;
        while (self.bus.pending(self.robot.can().inner()) > 0
            || !self.robot.can().queue().is_empty())
            && self.bus_clock_us() < end_us
        {
            self.bus.run_for(10);
            self.robot.pump_transmits();
        }
        let commands = self.node.poll()?;
        if commands == 0 {
            self.node.advance()?;
        }
        let left_us = end_us.saturating_sub(self.bus_clock_us());
        self.bus.run_for(left_us);
        self.now_us = end_us;
        let now = self.now();
        let _ = self.robot.poll(now);
        self.bus.clear_log();
        Ok(())
    }
}

/// The robot's readings as the wire carries them: what `sim` reads now, quantised by the codec.
/// `None` if a reading cannot be encoded.
pub fn quantised_readings(
    sim: &mut SimRobot,
) -> Option<([DriveFeedbackRepr; 4], BoomFeedbackRepr)> {
    let topology = sim.topology();
    let mut drives = [DriveFeedbackRepr::from_state(Default::default(), false, false).ok()?; 4];
    for &joint in topology.joints() {
        let state = sim.read_joint(joint).ok()?.value;
        let leg: Leg = joint.leg();
        let switch = switch_drive(topology, leg) == joint && sim.read_contact(leg).ok()?.value;
        drives[joint.index()] = DriveFeedbackRepr::from_state(state, switch, false).ok()?;
    }
    let boom = BoomFeedbackRepr::from_hip(sim.read_hip().ok()?.value).ok()?;
    Some((drives, boom))
}

#[cfg(test)]
mod tests {
    use super::*;

    use footfall_hal::embedded_can::Frame as _;
    use footfall_hal::protocol::FaultCode;
    use footfall_hal::protocol::signals::Torque;

    use crate::experiments::walk::{InitialStep, ground_sim};
    use crate::model::RobotModel;

    fn five_link_sim() -> SimRobot {
        let model = RobotModel::five_link();
        let step = InitialStep::default();
        SimRobot::new(ground_sim(model.clone(), 0.0, step.state(&model, 0.0))).unwrap()
    }

    fn command(torques_nm: [f32; 4]) -> MemoryFrame {
        let torques = JointTorques(torques_nm);
        let repr = CommandRepr::from_torques(&torques, Topology::HipsAndKnees).unwrap();
        Message::Command(repr).emit().to_can().unwrap()
    }

    fn drain(port: &mut MemoryPort) -> Vec<Message> {
        let mut out = Vec::new();
        while let Ok(frame) = port.receive() {
            out.push(Message::parse(&RawFrame::from_can(&frame).unwrap()).unwrap());
        }
        out
    }

    /// A node on a fresh bus, and the controller's port.
    fn rig() -> (MemoryBus, CanNode<MemoryPort>, MemoryPort) {
        let bus = MemoryBus::new();
        let node = CanNode::new(bus.port(), five_link_sim(), NodeConfig::default());
        let controller = bus.port();
        (bus, node, controller)
    }

    #[test]
    fn a_command_is_answered_by_the_sampled_state_then_the_sim_advances_with_its_torques() {
        let (_bus, mut node, mut controller) = rig();
        let mut reference = five_link_sim();
        // The reading before the command acts, as the wire carries it.
        let (drives, boom) = quantised_readings(&mut reference).unwrap();
        let torques = [0.5, -1.25, 0.75, 2.0];
        controller.transmit(&command(torques)).unwrap();
        assert_eq!(node.poll().unwrap(), 1);
        let got = drain(&mut controller);
        let mut expected: Vec<Message> = Topology::HipsAndKnees
            .joints()
            .iter()
            .map(|&joint| Message::DriveFeedback {
                joint,
                feedback: drives[joint.index()],
            })
            .collect();
        expected.push(Message::BoomFeedback(boom));
        // The first period's heartbeats: four drives and the boom board, all operational
        // except the boom (it applies no torque).
        for node in [
            Node::Drive(Joint::HipL),
            Node::Drive(Joint::KneeL),
            Node::Drive(Joint::HipR),
            Node::Drive(Joint::KneeR),
            Node::Boom,
        ] {
            let state = if node == Node::Boom {
                NodeState::Ready
            } else {
                NodeState::Operational
            };
            expected.push(Message::Heartbeat {
                node,
                heartbeat: HeartbeatRepr {
                    state,
                    code: ErrorCode::None,
                    sequence: 0,
                    rx_lost: 0,
                },
            });
        }
        assert_eq!(got, expected);
        // The same torques, quantised to 1 mN·m, applied directly: the same physics bit for bit.
        let quantised = torques.map(|t| Torque::from_nm(t).unwrap().nm());
        reference.set_torques(&JointTorques(quantised)).unwrap();
        reference.step().unwrap();
        assert_eq!(node.sim().world().state(), reference.world().state());
        // Bit-equal: the same inputs through the same code.
        assert_eq!(
            node.sim().last_applied_torques().map(f64::to_bits),
            reference.last_applied_torques().map(f64::to_bits)
        );
        assert_eq!(node.sim_time_us(), 1_000);
    }

    #[test]
    fn the_foot_switch_rides_on_the_knee_drives_and_matches_the_simulated_contact() {
        let (_bus, mut node, mut controller) = rig();
        let mut saw_closed = [false; 2];
        for _ in 0..200 {
            let mut reference = node.sim().clone();
            let contacts = Leg::BOTH.map(|leg| reference.read_contact(leg).unwrap().value);
            controller.transmit(&command([0.0; 4])).unwrap();
            node.poll().unwrap();
            for message in drain(&mut controller) {
                if let Message::DriveFeedback { joint, feedback } = message {
                    let expected = joint.is_knee() && contacts[joint.leg().index()];
                    assert_eq!(feedback.foot_switch, expected, "{joint:?}");
                    saw_closed[joint.leg().index()] |= feedback.foot_switch;
                }
            }
        }
        // The initial step starts in double support; both switches were seen closed.
        assert!(saw_closed.iter().any(|&c| c), "no foot switch ever closed");
    }

    #[test]
    fn the_boom_answers_every_second_command_and_heartbeats_come_every_100_ms() {
        let (_bus, mut node, mut controller) = rig();
        let mut booms = Vec::new();
        let mut heartbeat_periods = Vec::new();
        for k in 0..1_000u64 {
            controller.transmit(&command([0.0; 4])).unwrap();
            node.poll().unwrap();
            for message in drain(&mut controller) {
                match message {
                    Message::BoomFeedback(_) => booms.push(k),
                    Message::Heartbeat {
                        node: Node::Boom, ..
                    } => heartbeat_periods.push(k),
                    _ => {}
                }
            }
        }
        assert_eq!(booms, (0..1_000).step_by(2).collect::<Vec<_>>());
        assert_eq!(
            heartbeat_periods,
            (0..1_000).step_by(100).collect::<Vec<_>>()
        );
    }

    #[test]
    fn an_emergency_stop_removes_torque_and_latches_against_later_commands() {
        let (bus, mut node, mut controller) = rig();
        controller.transmit(&command([1.0; 4])).unwrap();
        node.poll().unwrap();
        assert!(node.is_torque_on());
        let stop = EmergencyStopRepr {
            source: Some(Node::Tool),
            reason: ErrorCode::Gate(FaultCode::EmergencyStop),
        };
        bus.inject(Message::EmergencyStop(stop).emit().to_can().unwrap());
        controller.transmit(&command([1.0; 4])).unwrap();
        node.poll().unwrap();
        assert!(!node.is_torque_on());
        assert!(node.sim().is_torque_off());
        assert_eq!(
            node.sim().last_applied_torques().map(f64::to_bits),
            [0.0f64.to_bits(); 4]
        );
        assert_eq!(node.emergency_stop(), Some(stop));
        // The drives still answer, flagged limp.
        let faults: Vec<bool> = drain(&mut controller)
            .into_iter()
            .filter_map(|m| match m {
                Message::DriveFeedback { feedback, .. } => Some(feedback.fault),
                _ => None,
            })
            .collect();
        assert_eq!(faults.len(), 8);
        assert!(faults[4..].iter().all(|&f| f));
    }

    #[test]
    fn the_tools_clear_lifts_the_e_stop_and_torque_returns_only_after_a_torque_off_command() {
        use footfall_hal::protocol::ClearRepr;
        let (bus, mut node, mut controller) = rig();
        let stop = EmergencyStopRepr {
            source: Some(Node::Tool),
            reason: ErrorCode::Gate(FaultCode::EmergencyStop),
        };
        bus.inject(Message::EmergencyStop(stop).emit().to_can().unwrap());
        node.poll().unwrap();
        assert_eq!(node.emergency_stop(), Some(stop));
        // From a drive or the controller: ignored, the stop stays.
        for source in [Node::Drive(Joint::KneeR), Node::Controller] {
            let clear = ClearRepr {
                source,
                ..ClearRepr::TOOL_ALL
            };
            bus.inject(Message::Clear(clear).emit().to_can().unwrap());
        }
        node.poll().unwrap();
        assert_eq!(node.emergency_stop(), Some(stop));
        // The tool's: the stop is off, but a torque COMMAND is not obeyed yet.
        bus.inject(Message::Clear(ClearRepr::TOOL_ALL).emit().to_can().unwrap());
        node.poll().unwrap();
        assert_eq!(node.emergency_stop(), None);
        let _ = drain(&mut controller);
        controller.transmit(&command([1.0; 4])).unwrap();
        node.poll().unwrap();
        assert!(!node.is_torque_on());
        let limp = |controller: &mut MemoryPort| {
            drain(controller)
                .into_iter()
                .filter_map(|m| match m {
                    Message::DriveFeedback { feedback, .. } => Some(feedback.fault),
                    _ => None,
                })
                .collect::<Vec<bool>>()
        };
        assert_eq!(limp(&mut controller), [true; 4]);
        // A torque-off COMMAND, then torque again.
        controller
            .transmit(
                &Message::Command(CommandRepr::TORQUE_OFF)
                    .emit()
                    .to_can()
                    .unwrap(),
            )
            .unwrap();
        node.poll().unwrap();
        assert_eq!(limp(&mut controller), [false; 4]);
        controller.transmit(&command([1.0; 4])).unwrap();
        node.poll().unwrap();
        assert!(node.is_torque_on());
    }

    #[test]
    fn a_malformed_frame_on_the_emergency_stop_identifier_stops_the_drives_too() {
        use embedded_can::Frame as _;
        let id = embedded_can::StandardId::new(0x000).unwrap();
        for frame in [
            MemoryFrame::new(id, &[]).unwrap(),
            MemoryFrame::new(id, &[Node::Tool.id()]).unwrap(),
            MemoryFrame::new(id, &[0xFF, 0xFF]).unwrap(),
            MemoryFrame::new(id, &[Node::Tool.id(), 7, 0, 0, 0, 0, 0, 0]).unwrap(),
            MemoryFrame::new_remote(id, 2).unwrap(),
        ] {
            let (bus, mut node, mut controller) = rig();
            controller.transmit(&command([1.0; 4])).unwrap();
            node.poll().unwrap();
            assert!(node.is_torque_on());
            bus.inject(frame);
            controller.transmit(&command([1.0; 4])).unwrap();
            node.poll().unwrap();
            assert!(!node.is_torque_on(), "{frame:?}");
            assert!(node.sim().is_torque_off(), "{frame:?}");
            assert_eq!(
                node.emergency_stop().map(|s| s.source),
                Some(None),
                "{frame:?}"
            );
            assert_eq!(node.stats().malformed, 1, "{frame:?}");
        }
    }

    #[test]
    fn in_real_time_the_watchdog_removes_torque_after_ten_periods_without_a_command() {
        let bus = MemoryBus::new();
        let config = NodeConfig {
            pacing: Pacing::Realtime,
            ..NodeConfig::default()
        };
        let mut node = CanNode::new(bus.port(), five_link_sim(), config);
        let mut controller = bus.port();
        controller.transmit(&command([0.5; 4])).unwrap();
        node.poll().unwrap();
        // Real time: the COMMAND alone does not advance the simulation.
        assert_eq!(node.sim_time_us(), 0);
        for period in 1..=10 {
            assert!(node.is_torque_on(), "torque removed after {period} periods");
            node.advance().unwrap();
            node.poll().unwrap();
        }
        assert!(!node.is_torque_on());
        assert_eq!(node.sim_time_us(), 10_000);
    }

    #[test]
    fn malformed_frames_are_counted_and_ignored() {
        let (bus, mut node, mut controller) = rig();
        bus.inject(
            MemoryFrame::new(embedded_can::StandardId::new(0x010).unwrap(), &[0; 7]).unwrap(),
        );
        bus.inject(MemoryFrame::new(embedded_can::StandardId::new(0x123).unwrap(), &[1]).unwrap());
        controller.transmit(&command([0.0; 4])).unwrap();
        assert_eq!(node.poll().unwrap(), 1);
        assert_eq!(node.stats().malformed, 2);
        assert_eq!(node.stats().commands, 1);
    }

    #[test]
    fn a_trial_reset_holds_the_initial_step_until_torque_and_puts_the_robot_back_after_torque_off()
    {
        let bus = MemoryBus::new();
        let model = RobotModel::five_link();
        let initial = InitialStep::default().state(&model, 0.0);
        let reset = TrialReset {
            initial,
            after_torque_off_periods: 100,
        };
        let mut node = CanNode::new(bus.port(), five_link_sim(), NodeConfig::default())
            .with_trial_reset(reset)
            .unwrap();
        let mut controller = bus.port();
        let off = Message::Command(CommandRepr::TORQUE_OFF)
            .emit()
            .to_can()
            .unwrap();
        // Held: torque-off COMMANDs are answered, time goes on, the robot does not move.
        for _ in 0..150 {
            controller.transmit(&off).unwrap();
            node.poll().unwrap();
        }
        assert!(node.is_holding());
        assert_eq!(node.sim().world().state(), initial);
        assert_eq!((node.sim_time_us(), node.node_time_us()), (0, 150_000));
        let heartbeats = drain(&mut controller)
            .into_iter()
            .filter(|m| {
                matches!(
                    m,
                    Message::Heartbeat {
                        node: Node::Boom,
                        ..
                    }
                )
            })
            .count();
        assert_eq!(heartbeats, 2, "heartbeats at 0 and 100 ms of node time");
        // The first torque COMMAND lets go: the trial's physics starts from the initial step.
        for _ in 0..300 {
            controller.transmit(&command([0.2; 4])).unwrap();
            node.poll().unwrap();
        }
        assert!(!node.is_holding());
        assert_eq!(node.sim_time_us(), 300_000);
        assert_ne!(node.sim().world().state(), initial);
        // 99 periods of torque-off: not yet; the 100th puts it back, exactly.
        for _ in 0..99 {
            controller.transmit(&off).unwrap();
            node.poll().unwrap();
        }
        assert!(!node.is_holding());
        controller.transmit(&off).unwrap();
        node.poll().unwrap();
        assert!(node.is_holding());
        assert_eq!(node.sim().world().state(), initial);
        assert_eq!(node.stats().resets, 1);
    }

    #[test]
    fn a_silent_drive_sends_nothing_while_the_others_answer() {
        let (_bus, mut node, mut controller) = rig();
        node.set_drive_silent(Joint::KneeR, true);
        controller.transmit(&command([0.0; 4])).unwrap();
        node.poll().unwrap();
        let joints: Vec<Joint> = drain(&mut controller)
            .into_iter()
            .filter_map(|m| match m {
                Message::DriveFeedback { joint, .. } => Some(joint),
                Message::Heartbeat {
                    node: Node::Drive(j),
                    ..
                } => Some(j),
                _ => None,
            })
            .collect();
        assert_eq!(joints.len(), 6);
        assert!(!joints.contains(&Joint::KneeR));
    }

    /// Through the bus the controller reads each joint one period old and at the codec's
    /// resolution, the hip every second period. The reference is the simulator's own state,
    /// recorded before each step, rounded as the DBC's scales say (0.1 mrad, 0.01 rad/s, 10 µm).
    #[test]
    fn a_bus_plant_reads_every_joint_one_period_old_at_the_codecs_resolution() {
        use footfall_hal::robot::{Boom, JointEncoders, JointMotors, Robot};
        let mut plant = BusPlant::new(five_link_sim());
        let plant_period_us = plant.period_us;
        let start = plant.sim().world().state();
        plant.reset(start).unwrap();
        let mut truth = Vec::new();
        let mut hip_stamps = Vec::new();
        let mut behind = 0;
        for k in 0..40u32 {
            // What the simulator is at before this period's step.
            let mut sim = plant.sim().clone();
            truth.push((
                sim.read_joint(Joint::HipL).unwrap().value,
                sim.read_hip().unwrap().value,
            ));
            let torques = JointTorques([0.3, -0.2, 0.1, 0.4]);
            plant.robot().set_torques(&torques).unwrap();
            plant.step().unwrap();
            let robot = plant.robot();
            let read = robot.read_joint(Joint::HipL).unwrap();
            // The answer to this period's COMMAND: the state before the step, now one period old.
            let (then, hip_then) = truth[k as usize];
            assert!(
                (read.value.angle_rad - then.angle_rad).abs() <= 0.5e-4 + 1e-7,
                "{k}"
            );
            assert!(
                (read.value.velocity_rad_s - then.velocity_rad_s).abs() <= 0.5e-2 + 1e-6,
                "{k}"
            );
            // Exactly on the codec's grid.
            let counts = read.value.angle_rad / 1e-4;
            assert!((counts - counts.round()).abs() < 1e-2, "{counts}");
            // Sent at this period's COMMAND, one period before the client read it: stamped at
            // its arrival then.
            let sent = Instant::from_ticks(robot.now().as_ticks() - plant_period_us);
            let hip = robot.read_hip().unwrap();
            if hip.stamp == sent {
                hip_stamps.push(k);
                assert!((hip.value.x_m - hip_then.x_m).abs() <= 0.5e-5 + 1e-8, "{k}");
            }
            assert_eq!(read.stamp, sent, "stamped when it arrived");
            // And not the state after the step (the velocity moves the angle each period).
            let mut sim = plant.sim().clone();
            let now_state = sim.read_joint(Joint::HipL).unwrap().value;
            if (read.value.angle_rad - now_state.angle_rad).abs() > 1e-4 {
                behind += 1;
            }
        }
        assert!(
            behind > 30,
            "only {behind} of 40 readings were behind the simulator"
        );
        // The boom answers every second COMMAND (500 Hz).
        assert_eq!(hip_stamps.len(), 20, "{hip_stamps:?}");
        assert!(hip_stamps.windows(2).all(|w| w[1] - w[0] == 2));
    }
}
