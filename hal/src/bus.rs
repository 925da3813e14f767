//! The bus client: the robot traits over a CAN bus, generic over embedded-can.
//!
//! [`BusRobot`] is the controller's side of the [`crate::protocol`]. It implements [`Robot`] on
//! top of any [`embedded_can::nb::Can`]: SocketCAN on Linux (`footfall_hal::socketcan`, feature
//! `socketcan`), a CAN peripheral's HAL on a board, an in-memory bus in tests.
//!
//! ```text
//!  each tick (1 kHz):
//!    bus.poll(now)            drain received frames (bounded), stamp each reading with its
//!                             arrival (the driver's, else `now`);
//!                             send the controller's heartbeat and blob status when due
//!    read_sensors(&mut bus)   the newest reading of every node, with its stamp
//!    controller.tick(…)
//!    apply(&mut bus, &cmd)    one COMMAND frame: all torques packed, or torque-off
//! ```
//!
//! Time is passed in: the client has no clock. A reading's time is its arrival: the driver
//! tells it ([`StampedReceive`]: the kernel's receive stamp on SocketCAN, the RX interrupt's on a
//! board), so a frame that waited in a queue through a stall is as old as it is, not fresh;
//! a driver that cannot tell ([`Unstamped`]) stamps with the poll's `now`. A node that stops
//! answering is not an error
//! here: its last reading stays, with its old stamp, and the controller's safety gate turns the
//! stale reading into torque-off. A drive that reports a fault makes reads of its joint fail
//! ([`ErrorKind::DeviceFault`]); an `EMERGENCY_STOP` frame from any node latches: the client
//! sends torque-off at once, and every read and every torque command fails until
//! [`BusRobot::clear_emergency_stop`]. Frames that do not decode are counted
//! ([`BusStats::malformed`]) and ignored.
//!
//! The client is also the receiving end of segmented transfers: give it storage with
//! [`BusRobot::with_blob_storage`] and a policy sent by the tool appears in
//! [`BusRobot::blob`].

use core::fmt;

use embedded_can::nb::Can;
use embedded_can::{Frame, Id};

use crate::drives::client::{
    AxisCondition, DriveError, DriveSet, Drives, FootfallOnly, Frames, Received,
};
use crate::drives::description::{FootSwitches, RobotBus};
use crate::protocol::ids::Node;
use crate::protocol::schedule::{EMERGENCY_STOP_REPEAT_US, HEARTBEAT_PERIOD_US};
use crate::protocol::segmented::{BlobKind, Reassembler, STATUS_MIN_INTERVAL_US};
use crate::protocol::{
    self, ClearRepr, CommandRepr, EmergencyStopRepr, ErrorCode, FaultCode, HeartbeatRepr, Message,
    NodeState, RawFrame, SegmentRepr, TransferStatusRepr,
};
use crate::robot::{
    Boom, Error, ErrorKind, ErrorType, FootContacts, JointEncoders, JointMotors, Robot,
};
use crate::types::{
    Duration, HipPosition, Instant, Joint, JointState, JointTorques, Leg, Sample, ServoTerms,
    Topology,
};

/// How the client runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusConfig {
    /// Which robot is on the bus: its joints' drives, where the foot switches are.
    pub robot: RobotBus,
    /// The controller's heartbeat period, µs (the protocol's 100 ms).
    pub heartbeat_period_us: u32,
    /// Most frames one [`BusRobot::poll`] drains, so that a flood cannot stall the control
    /// loop. 64: a cycle brings 4–8 frames; the rest of a burst waits for the next poll.
    pub max_frames_per_poll: usize,
}

impl BusConfig {
    /// The defaults for Footfall's own robot with `topology` ([`RobotBus::builtin`]).
    pub const fn new(topology: Topology) -> Self {
        BusConfig::with_robot(RobotBus::builtin(topology))
    }

    /// The defaults for `robot` (a description [`RobotBus::validate`] accepted).
    pub const fn with_robot(robot: RobotBus) -> Self {
        BusConfig {
            robot,
            heartbeat_period_us: HEARTBEAT_PERIOD_US,
            max_frames_per_poll: 64,
        }
    }
}

impl BusConfig {
    /// The robot's joints.
    pub const fn topology(&self) -> Topology {
        self.robot.topology
    }
}

impl Default for BusConfig {
    /// The 5-link robot, the paper's main one.
    fn default() -> Self {
        BusConfig::new(Topology::HipsAndKnees)
    }
}

/// The receive side of a CAN driver that knows when each frame arrived.
///
/// embedded-can's `receive` carries no time, and a reading's time is its arrival
/// (docs/protocol.md): a frame that waited in a queue is as old as its wait. Drivers that can
/// tell implement this: SocketCAN (the kernel's receive stamp), a board's RX queue (the
/// interrupt's stamp). [`Unstamped`] wraps a driver that cannot.
pub trait StampedReceive: Can {
    /// The next frame and when it arrived, on the clock of `now` (the caller's time of this
    /// call); `None` when the driver cannot tell, and the frame counts as arrived `now`.
    fn receive_stamped(
        &mut self,
        now: Instant,
    ) -> nb::Result<(Self::Frame, Option<Instant>), Self::Error>;

    /// Frames the driver knows it lost on receive since it started (a FIFO overrun, a full
    /// queue or socket): the client reports them in its heartbeat ([`BusStats::receive_lost`]).
    /// 0 for a driver that cannot tell.
    fn frames_lost(&self) -> u32 {
        0
    }

    /// Frames queued in the driver for the control cycle that is ending which have not gone out
    /// yet: dropped (their cycle is over), their count returned. The client calls it before each
    /// cycle's command ([`crate::tx`]). 0 for a driver without a queue of its own.
    fn expire_transmits(&mut self) -> usize {
        0
    }

    /// Drops every frame waiting in the driver's own transmit queue (an operator's clear: a
    /// stop queued before it must not reach a drive after the clear). Nothing to do for a
    /// driver without a queue.
    fn discard_transmits(&mut self) {}

    /// Moves frames waiting in the driver's own transmit queue into the hardware as far as it
    /// takes them, and returns how many still wait (a driver polled by its caller between
    /// cycles; one with a transmit interrupt pumps there). 0 for a driver without a queue.
    fn pump_transmits(&mut self) -> usize {
        0
    }

    /// The driver's transmit queue's counts, if it has one ([`crate::tx::Queued`]).
    fn transmit_stats(&self) -> Option<crate::tx::TxStats> {
        None
    }
}

/// A CAN driver that cannot tell when frames arrived (a peripheral polled in the tick, an
/// in-memory test double): every frame it gives counts as arrived when it was polled.
#[derive(Debug, Clone, Default)]
pub struct Unstamped<C>(pub C);

impl<C: Can> Can for Unstamped<C> {
    type Frame = C::Frame;
    type Error = C::Error;

    fn transmit(&mut self, frame: &C::Frame) -> nb::Result<Option<C::Frame>, C::Error> {
        self.0.transmit(frame)
    }

    fn receive(&mut self) -> nb::Result<C::Frame, C::Error> {
        self.0.receive()
    }
}

impl<C: Can> StampedReceive for Unstamped<C> {
    fn receive_stamped(
        &mut self,
        _now: Instant,
    ) -> nb::Result<(C::Frame, Option<Instant>), C::Error> {
        self.0.receive().map(|frame| (frame, None))
    }
}

/// What the client has seen and done since it started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BusStats {
    /// Frames received, malformed ones included.
    pub frames_received: u32,
    /// Frames handed to the driver.
    pub frames_sent: u32,
    /// Received frames that did not decode and were ignored.
    pub malformed: u32,
    /// Why the last malformed frame was refused.
    pub last_malformed: Option<protocol::Error>,
    /// Errors the driver returned on receive (error frames, bus-off, I/O).
    pub receive_errors: u32,
    /// Frames the driver displaced from its transmit queue that could not be sent later.
    pub transmit_dropped: u32,
    /// Times a node restarted: its heartbeat said `Boot`, or its sequence went back.
    pub node_restarts: u32,
    /// Frames the driver lost on receive ([`StampedReceive::frames_lost`]), as of the last
    /// poll; the client's heartbeat carries it (saturated at 255).
    pub receive_lost: u32,
    /// Frames still in the driver's transmit queue when their cycle ended, dropped
    /// ([`StampedReceive::expire_transmits`]).
    pub transmit_late: u32,
    /// Cycles whose frames did not all go out before the next cycle began.
    pub late_cycles: u32,
    /// `CLEAR` frames from a node other than the tool: ignored.
    pub clears_ignored: u32,
}

/// An error of the bus client.
#[derive(Debug, Clone, PartialEq)]
pub enum BusError<E> {
    /// The driver failed (an error frame, bus-off, an I/O error).
    Can(E),
    /// The driver's transmit queue is full.
    TransmitBusy,
    /// Frames missed their cycle (still queued when the next began) for
    /// [`crate::tx::LATE_CYCLES_FAULT`] cycles in a row: the bus cannot carry the schedule.
    TransmitLate(u32),
    /// The robot has no such joint.
    Unsupported(Joint),
    /// A value cannot be put on the wire (a torque NaN or beyond ±32.767 N·m); torque-off was
    /// sent instead.
    Encode(protocol::Error),
    /// The joint's drive reports a fault.
    DriveFault(Joint),
    /// The joint's drive (an ODrive axis) is in a procedure of its own: its power-up or a
    /// calibration. Its reads wait for it to end.
    DriveBusy(Joint),
    /// The joint's drive (an ODrive axis) has been in a procedure of its own for
    /// [`crate::drives::client::PROCEDURE_TIMEOUT_US`]: a fault.
    DriveStuck(Joint),
    /// The joint's drive restarted (its heartbeat said `Boot`, or its sequence went back): what
    /// it knew is gone, and it stays refused until a new client.
    DriveRestarted(Joint),
    /// An emergency stop is latched.
    EmergencyStop(EmergencyStopRepr),
    /// The joint's drive is an ODrive or MIT drive, and this client is
    /// [`FootfallOnly`]: build it with [`Drives`] ([`BusRobot::with_blob_storage`]).
    DriveKindUnsupported(Joint),
    /// An ODrive or MIT drive cannot take the command (a torque beyond its encoding range);
    /// torque-off was sent instead.
    DriveEncode(DriveError),
    /// The driver's frame type refused a classic CAN frame.
    FrameType,
}

impl<E: embedded_can::Error> Error for BusError<E> {
    fn kind(&self) -> ErrorKind {
        match self {
            BusError::Can(_) | BusError::TransmitBusy | BusError::TransmitLate(_) => ErrorKind::Bus,
            BusError::Unsupported(_) | BusError::DriveKindUnsupported(_) => ErrorKind::Unsupported,
            BusError::Encode(_) | BusError::DriveEncode(_) => ErrorKind::OutOfRange,
            BusError::DriveFault(_)
            | BusError::DriveBusy(_)
            | BusError::DriveStuck(_)
            | BusError::DriveRestarted(_)
            | BusError::EmergencyStop(_) => ErrorKind::DeviceFault,
            BusError::FrameType => ErrorKind::Other,
        }
    }
}

impl<E: fmt::Debug> fmt::Display for BusError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BusError::Can(e) => write!(f, "CAN driver error: {e:?}"),
            BusError::TransmitBusy => f.write_str(
                "CAN transmit queue full: the bus is jammed or off (check its wiring, its \
                 termination and that every node runs at 1 Mbit/s)",
            ),
            BusError::TransmitLate(n) => write!(
                f,
                "frames missed their control cycle {n} cycles in a row: the bus is busier than \
                 the schedule allows (see `footfall-controller` for the bus load; put a leg's \
                 drives on a second bus)"
            ),
            BusError::Unsupported(j) => write!(f, "the robot has no {j:?}"),
            BusError::DriveKindUnsupported(j) => write!(
                f,
                "the {j:?} drive is an ODrive or MIT drive, which this build's bus client \
                 (FootfallOnly) does not run: build it with footfall_hal::drives::client::Drives"
            ),
            BusError::Encode(e) => write!(f, "cannot encode the command ({e}); torque-off sent"),
            BusError::DriveFault(j) => write!(f, "the {j:?} drive reports a fault"),
            BusError::DriveBusy(j) => write!(
                f,
                "the {j:?} drive (ODrive) is in a procedure of its own (power-up, calibration): \
                 its reads wait for it to end"
            ),
            BusError::DriveStuck(j) => write!(
                f,
                "the {j:?} drive (ODrive) has been in a procedure of its own (power-up, \
                 calibration) for {} s: see its state with `footfall-controller check`, finish \
                 or stop the procedure in odrivetool, or turn off its axis.config.startup_* \
                 flags, then restart the controller",
                crate::drives::client::PROCEDURE_TIMEOUT_US / 1_000_000
            ),
            BusError::DriveRestarted(j) => write!(
                f,
                "the {j:?} drive restarted (its heartbeat sequence began again): check its \
                 power and wiring, then restart the controller"
            ),
            BusError::EmergencyStop(e) => {
                write!(f, "emergency stop from {} ({})", e.source_name(), e.reason)
            }
            BusError::FrameType => f.write_str("the driver's frame type refused a CAN frame"),
            BusError::DriveEncode(e) => write!(f, "cannot send the command ({e}); torque-off sent"),
        }
    }
}

impl<E: fmt::Debug> core::error::Error for BusError<E> {}

/// The robot on the far side of a CAN bus.
///
/// `B` is the storage of the segmented-transfer reassembler (no storage by default: every
/// transfer is refused as too large).
pub struct BusRobot<C: StampedReceive, B = [u8; 0], D: DriveSet = Drives> {
    can: C,
    config: BusConfig,
    now: Instant,
    joints: [Sample<JointState>; 4],
    drive_fault: [bool; 4],
    // An ODrive axis in a procedure of its own (busy), or for too long (stuck).
    drive_busy: [bool; 4],
    drive_stuck: [bool; 4],
    drive_restarted: [bool; 4],
    contacts: [Sample<bool>; 2],
    hip: Sample<HipPosition>,
    heartbeats: [Option<Sample<HeartbeatRepr>>; 7],
    emergency_stop: Option<EmergencyStopRepr>,
    last_emergency_stop: Option<Instant>,
    // The tool's last CLEAR, until the controller takes it.
    clear_request: Option<ClearRepr>,
    torque_on: bool,
    fault: ErrorCode,
    heartbeat_sequence: u8,
    last_heartbeat: Option<Instant>,
    displaced: Option<C::Frame>,
    reassembler: Reassembler<B>,
    pending_status: Option<TransferStatusRepr>,
    last_status: Option<Instant>,
    stats: BusStats,
    // The ODrive and MIT drives, if any (`foreign`).
    drives: D,
    foreign: bool,
    // Joints described with a drive `D` does not run (bit j).
    unrun_bits: u8,
    last_drive_stop: Option<Instant>,
    // Consecutive cycles with frames that missed their cycle.
    late_run: u32,
    // Per joint, worked out once from the description (which the client never changes): whether
    // its DRIVE_FEEDBACK is read (a Footfall drive the robot has), and whether that carries its
    // leg's foot switch; and whether the boom's feedback does. The test of every frame received.
    reads_feedback: [bool; 4],
    switch_in_feedback: [bool; 4],
    switches_from_boom: bool,
}

impl<C: StampedReceive> BusRobot<C> {
    /// A client on `can` that refuses blob transfers.
    pub fn new(can: C, config: BusConfig) -> Self {
        BusRobot::with_blob_storage(can, config, [])
    }
}

impl<C: StampedReceive, B: AsRef<[u8]> + AsMut<[u8]>> BusRobot<C, B, FootfallOnly> {
    /// A client for Footfall's own robot only: no state and no test in the tick for ODrive or
    /// MIT drives (the board's). A joint `config` describes with one of those is never read,
    /// and every poll says so.
    pub fn footfall_only(can: C, config: BusConfig, storage: B) -> Self {
        BusRobot::with_drive_set(can, config, storage)
    }
}

impl<C: StampedReceive, B: AsRef<[u8]> + AsMut<[u8]>> BusRobot<C, B> {
    /// A client on `can` that accepts blobs up to `storage.len()` bytes.
    pub fn with_blob_storage(can: C, config: BusConfig, storage: B) -> Self {
        BusRobot::with_drive_set(can, config, storage)
    }
}

impl<C: StampedReceive, B: AsRef<[u8]> + AsMut<[u8]>, D: DriveSet> BusRobot<C, B, D> {
    /// A client on `can` with blob storage `storage` and the drive set `D`.
    pub fn with_drive_set(can: C, config: BusConfig, storage: B) -> Self {
        BusRobot {
            can,
            config,
            now: Instant::from_ticks(0),
            joints: [Sample::default(); 4],
            drive_fault: [false; 4],
            drive_busy: [false; 4],
            drive_stuck: [false; 4],
            drive_restarted: [false; 4],
            contacts: [Sample::default(); 2],
            hip: Sample::default(),
            heartbeats: [None; 7],
            emergency_stop: None,
            last_emergency_stop: None,
            clear_request: None,
            torque_on: false,
            fault: ErrorCode::None,
            heartbeat_sequence: 0,
            last_heartbeat: None,
            displaced: None,
            reassembler: Reassembler::new(storage),
            pending_status: None,
            last_status: None,
            stats: BusStats::default(),
            drives: D::for_robot(config.robot),
            foreign: D::ENABLED && !config.robot.all_footfall(),
            unrun_bits: if D::ENABLED {
                0
            } else {
                Joint::ALL.iter().fold(0, |bits, &j| {
                    let unrun = config.robot.topology.has(j) && !reads_feedback(&config.robot, j);
                    bits | u8::from(unrun) << j.index()
                })
            },
            last_drive_stop: None,
            late_run: 0,
            reads_feedback: Joint::ALL.map(|j| reads_feedback(&config.robot, j)),
            switch_in_feedback: Joint::ALL.map(|j| {
                reads_feedback(&config.robot, j)
                    && config.robot.foot_switches == FootSwitches::Drives
                    && carries_switch(config.robot.topology, j)
            }),
            switches_from_boom: config.robot.foot_switches == FootSwitches::Boom,
        }
    }

    /// Drains received frames (at most [`BusConfig::max_frames_per_poll`]), stamping every
    /// reading with its frame's arrival as the driver tells it (`now` if it cannot, and never
    /// later than `now`), and sends what is due: a frame the driver displaced earlier, the
    /// heartbeat, a blob status. Returns the number of frames drained, or the first driver
    /// error met (the frames around it are still processed).
    pub fn poll(&mut self, now: Instant) -> Result<usize, BusError<C::Error>> {
        self.poll_stamping(now, None)
    }

    /// [`BusRobot::poll`] on a simulated clock (lockstep): every frame drained counts as arrived
    /// at `arrival` (at most `now`), whatever the driver says. The caller knows when the nodes
    /// sent what is there (in lockstep, at the COMMAND they answer), and the driver's stamps
    /// are on the wall clock, not the simulated one.
    pub fn poll_arrived(
        &mut self,
        now: Instant,
        arrival: Instant,
    ) -> Result<usize, BusError<C::Error>> {
        self.poll_stamping(now, Some(arrival))
    }

    fn poll_stamping(
        &mut self,
        now: Instant,
        arrival: Option<Instant>,
    ) -> Result<usize, BusError<C::Error>> {
        self.now = now;
        // A stamp from the future is a clock bug of the driver: it counts as now.
        let arrival = arrival.map(|at| at.min(now));
        let mut first_error = None;
        let mut drained = 0;
        while drained < self.config.max_frames_per_poll {
            match self.can.receive_stamped(now) {
                Ok((frame, stamp)) => {
                    drained += 1;
                    let at = match arrival {
                        Some(at) => at,
                        None => stamp.map_or(now, |at| at.min(now)),
                    };
                    self.handle(&frame, at);
                }
                Err(nb::Error::WouldBlock) => break,
                Err(nb::Error::Other(e)) => {
                    drained += 1;
                    self.stats.receive_errors = self.stats.receive_errors.saturating_add(1);
                    first_error.get_or_insert(BusError::Can(e));
                }
            }
        }
        self.stats.receive_lost = self.can.frames_lost();
        // A joint described with a drive this client does not run never has a reading (the
        // gate finds it stale): every poll says why.
        if !D::ENABLED && self.unrun_bits != 0 {
            let joint = Joint::ALL[self.unrun_bits.trailing_zeros() as usize & 3];
            first_error.get_or_insert(BusError::DriveKindUnsupported(joint));
        }
        if let Err(e) = self.send_due(now) {
            first_error.get_or_insert(e);
        }
        match first_error {
            Some(e) => Err(e),
            None => Ok(drained),
        }
    }

    // Out of line, and so are the arms of the frames that come a few times a second: the poll
    // loop keeps its registers, and a feedback frame, four or five of every cycle, is decoded
    // and stored without spilling them (on a Cortex-M4F ~70 instructions a tick fewer,
    // firmware/qemu/count.sh).
    #[inline(never)]
    fn handle(&mut self, frame: &C::Frame, stamp: Instant) {
        self.stats.frames_received = self.stats.frames_received.saturating_add(1);
        let message = match Message::from_can(frame) {
            Ok(m) => m,
            Err(e) => {
                // Any frame on the e-stop's identifier is a stop: a malformed one is obeyed
                // (with the reason "unknown") and counted as malformed as well.
                match protocol::emergency_stop_of(frame) {
                    Some(stop) => {
                        self.count_malformed(e);
                        Message::EmergencyStop(stop)
                    }
                    None => {
                        if !(D::ENABLED && self.foreign && self.on_drive_frame(frame, stamp)) {
                            self.count_malformed(e);
                        }
                        return;
                    }
                }
            }
        };
        match message {
            Message::DriveFeedback { joint, feedback } if self.reads_feedback[joint.index()] => {
                self.joints[joint.index()] = Sample {
                    value: feedback.state(),
                    stamp,
                };
                self.drive_fault[joint.index()] = feedback.fault;
                if self.switch_in_feedback[joint.index()] {
                    self.contacts[joint.leg().index()] = Sample {
                        value: feedback.foot_switch,
                        stamp,
                    };
                }
            }
            Message::BoomFeedback(boom) => {
                self.hip = Sample {
                    value: boom.hip(),
                    stamp,
                };
                if self.switches_from_boom
                    && let Some(switches) = boom.foot_switches
                {
                    self.contacts = switches.map(|value| Sample { value, stamp });
                }
            }
            Message::Heartbeat { node, heartbeat } => self.on_heartbeat(node, heartbeat, stamp),
            Message::EmergencyStop(stop) => self.on_emergency_stop(stop),
            Message::Clear(clear) => self.on_clear(clear),
            Message::BlobSegment(segment) => self.on_segment(&segment),
            // Feedback of a joint this robot lacks, another node's COMMAND (a second
            // controller?) or a status meant for the tool: valid, not ours.
            Message::DriveFeedback { .. } | Message::Command(_) | Message::BlobStatus(_) => {}
        }
    }

    // A frame of an ODrive or MIT drive: true if it was one of theirs (read, or counted
    // malformed here).
    #[inline(never)]
    fn on_drive_frame(&mut self, frame: &C::Frame, stamp: Instant) -> bool {
        let Ok((id, data)) = protocol::classic_data(frame) else {
            return false;
        };
        let Some(drives) = self.drives.drives_mut() else {
            return false;
        };
        match drives.receive(id.as_raw(), data, stamp) {
            Received::NotOurs => return false,
            Received::State(joint, state) => {
                self.joints[joint.index()] = Sample {
                    value: state,
                    stamp,
                };
            }
            Received::MitState {
                joint,
                state,
                fault,
            } => {
                self.joints[joint.index()] = Sample {
                    value: state,
                    stamp,
                };
                // As a Footfall drive's fault bit: each reply says.
                self.drive_fault[joint.index()] = fault;
            }
            Received::Heartbeat {
                joint,
                condition,
                dropped_out,
            } => {
                self.set_condition(joint, condition);
                if dropped_out && self.torque_on && !self.drive_restarted[joint.index()] {
                    self.stats.node_restarts = self.stats.node_restarts.saturating_add(1);
                    self.drive_restarted[joint.index()] = true;
                }
            }
            Received::Ignored => {}
            Received::Malformed(_) => {
                self.stats.malformed = self.stats.malformed.saturating_add(1);
            }
        }
        true
    }

    fn set_condition(&mut self, joint: Joint, condition: AxisCondition) {
        let i = joint.index();
        self.drive_fault[i] = condition == AxisCondition::Fault;
        self.drive_busy[i] = condition == AxisCondition::Busy;
        self.drive_stuck[i] = condition == AxisCondition::Stuck;
    }

    #[inline(never)]
    fn on_heartbeat(&mut self, node: Node, heartbeat: HeartbeatRepr, stamp: Instant) {
        let slot = &mut self.heartbeats[node_slot(node)];
        if restarted(slot.map(|last| last.value), heartbeat) {
            self.stats.node_restarts = self.stats.node_restarts.saturating_add(1);
            if let Node::Drive(joint) = node
                && self.config.topology().has(joint)
            {
                self.drive_restarted[joint.index()] = true;
            }
        }
        *slot = Some(Sample {
            value: heartbeat,
            stamp,
        });
    }

    #[cold]
    #[inline(never)]
    fn on_emergency_stop(&mut self, stop: EmergencyStopRepr) {
        self.emergency_stop.get_or_insert(stop);
        if D::ENABLED && self.foreign && self.last_drive_stop.is_none() {
            let _ = self.send_drive_stops(self.now);
        }
        // The drives stop on the e-stop frame themselves; this makes sure that the next
        // COMMAND they see says the same. A failure shows at the next command.
        let _ = self.send_torque_off();
    }

    // An operator's clear is the tool's alone: from anyone else it is counted and ignored.
    #[cold]
    #[inline(never)]
    fn on_clear(&mut self, clear: ClearRepr) {
        if clear.source == Node::Tool {
            self.clear_request = Some(clear);
        } else {
            self.stats.clears_ignored = self.stats.clears_ignored.saturating_add(1);
        }
    }

    #[inline(never)]
    fn on_segment(&mut self, segment: &SegmentRepr) {
        let outcome = self.reassembler.receive(segment);
        if let Some(status) = self.reassembler.status_for(&outcome) {
            self.pending_status = Some(status);
        }
    }

    fn send_due(&mut self, now: Instant) -> Result<(), BusError<C::Error>> {
        if let Some(frame) = self.displaced.take() {
            match self.can.transmit(&frame) {
                Ok(None) => self.count_sent(),
                Ok(Some(other)) => {
                    self.count_sent();
                    self.displaced = Some(other);
                }
                Err(nb::Error::WouldBlock) => self.displaced = Some(frame),
                Err(nb::Error::Other(e)) => {
                    self.stats.transmit_dropped = self.stats.transmit_dropped.saturating_add(1);
                    return Err(BusError::Can(e));
                }
            }
        }
        // The controller's own e-stop is repeated while it is latched, for nodes that start
        // later (another node's e-stop is that node's to repeat).
        if let Some(stop) = self.emergency_stop
            && stop.source == Some(Node::Controller)
            && due(self.last_emergency_stop, now, EMERGENCY_STOP_REPEAT_US)
        {
            match self.transmit(Message::EmergencyStop(stop).emit()) {
                Ok(()) => self.last_emergency_stop = Some(now),
                Err(BusError::TransmitBusy) => {}
                Err(e) => return Err(e),
            }
        }
        // Foreign drives do not hear Footfall's e-stop: while any stop is latched, theirs is
        // sent for them at the same rate.
        if D::ENABLED
            && self.foreign
            && self.emergency_stop.is_some()
            && due(self.last_drive_stop, now, EMERGENCY_STOP_REPEAT_US)
        {
            self.send_drive_stops(now)?;
        }
        if due(self.last_heartbeat, now, self.config.heartbeat_period_us) {
            let heartbeat = Message::Heartbeat {
                node: Node::Controller,
                heartbeat: self.own_heartbeat(),
            };
            match self.transmit(heartbeat.emit()) {
                Ok(()) => {
                    self.last_heartbeat = Some(now);
                    self.heartbeat_sequence = self.heartbeat_sequence.wrapping_add(1);
                }
                // Queue full: try again at the next poll.
                Err(BusError::TransmitBusy) => {}
                Err(e) => return Err(e),
            }
        }
        if let Some(status) = self.pending_status
            && due(self.last_status, now, STATUS_MIN_INTERVAL_US)
        {
            match self.transmit(Message::BlobStatus(status).emit()) {
                Ok(()) => {
                    self.last_status = Some(now);
                    self.pending_status = None;
                }
                Err(BusError::TransmitBusy) => {}
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    fn own_heartbeat(&self) -> HeartbeatRepr {
        let (state, code) = match (self.emergency_stop, self.fault) {
            (Some(stop), _) => (NodeState::EmergencyStop, stop.reason),
            (None, ErrorCode::None) if self.torque_on => (NodeState::Operational, ErrorCode::None),
            (None, ErrorCode::None) => (NodeState::Ready, ErrorCode::None),
            (None, code) => (NodeState::Fault, code),
        };
        HeartbeatRepr {
            state,
            code,
            sequence: self.heartbeat_sequence,
            rx_lost: u8::try_from(self.stats.receive_lost).unwrap_or(u8::MAX),
        }
    }

    fn count_malformed(&mut self, e: protocol::Error) {
        self.stats.malformed = self.stats.malformed.saturating_add(1);
        self.stats.last_malformed = Some(e);
    }

    fn count_sent(&mut self) {
        self.stats.frames_sent = self.stats.frames_sent.saturating_add(1);
    }

    fn transmit(&mut self, raw: RawFrame) -> Result<(), BusError<C::Error>> {
        let frame: C::Frame = raw.to_can().ok_or(BusError::FrameType)?;
        match self.can.transmit(&frame) {
            Ok(None) => {}
            Ok(Some(displaced)) => {
                // The driver made room by taking back a lower-priority frame: send it later.
                // If one is already waiting, keep the more urgent (lower identifier).
                if let Some(waiting) = self.displaced.take() {
                    self.stats.transmit_dropped = self.stats.transmit_dropped.saturating_add(1);
                    let keep = if raw_id(&waiting) <= raw_id(&displaced) {
                        waiting
                    } else {
                        displaced
                    };
                    self.displaced = Some(keep);
                } else {
                    self.displaced = Some(displaced);
                }
            }
            Err(nb::Error::WouldBlock) => return Err(BusError::TransmitBusy),
            Err(nb::Error::Other(e)) => return Err(BusError::Can(e)),
        }
        self.count_sent();
        Ok(())
    }

    fn send_torque_off(&mut self) -> Result<(), BusError<C::Error>> {
        self.torque_on = false;
        if D::ENABLED && self.foreign {
            return self.send_foreign_torque_off();
        }
        self.transmit(Message::Command(CommandRepr::TORQUE_OFF).emit())
    }

    // The ODrive and MIT drives' torque-off, then the COMMAND if some joints have Footfall
    // drives. Out of line: the frames' buffer stays off the stack of Footfall's own robot.
    #[inline(never)]
    fn send_foreign_torque_off(&mut self) -> Result<(), BusError<C::Error>> {
        let Some(drives) = self.drives.drives_mut() else {
            return Ok(());
        };
        let frames = drives.off_frames(self.now);
        let sent = self.transmit_all(&frames);
        // The COMMAND goes even if a drive's frame did not.
        if self.config.robot.any_footfall() {
            self.transmit(Message::Command(CommandRepr::TORQUE_OFF).emit())?;
        }
        sent
    }

    // The ODrive and MIT drives' own stop, for a latched e-stop they do not hear.
    #[cold]
    #[inline(never)]
    fn send_drive_stops(&mut self, now: Instant) -> Result<(), BusError<C::Error>> {
        let Some(drives) = self.drives.drives_mut() else {
            return Ok(());
        };
        let frames = drives.stop_frames();
        self.last_drive_stop = Some(now);
        self.transmit_all(&frames)
    }

    // Sends `frames` in order; the first error, after trying them all.
    fn transmit_all(&mut self, frames: &Frames) -> Result<(), BusError<C::Error>> {
        let mut first = Ok(());
        for frame in frames {
            if let Err(e) = self.transmit(*frame) {
                first = first.and(Err(e));
            }
        }
        first
    }

    /// Sends an `EMERGENCY_STOP` from the controller and torque-off, and latches the stop here
    /// too; [`BusRobot::poll`] repeats the frame every 100 ms while it is latched. If another
    /// stop is already latched, that one is kept (and sent).
    pub fn send_emergency_stop(&mut self, reason: ErrorCode) -> Result<(), BusError<C::Error>> {
        let stop = EmergencyStopRepr {
            source: Some(Node::Controller),
            // An e-stop always has a reason.
            reason: match reason {
                ErrorCode::None => ErrorCode::Gate(FaultCode::EmergencyStop),
                r => r,
            },
        };
        let stop = *self.emergency_stop.get_or_insert(stop);
        self.transmit(Message::EmergencyStop(stop).emit())?;
        self.last_emergency_stop = Some(self.now);
        if D::ENABLED && self.foreign {
            self.send_drive_stops(self.now)?;
        }
        self.send_torque_off()
    }

    /// The latched emergency stop, if any.
    pub fn emergency_stop(&self) -> Option<EmergencyStopRepr> {
        self.emergency_stop
    }

    /// Clears a latched emergency stop and the ODrive axes' latched errors (an operator's
    /// decision): each axis gets `Clear_Errors` before its next closed-loop request. Torque
    /// stays off until the next command.
    pub fn clear_emergency_stop(&mut self) {
        self.can.discard_transmits();
        self.emergency_stop = None;
        self.last_emergency_stop = None;
        self.last_drive_stop = None;
        let now = self.now;
        if let Some(drives) = self.drives.drives_mut() {
            drives.operator_clear();
            for joint in Joint::ALL {
                if let Some(condition) = self
                    .drives
                    .drives()
                    .and_then(|d| d.odrive_condition(joint, now))
                {
                    self.set_condition(joint, condition);
                }
            }
        }
    }

    /// When each joint's newest reading and the hip's arrived, whatever is latched: for a
    /// host that paces itself by the nodes' answers (lockstep with a simulator), which the
    /// reads do not give while an e-stop or a fault is latched. A joint never heard is at 0.
    pub fn answer_stamps(&self) -> ([Instant; 4], Instant) {
        (self.joints.map(|s| s.stamp), self.hip.stamp)
    }

    /// The tool's `CLEAR` received since the last call, if any (the last one, if several came):
    /// the controller decides what it clears ([`BusRobot::clear_emergency_stop`] for the
    /// e-stop). A `CLEAR` from any other node never shows here ([`BusStats::clears_ignored`]).
    pub fn take_clear_request(&mut self) -> Option<ClearRepr> {
        self.clear_request.take()
    }

    /// The ODrive and MIT drives' state as the client knows it (their heartbeats, for a
    /// bring-up tool).
    pub fn drives(&self) -> Option<&Drives> {
        self.drives.drives()
    }

    /// Sets the fault the controller's heartbeat reports ([`ErrorCode::None`] clears it).
    pub fn set_fault(&mut self, code: ErrorCode) {
        self.fault = code;
    }

    /// The last heartbeat of `node`, stamped when it was received.
    pub fn heartbeat(&self, node: Node) -> Option<Sample<HeartbeatRepr>> {
        self.heartbeats[node_slot(node)]
    }

    /// A blob that arrived complete with a matching CRC, if any.
    pub fn blob(&self) -> Option<(BlobKind, &[u8])> {
        self.reassembler.blob()
    }

    /// Drops the completed blob, so that the next transfer is accepted.
    pub fn release_blob(&mut self) {
        self.reassembler.release();
    }

    /// What the client has seen and done.
    pub fn stats(&self) -> &BusStats {
        &self.stats
    }

    /// The configuration.
    pub fn config(&self) -> &BusConfig {
        &self.config
    }

    /// The driver.
    pub fn can(&self) -> &C {
        &self.can
    }

    /// Hands the driver's queued frames to the hardware as far as it takes them
    /// ([`StampedReceive::pump_transmits`]); the frames still waiting for this cycle.
    pub fn pump_transmits(&mut self) -> usize {
        self.can.pump_transmits()
    }

    /// The driver, mutably (to reconfigure it, or to inject frames in tests).
    pub fn can_mut(&mut self) -> &mut C {
        &mut self.can
    }

    /// Gives the driver back.
    pub fn into_inner(self) -> C {
        self.can
    }

    // A robot with ODrive or MIT drives: their frames (each torque in f32, to its drive's own
    // codec and range), then, if some joints have Footfall drives, the COMMAND with their
    // torques (the others' slots off). A torque one of them cannot take sends torque-off.
    #[inline(never)]
    fn set_foreign_torques(
        &mut self,
        torques: &JointTorques,
        terms: Option<&ServoTerms>,
    ) -> Result<(), BusError<C::Error>> {
        let mut footfall = *torques;
        for (joint, d) in self.config.robot.present() {
            if d.drive != crate::drives::description::Drive::Footfall {
                footfall.set(joint, 0.0);
            }
        }
        let mut command = match CommandRepr::from_torques(&footfall, self.config.topology()) {
            Ok(command) => command,
            Err(e) => {
                self.send_torque_off()?;
                return Err(BusError::Encode(e));
            }
        };
        for (joint, d) in self.config.robot.present() {
            if d.drive != crate::drives::description::Drive::Footfall {
                command.joints[joint.index()] = protocol::JointCommand::Off;
            }
        }
        let now = self.now;
        let Some(drives) = self.drives.drives_mut() else {
            return Ok(());
        };
        let frames = match drives.servo_frames(torques, terms, now) {
            Ok(frames) => frames,
            Err(e) => {
                self.send_torque_off()?;
                return Err(BusError::DriveEncode(e));
            }
        };
        self.torque_on = true;
        let sent = self.transmit_all(&frames);
        if self.config.robot.any_footfall() {
            self.transmit(Message::Command(command).emit())?;
        }
        sent
    }

    // A cycle's command is about to go: what the last cycle queued and could not send is
    // dropped and counted; frames late [`crate::tx::LATE_CYCLES_FAULT`] cycles in a row fail
    // the command (torque-off is sent).
    fn begin_cycle(&mut self) -> Result<(), BusError<C::Error>> {
        let late = self.can.expire_transmits();
        if late == 0 {
            self.late_run = 0;
            return Ok(());
        }
        self.stats.transmit_late = self.stats.transmit_late.saturating_add(late as u32);
        self.stats.late_cycles = self.stats.late_cycles.saturating_add(1);
        self.late_run = self.late_run.saturating_add(1);
        if self.late_run >= crate::tx::LATE_CYCLES_FAULT {
            self.send_torque_off()?;
            return Err(BusError::TransmitLate(self.late_run));
        }
        Ok(())
    }

    fn check_stop(&self) -> Result<(), BusError<C::Error>> {
        match self.emergency_stop {
            Some(stop) => Err(BusError::EmergencyStop(stop)),
            None => Ok(()),
        }
    }
}

impl<C: StampedReceive, B, D: DriveSet> fmt::Debug for BusRobot<C, B, D> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("BusRobot")
            .field("config", &self.config)
            .field("now", &self.now)
            .field("emergency_stop", &self.emergency_stop)
            .field("torque_on", &self.torque_on)
            .field("stats", &self.stats)
            .field("reassembler", &self.reassembler)
            .finish_non_exhaustive()
    }
}

/// The drive a leg's foot switch is wired to: its most distal joint's.
pub const fn switch_drive(topology: Topology, leg: Leg) -> Joint {
    match topology {
        Topology::HipsAndKnees => Joint::knee(leg),
        Topology::HipsOnly => Joint::hip(leg),
    }
}

// Whether the client reads `joint`'s DRIVE_FEEDBACK: the robot has the joint and a Footfall
// drive on it.
fn reads_feedback(robot: &RobotBus, joint: Joint) -> bool {
    robot.topology.has(joint)
        && robot.joint(joint).drive == crate::drives::description::Drive::Footfall
}

/// Whether `joint`'s drive is the one its leg's foot switch is wired to ([`switch_drive`]),
/// without building the joint to compare: the test of every drive frame received.
const fn carries_switch(topology: Topology, joint: Joint) -> bool {
    match topology {
        Topology::HipsAndKnees => joint.is_knee(),
        Topology::HipsOnly => !joint.is_knee(),
    }
}

const fn node_slot(node: Node) -> usize {
    node.id() as usize - 1
}

use crate::tx::raw_id;

/// Whether a node whose last heartbeat was `last` restarted to send `now`: it says `Boot`, or its
/// sequence went back (by less than half the counter: lost heartbeats move it forward, and 255 →
/// 0 is the counter wrapping). The first heartbeat of a node is no restart, unless it says Boot
/// after the client has heard it before.
fn restarted(last: Option<HeartbeatRepr>, now: HeartbeatRepr) -> bool {
    let Some(last) = last else {
        return false;
    };
    let back = last.sequence.wrapping_sub(now.sequence);
    now.state == NodeState::Boot || (1..128).contains(&back)
}

fn due(last: Option<Instant>, now: Instant, period_us: u32) -> bool {
    match last {
        None => true,
        Some(last) => now
            .checked_duration_since(last)
            .is_none_or(|elapsed| elapsed >= Duration::from_ticks(u64::from(period_us))),
    }
}

impl<C: StampedReceive, B, D: DriveSet> ErrorType for BusRobot<C, B, D> {
    type Error = BusError<C::Error>;
}

impl<C: StampedReceive, B: AsRef<[u8]> + AsMut<[u8]>, D: DriveSet> JointEncoders
    for BusRobot<C, B, D>
{
    fn topology(&self) -> Topology {
        self.config.topology()
    }

    fn read_joint(&mut self, joint: Joint) -> Result<Sample<JointState>, Self::Error> {
        if !self.config.topology().has(joint) {
            return Err(BusError::Unsupported(joint));
        }
        self.check_stop()?;
        if self.drive_restarted[joint.index()] {
            return Err(BusError::DriveRestarted(joint));
        }
        if self.drive_fault[joint.index()] {
            return Err(BusError::DriveFault(joint));
        }
        if D::ENABLED && self.drive_stuck[joint.index()] {
            return Err(BusError::DriveStuck(joint));
        }
        if D::ENABLED && self.drive_busy[joint.index()] {
            return Err(BusError::DriveBusy(joint));
        }
        Ok(self.joints[joint.index()])
    }
}

impl<C: StampedReceive, B: AsRef<[u8]> + AsMut<[u8]>, D: DriveSet> FootContacts
    for BusRobot<C, B, D>
{
    fn read_contact(&mut self, leg: Leg) -> Result<Sample<bool>, Self::Error> {
        self.check_stop()?;
        Ok(self.contacts[leg.index()])
    }
}

impl<C: StampedReceive, B: AsRef<[u8]> + AsMut<[u8]>, D: DriveSet> Boom for BusRobot<C, B, D> {
    fn read_hip(&mut self) -> Result<Sample<HipPosition>, Self::Error> {
        self.check_stop()?;
        Ok(self.hip)
    }
}

impl<C: StampedReceive, B: AsRef<[u8]> + AsMut<[u8]>, D: DriveSet> JointMotors
    for BusRobot<C, B, D>
{
    /// Sends one `COMMAND` with every torque; joints the robot lacks get torque-off. A torque
    /// that cannot be encoded, or a latched e-stop, sends torque-off instead and fails.
    fn set_torques(&mut self, torques: &JointTorques) -> Result<(), Self::Error> {
        self.begin_cycle()?;
        if let Some(stop) = self.emergency_stop {
            self.send_torque_off()?;
            return Err(BusError::EmergencyStop(stop));
        }
        // Foreign drives take their torques in their own codecs, not through COMMAND's i16.
        if D::ENABLED && self.foreign {
            return self.set_foreign_torques(torques, None);
        }
        // One call of the encoder: inlined here, as the board's tick wants.
        match CommandRepr::from_torques(torques, self.config.topology()) {
            Ok(command) => {
                self.transmit(Message::Command(command).emit())?;
                self.torque_on = true;
                Ok(())
            }
            Err(e) => {
                self.send_torque_off()?;
                Err(BusError::Encode(e))
            }
        }
    }

    /// Sends a `COMMAND` with every drive torque-off.
    fn torque_off(&mut self) -> Result<(), Self::Error> {
        let late = self.begin_cycle();
        self.send_torque_off()?;
        late
    }

    /// [`JointMotors::set_torques`], but a MIT drive with `servo = "drive"` gets the servo's
    /// terms.
    fn set_servo(&mut self, torques: &JointTorques, terms: &ServoTerms) -> Result<(), Self::Error> {
        if !(D::ENABLED && self.foreign) {
            return self.set_torques(torques);
        }
        self.begin_cycle()?;
        if let Some(stop) = self.emergency_stop {
            self.send_torque_off()?;
            return Err(BusError::EmergencyStop(stop));
        }
        self.set_foreign_torques(torques, Some(terms))
    }
}

impl<C: StampedReceive, B: AsRef<[u8]> + AsMut<[u8]>, D: DriveSet> Robot for BusRobot<C, B, D> {
    /// The `now` of the last [`BusRobot::poll`].
    fn now(&self) -> Instant {
        self.now
    }
}

/// A classic CAN frame held in memory: any identifier, up to 8 data bytes, data or remote. For
/// in-memory buses and tests (host-sim's `MemoryBus`); real buses have their own frame type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MemoryFrame {
    id: Id,
    len: u8,
    data: [u8; 8],
    remote: bool,
}

impl Frame for MemoryFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        Some(MemoryFrame {
            id: id.into(),
            len: data.len() as u8,
            data: protocol::padded(data)?,
            remote: false,
        })
    }

    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        Some(MemoryFrame {
            id: id.into(),
            len: u8::try_from(dlc).ok().filter(|&n| n <= 8)?,
            data: [0; 8],
            remote: true,
        })
    }

    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }

    fn is_remote_frame(&self) -> bool {
        self.remote
    }

    fn id(&self) -> Id {
        self.id
    }

    fn dlc(&self) -> usize {
        usize::from(self.len)
    }

    fn data(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            &self.data[..usize::from(self.len)]
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;

    use std::collections::VecDeque;
    use std::vec::Vec;

    use embedded_can::{ExtendedId, Frame, Id, StandardId};

    use super::*;
    use crate::protocol::segmented::{SEGMENT_PERIOD_US, Sender, TransferStatus};
    use crate::protocol::{BoomFeedbackRepr, DriveFeedbackRepr, JointCommand};
    use crate::robot::read_sensors;

    #[test]
    fn the_switch_test_of_a_drive_frame_names_the_switch_drive() {
        for topology in [Topology::HipsOnly, Topology::HipsAndKnees] {
            for joint in Joint::ALL {
                assert_eq!(
                    carries_switch(topology, joint),
                    switch_drive(topology, joint.leg()) == joint,
                    "{topology:?} {joint:?}"
                );
            }
        }
    }

    #[derive(Debug, Clone, Copy, PartialEq)]
    struct TestError;

    impl embedded_can::Error for TestError {
        fn kind(&self) -> embedded_can::ErrorKind {
            embedded_can::ErrorKind::Other
        }
    }

    /// The other end of the bus, in memory: what the client transmits lands in `sent`; what a
    /// test pushes into `inbox` the client receives. `capacity` models the controller's
    /// transmit mailboxes (frames not yet on the wire); `wire()` puts them on the wire.
    #[derive(Debug, Default)]
    struct Loopback {
        inbox: VecDeque<Result<(MemoryFrame, Option<Instant>), TestError>>,
        mailboxes: Vec<MemoryFrame>,
        capacity: usize,
        sent: Vec<MemoryFrame>,
        lost: u32,
    }

    impl Loopback {
        fn new() -> Self {
            Loopback {
                capacity: 64,
                ..Default::default()
            }
        }

        fn push(&mut self, raw: RawFrame) {
            self.inbox.push_back(Ok((raw.to_can().unwrap(), None)));
        }

        /// A frame the driver says arrived at `at`.
        fn push_arrived(&mut self, raw: RawFrame, at: Instant) {
            self.inbox.push_back(Ok((raw.to_can().unwrap(), Some(at))));
        }

        /// Moves the mailboxes onto the wire and returns what went out, decoded.
        fn wire(&mut self) -> Vec<Message> {
            let out: Vec<MemoryFrame> = self.mailboxes.drain(..).collect();
            self.sent.extend(out.iter().cloned());
            out.iter()
                .map(|f| Message::parse(&RawFrame::from_can(f).unwrap()).unwrap())
                .collect()
        }
    }

    impl Can for Loopback {
        type Frame = MemoryFrame;
        type Error = TestError;

        fn transmit(&mut self, frame: &MemoryFrame) -> nb::Result<Option<MemoryFrame>, TestError> {
            if self.mailboxes.len() < self.capacity {
                self.mailboxes.push(*frame);
                return Ok(None);
            }
            // Full: replace the lowest-priority pending frame if the new one outranks it.
            let (worst, worst_id) = self
                .mailboxes
                .iter()
                .enumerate()
                .map(|(i, f)| (i, raw_id(f)))
                .max_by_key(|&(_, id)| id)
                .ok_or(nb::Error::WouldBlock)?;
            if raw_id(frame) < worst_id {
                Ok(Some(core::mem::replace(&mut self.mailboxes[worst], *frame)))
            } else {
                Err(nb::Error::WouldBlock)
            }
        }

        fn receive(&mut self) -> nb::Result<MemoryFrame, TestError> {
            self.receive_stamped(Instant::from_ticks(0)).map(|(f, _)| f)
        }
    }

    impl StampedReceive for Loopback {
        fn receive_stamped(
            &mut self,
            _now: Instant,
        ) -> nb::Result<(MemoryFrame, Option<Instant>), TestError> {
            match self.inbox.pop_front() {
                Some(Ok(f)) => Ok(f),
                Some(Err(e)) => Err(nb::Error::Other(e)),
                None => Err(nb::Error::WouldBlock),
            }
        }

        fn frames_lost(&self) -> u32 {
            self.lost
        }
    }

    /// The robot's side: drives and boom board answering each COMMAND with fixed readings.
    struct Nodes {
        topology: Topology,
        silent: Vec<Joint>,
        cycle: u32,
        contacts: [bool; 2],
    }

    fn angle_of(joint: Joint) -> f32 {
        0.1 * (joint.index() as f32 + 1.0)
    }

    fn velocity_of(joint: Joint) -> f32 {
        -0.5 * (joint.index() as f32 + 1.0)
    }

    const HIP: HipPosition = HipPosition {
        x_m: 1.25,
        z_m: 0.39,
    };

    impl Nodes {
        fn new(topology: Topology) -> Self {
            Nodes {
                topology,
                silent: Vec::new(),
                cycle: 0,
                contacts: [true, false],
            }
        }

        /// Answers every COMMAND on the wire; returns the commands seen.
        fn answer(&mut self, bus: &mut Loopback) -> Vec<CommandRepr> {
            let mut commands = Vec::new();
            for message in bus.wire() {
                let Message::Command(c) = message else {
                    continue;
                };
                commands.push(c);
                for &joint in self.topology.joints() {
                    if self.silent.contains(&joint) {
                        continue;
                    }
                    let leg = joint.leg();
                    let feedback = DriveFeedbackRepr::from_state(
                        JointState {
                            angle_rad: angle_of(joint),
                            velocity_rad_s: velocity_of(joint),
                        },
                        switch_drive(self.topology, leg) == joint && self.contacts[leg.index()],
                        false,
                    )
                    .unwrap();
                    bus.push(Message::DriveFeedback { joint, feedback }.emit());
                }
                if self.cycle.is_multiple_of(2) {
                    let boom = BoomFeedbackRepr::from_hip(HIP).unwrap();
                    bus.push(Message::BoomFeedback(boom).emit());
                }
                self.cycle += 1;
            }
            commands
        }
    }

    fn at_ms(ms: u64) -> Instant {
        Instant::from_ticks(ms * 1_000)
    }

    /// One controller tick at `ms`: poll, read, command, and the nodes answer.
    fn tick(robot: &mut BusRobot<Loopback>, nodes: &mut Nodes, ms: u64) {
        robot.poll(at_ms(ms)).unwrap();
        robot
            .set_torques(&JointTorques([0.5, -0.5, 0.25, -0.25]))
            .unwrap();
        nodes.answer(robot.can_mut());
    }

    #[test]
    fn readings_are_stamped_with_their_arrival_and_a_wait_in_the_queue_ages_them() {
        // Feedback of the hip that arrived at 3 ms, read after a 40 ms stall: it is 40 ms
        // old, and the safety gate's 5 ms stale check sees it so; a frame the driver cannot
        // stamp counts as arrived at the poll; a stamp from the future counts as now.
        let feedback = |angle_rad| {
            let state = JointState {
                angle_rad,
                velocity_rad_s: 0.0,
            };
            Message::DriveFeedback {
                joint: Joint::HipR,
                feedback: DriveFeedbackRepr::from_state(state, false, false).unwrap(),
            }
            .emit()
        };
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        robot.can_mut().push_arrived(feedback(0.1), at_ms(3));
        robot.can_mut().push(feedback(0.2));
        robot.poll(at_ms(43)).unwrap();
        // The newest frame wins; it had no stamp: the poll's time.
        let s = robot.read_joint(Joint::HipR).unwrap();
        assert_eq!(s.stamp, at_ms(43));
        robot.can_mut().push_arrived(feedback(0.3), at_ms(3));
        robot.poll(at_ms(44)).unwrap();
        let s = robot.read_joint(Joint::HipR).unwrap();
        assert_eq!(s.stamp, at_ms(3));
        assert_eq!(
            at_ms(44)
                .checked_duration_since(s.stamp)
                .unwrap()
                .as_ticks(),
            41_000
        );
        robot.can_mut().push_arrived(feedback(0.4), at_ms(99));
        robot.poll(at_ms(45)).unwrap();
        assert_eq!(robot.read_joint(Joint::HipR).unwrap().stamp, at_ms(45));
        // On a simulated clock the caller says when everything drained arrived.
        robot.can_mut().push_arrived(feedback(0.5), at_ms(3));
        robot.poll_arrived(at_ms(47), at_ms(46)).unwrap();
        assert_eq!(robot.read_joint(Joint::HipR).unwrap().stamp, at_ms(46));
        // An unstamped driver, wrapped: the poll's time.
        let mut robot = BusRobot::new(Unstamped(Loopback::new()), BusConfig::default());
        robot.can_mut().0.push(feedback(0.1));
        robot.poll(at_ms(8)).unwrap();
        assert_eq!(robot.read_joint(Joint::HipR).unwrap().stamp, at_ms(8));
    }

    #[test]
    fn readings_arrive_with_the_poll_time_and_the_values_sent() {
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        let mut nodes = Nodes::new(Topology::HipsAndKnees);
        for ms in 0..4 {
            tick(&mut robot, &mut nodes, ms);
        }
        robot.poll(at_ms(4)).unwrap();
        let s = read_sensors(&mut robot).unwrap();
        assert_eq!(s.now, at_ms(4));
        for joint in Joint::ALL {
            let sample = s.joints[joint.index()];
            assert_eq!(sample.stamp, at_ms(4), "{joint:?}");
            // Within half a step of the wire's resolution.
            assert!((sample.value.angle_rad - angle_of(joint)).abs() <= 0.5e-4 + 1e-6);
            assert!((sample.value.velocity_rad_s - velocity_of(joint)).abs() <= 0.5e-2 + 1e-6);
        }
        assert!(s.contacts[0].value && !s.contacts[1].value);
        assert_eq!(s.contacts[0].stamp, at_ms(4));
        // The boom answers every second COMMAND: its last answer was to the one sent at 2 ms.
        assert_eq!(s.hip.stamp, at_ms(3));
        assert!(
            (s.hip.value.x_m - HIP.x_m).abs() < 1e-5 && (s.hip.value.z_m - HIP.z_m).abs() < 1e-4
        );
        assert_eq!(robot.stats().malformed, 0);
    }

    #[test]
    fn a_silent_drive_leaves_a_stale_stamp_and_the_others_stay_fresh() {
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        let mut nodes = Nodes::new(Topology::HipsAndKnees);
        for ms in 0..5 {
            tick(&mut robot, &mut nodes, ms);
        }
        nodes.silent.push(Joint::KneeR);
        for ms in 5..20 {
            tick(&mut robot, &mut nodes, ms);
        }
        robot.poll(at_ms(20)).unwrap();
        let s = read_sensors(&mut robot).unwrap();
        // The last KneeR answer was to the COMMAND of 4 ms, drained at 5 ms.
        assert_eq!(s.joints[Joint::KneeR.index()].stamp, at_ms(5));
        // The right foot's switch is on the KneeR drive: stale with it.
        assert_eq!(s.contacts[Leg::Right.index()].stamp, at_ms(5));
        assert_eq!(s.contacts[Leg::Left.index()].stamp, at_ms(20));
        for joint in [Joint::HipL, Joint::KneeL, Joint::HipR] {
            assert_eq!(s.joints[joint.index()].stamp, at_ms(20));
        }
        // The gate's stale test (firmware SafetyConfig: 5 ms) trips on KneeR only.
        let stale_after = Duration::from_ticks(5_000);
        let age = |st: Instant| s.now.checked_duration_since(st).unwrap();
        assert!(age(s.joints[Joint::KneeR.index()].stamp) > stale_after);
        assert!(age(s.joints[Joint::HipR.index()].stamp) <= stale_after);
    }

    #[test]
    fn malformed_frames_are_counted_and_ignored() {
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        let mut nodes = Nodes::new(Topology::HipsAndKnees);
        tick(&mut robot, &mut nodes, 0);
        let bus = robot.can_mut();
        // Unknown id, short COMMAND-range feedback, angle beyond π, an extended id, a remote
        // frame, and a heartbeat with an unknown state.
        bus.push(RawFrame::from_parts(0x123, &[1, 2, 3]).unwrap());
        bus.push(RawFrame::from_parts(0x020, &[0, 0, 0]).unwrap());
        bus.push(RawFrame::from_parts(0x021, &[0xFF, 0x7F, 0, 0]).unwrap());
        bus.inbox.push_back(Ok((
            MemoryFrame::new(ExtendedId::new(0x020).unwrap(), &[0, 0, 0, 0]).unwrap(),
            None,
        )));
        bus.inbox.push_back(Ok((
            MemoryFrame::new_remote(StandardId::new(0x020).unwrap(), 4).unwrap(),
            None,
        )));
        bus.push(RawFrame::from_parts(0x702, &[9, 0, 0, 0]).unwrap());
        robot.poll(at_ms(1)).unwrap();
        let stats = *robot.stats();
        assert_eq!(stats.malformed, 6);
        assert_eq!(stats.frames_received, 4 + 1 + 6);
        assert_eq!(
            stats.last_malformed,
            Some(protocol::Error::OutOfRange {
                signal: "State",
                raw: 9
            })
        );
        // The valid readings of the cycle are still there, unharmed.
        let s = read_sensors(&mut robot).unwrap();
        assert!((s.joint(Joint::KneeL).angle_rad - angle_of(Joint::KneeL)).abs() < 1e-4);
        assert!(robot.heartbeat(Node::Drive(Joint::HipL)).is_none());
    }

    fn odrive_robot() -> crate::drives::description::RobotBus {
        use crate::drives::description::{Drive, FootSwitches, JointDrive, RobotBus};
        let odrive = |node_id| JointDrive {
            drive: Drive::ODrive { node_id },
            ..JointDrive::FOOTFALL
        };
        let robot = RobotBus {
            joints: [odrive(2), odrive(3), odrive(4), odrive(5)],
            foot_switches: FootSwitches::Boom,
            ..RobotBus::builtin(Topology::HipsAndKnees)
        };
        assert_eq!(robot.validate(), Ok(()));
        robot
    }

    fn odrive_frame(node: u8, cmd: crate::drives::odrive::Cmd, data: &[u8]) -> RawFrame {
        RawFrame::from_parts(crate::drives::odrive::frame_id(node, cmd).unwrap(), data).unwrap()
    }

    #[test]
    fn odrive_estimates_are_joint_readings_and_its_heartbeat_says_fault_and_drop_out() {
        use crate::drives::odrive::{AxisState, Cmd, EncoderEstimates, Heartbeat};
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::with_robot(odrive_robot()));
        let t = |ms: u64| Instant::from_ticks(ms * 1_000);
        // Half a turn of the motor at 1 turn/s: π rad, 2π rad/s at the joint (gear 1).
        let estimates = EncoderEstimates {
            position_turns: 0.5,
            velocity_turns_s: 1.0,
        };
        robot
            .can_mut()
            .push(odrive_frame(3, Cmd::GetEncoderEstimates, &estimates.emit()));
        robot.poll(t(1)).unwrap();
        let s = robot.read_joint(Joint::KneeL).unwrap();
        assert!((s.value.angle_rad - core::f32::consts::PI).abs() < 1e-6);
        assert!((s.value.velocity_rad_s - core::f32::consts::TAU).abs() < 1e-6);
        assert_eq!(s.stamp, t(1));
        // Torque on: each axis is asked for torque control and closed loop beside its torque,
        // one step a cycle (by identifier the state request would otherwise go first).
        let mut sent: Vec<Vec<u16>> = Vec::new();
        for _ in 0..4 {
            robot.set_torques(&JointTorques([1.0; 4])).unwrap();
            sent.push(
                robot
                    .can_mut()
                    .mailboxes
                    .drain(..)
                    .map(|f| RawFrame::from_can(&f).unwrap().raw_id())
                    .filter(|id| id >> 5 == 3)
                    .collect(),
            );
        }
        let (clear, mode, state, torque) = (
            crate::drives::odrive::frame_id(3, Cmd::ClearErrors).unwrap(),
            crate::drives::odrive::frame_id(3, Cmd::SetControllerMode).unwrap(),
            crate::drives::odrive::frame_id(3, Cmd::SetAxisState).unwrap(),
            crate::drives::odrive::frame_id(3, Cmd::SetInputTorque).unwrap(),
        );
        // The first closed loop of a client clears what the axis held before it started.
        assert_eq!(
            sent,
            [
                std::vec![clear, torque],
                std::vec![mode, torque],
                std::vec![state, torque],
                std::vec![torque]
            ]
        );
        let heartbeat = |axis_error, axis_state| Heartbeat {
            axis_error,
            axis_state,
            procedure_result: 0,
            trajectory_done: false,
        };
        // Within the 20 ms grace an idle heartbeat is the axis still entering closed loop.
        robot.can_mut().push(odrive_frame(
            3,
            Cmd::Heartbeat,
            &heartbeat(0, AxisState::Idle).emit(),
        ));
        robot.poll(t(10)).unwrap();
        assert!(robot.read_joint(Joint::KneeL).is_ok());
        // An axis error once the clear has had its grace is the drive's fault.
        robot.can_mut().push(odrive_frame(
            2,
            Cmd::Heartbeat,
            &heartbeat(0x0000_2000, AxisState::ClosedLoopControl).emit(),
        ));
        robot.poll(t(22)).unwrap();
        assert!(matches!(
            robot.read_joint(Joint::HipL),
            Err(BusError::DriveFault(Joint::HipL))
        ));
        // Idle 25 ms after closed loop was asked for, torque on: dropped out, as a restart.
        robot.can_mut().push(odrive_frame(
            3,
            Cmd::Heartbeat,
            &heartbeat(0, AxisState::Idle).emit(),
        ));
        robot.poll(t(26)).unwrap();
        assert!(matches!(
            robot.read_joint(Joint::KneeL),
            Err(BusError::DriveRestarted(Joint::KneeL))
        ));
        assert_eq!(robot.stats().node_restarts, 1);
        assert_eq!(robot.stats().malformed, 0);
    }

    #[test]
    fn an_e_stop_from_the_bus_is_relayed_to_odrive_axes_which_do_not_hear_it() {
        use crate::drives::odrive::Cmd;
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::with_robot(odrive_robot()));
        robot.set_torques(&JointTorques([1.0; 4])).unwrap();
        robot.can_mut().mailboxes.clear();
        // The boom board's stop.
        robot
            .can_mut()
            .push(RawFrame::from_parts(0x000, &[6, 0x10]).unwrap());
        robot.poll(Instant::from_ticks(5_000)).unwrap();
        let frames: Vec<RawFrame> = robot
            .can_mut()
            .mailboxes
            .drain(..)
            .map(|f| RawFrame::from_can(&f).unwrap())
            .collect();
        let ids: Vec<u16> = frames.iter().map(RawFrame::raw_id).collect();
        for node in 2..=5u8 {
            let estop = crate::drives::odrive::frame_id(node, Cmd::Estop).unwrap();
            let idle = crate::drives::odrive::frame_id(node, Cmd::SetAxisState).unwrap();
            let torque = crate::drives::odrive::frame_id(node, Cmd::SetInputTorque).unwrap();
            assert!(
                ids.contains(&estop) && ids.contains(&idle),
                "node {node}: {ids:x?}"
            );
            // Torque-off holds the axis's setpoint at zero.
            assert!(
                frames
                    .iter()
                    .filter(|f| f.raw_id() == torque)
                    .all(|f| f.data() == 0f32.to_le_bytes()),
                "node {node}"
            );
        }
        // No COMMAND: no joint has a Footfall drive.
        assert!(!ids.contains(&crate::protocol::ids::COMMAND));
        // Torque stays refused until the stop is cleared; then the axes clear their error first.
        assert!(robot.set_torques(&JointTorques([1.0; 4])).is_err());
        robot.can_mut().mailboxes.clear();
        robot.clear_emergency_stop();
        robot.set_torques(&JointTorques([1.0; 4])).unwrap();
        let first: Vec<u16> = robot
            .can_mut()
            .mailboxes
            .drain(..)
            .map(|f| RawFrame::from_can(&f).unwrap().raw_id())
            .filter(|id| id >> 5 == 2)
            .collect();
        assert_eq!(
            first[0],
            crate::drives::odrive::frame_id(2, Cmd::ClearErrors).unwrap()
        );
    }

    // The frames the client put in its mailboxes since the last call, for `node`'s `cmd`.
    fn sent_to(
        robot: &mut BusRobot<Loopback>,
        node: u8,
        cmd: crate::drives::odrive::Cmd,
    ) -> Vec<RawFrame> {
        let id = crate::drives::odrive::frame_id(node, cmd).unwrap();
        let frames: Vec<RawFrame> = robot
            .can_mut()
            .mailboxes
            .drain(..)
            .map(|f| RawFrame::from_can(&f).unwrap())
            .collect();
        frames.into_iter().filter(|f| f.raw_id() == id).collect()
    }

    #[test]
    fn torque_off_sends_an_odrive_axis_idle_at_10_hz_and_leaves_a_calibration_alone() {
        use crate::drives::odrive::{AxisState, Cmd, Heartbeat};
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::with_robot(odrive_robot()));
        let t = |ms: u64| Instant::from_ticks(ms * 1_000);
        robot.poll(t(1)).unwrap();
        robot.set_torques(&JointTorques([1.0; 4])).unwrap();
        robot.can_mut().mailboxes.clear();
        // 1 s of torque-off ticks with no heartbeat: IDLE when torque goes off, then 10 Hz.
        let mut idles = 0;
        for ms in 2..1_002 {
            robot.poll(t(ms)).unwrap();
            robot.torque_off().unwrap();
            idles += sent_to(&mut robot, 2, Cmd::SetAxisState).len();
        }
        assert!((9..=11).contains(&idles), "{idles} IDLE frames in 1 s");
        // A calibration started from ODrive's tool (MOTOR_CALIBRATION, 4): no IDLE cancels it,
        // and the zero torque of each cycle is all the axis gets.
        let calibrating = Heartbeat {
            axis_error: 0,
            axis_state: AxisState::Other(4),
            procedure_result: 0,
            trajectory_done: false,
        };
        robot
            .can_mut()
            .push(odrive_frame(2, Cmd::Heartbeat, &calibrating.emit()));
        let (mut idles, mut torques) = (0, 0);
        for ms in 1_002..2_002 {
            robot.poll(t(ms)).unwrap();
            robot.torque_off().unwrap();
            let frames: Vec<RawFrame> = robot
                .can_mut()
                .mailboxes
                .drain(..)
                .map(|f| RawFrame::from_can(&f).unwrap())
                .collect();
            let id = |cmd| crate::drives::odrive::frame_id(2, cmd).unwrap();
            idles += frames
                .iter()
                .filter(|f| f.raw_id() == id(Cmd::SetAxisState))
                .count();
            for f in frames
                .iter()
                .filter(|f| f.raw_id() == id(Cmd::SetInputTorque))
            {
                assert_eq!(f.data(), 0f32.to_le_bytes());
                torques += 1;
            }
        }
        assert_eq!((idles, torques), (0, 1_000));
        // Its calibration is a procedure the joint's reads wait for, not a fault.
        assert!(matches!(
            robot.read_joint(Joint::HipL),
            Err(BusError::DriveBusy(Joint::HipL))
        ));
    }

    #[test]
    fn an_odrive_joint_takes_torques_beyond_the_i16_command_slot_in_f32() {
        use crate::drives::odrive::{Cmd, parse_input_torque};
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::with_robot(odrive_robot()));
        robot.poll(Instant::from_ticks(1_000)).unwrap();
        // 40 N·m at the knee, beyond COMMAND's ±32.767 N·m: an ODrive takes f32 N·m (the
        // first torques go with the third cycle, after the axes' clear and mode).
        for _ in 0..3 {
            robot.can_mut().mailboxes.clear();
            robot
                .set_torques(&JointTorques([0.0, 40.0, -55.5, 0.0]))
                .unwrap();
        }
        let frames: Vec<RawFrame> = robot
            .can_mut()
            .mailboxes
            .drain(..)
            .map(|f| RawFrame::from_can(&f).unwrap())
            .collect();
        let torque_of = |node| {
            let id = crate::drives::odrive::frame_id(node, Cmd::SetInputTorque).unwrap();
            let f = frames.iter().find(|f| f.raw_id() == id).unwrap();
            parse_input_torque(f.data()).unwrap()
        };
        assert_eq!((torque_of(3), torque_of(4)), (40.0, -55.5));
        // A Footfall joint's torque still goes through the i16 slot, which refuses 40 N·m.
        let mut mixed = odrive_robot();
        mixed.joints[0] = crate::drives::description::JointDrive::FOOTFALL;
        assert_eq!(mixed.validate(), Ok(()));
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::with_robot(mixed));
        assert!(matches!(
            robot.set_torques(&JointTorques([40.0, 1.0, 1.0, 1.0])),
            Err(BusError::Encode(_))
        ));
        robot
            .set_torques(&JointTorques([1.0, 40.0, 1.0, 1.0]))
            .unwrap();
    }

    #[test]
    fn an_odrive_axis_powering_up_is_waited_for_then_a_fault_that_says_so() {
        use crate::drives::client::PROCEDURE_TIMEOUT_US;
        use crate::drives::odrive::{AxisState, Cmd, Heartbeat, axis_error};
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::with_robot(odrive_robot()));
        let starting = Heartbeat {
            axis_error: axis_error::INITIALIZING,
            axis_state: AxisState::StartupSequence,
            procedure_result: 0,
            trajectory_done: false,
        };
        let idle = Heartbeat {
            axis_error: 0,
            axis_state: AxisState::Idle,
            ..starting
        };
        let at = |us: u64| Instant::from_ticks(us);
        robot
            .can_mut()
            .push(odrive_frame(2, Cmd::Heartbeat, &starting.emit()));
        robot.poll(at(1_000)).unwrap();
        assert!(matches!(
            robot.read_joint(Joint::HipL),
            Err(BusError::DriveBusy(Joint::HipL))
        ));
        // Its power-up ends: the joint reads, nothing latched.
        robot
            .can_mut()
            .push(odrive_frame(2, Cmd::Heartbeat, &idle.emit()));
        robot.poll(at(5_000_000)).unwrap();
        assert!(robot.read_joint(Joint::HipL).is_ok());
        // One that never ends is a fault once the wait is over, with what to do.
        for us in [6_000_000, 6_000_000 + PROCEDURE_TIMEOUT_US - 1] {
            robot
                .can_mut()
                .push(odrive_frame(2, Cmd::Heartbeat, &starting.emit()));
            robot.poll(at(us)).unwrap();
            assert!(matches!(
                robot.read_joint(Joint::HipL),
                Err(BusError::DriveBusy(_))
            ));
        }
        robot
            .can_mut()
            .push(odrive_frame(2, Cmd::Heartbeat, &starting.emit()));
        robot.poll(at(6_000_000 + PROCEDURE_TIMEOUT_US)).unwrap();
        let e = robot.read_joint(Joint::HipL).unwrap_err();
        assert!(matches!(e, BusError::DriveStuck(Joint::HipL)));
        let text = std::format!("{e}");
        assert!(
            text.contains("odrivetool") && text.contains("startup"),
            "{text}"
        );
    }

    #[test]
    fn a_footfall_only_client_says_which_joint_it_cannot_run() {
        use crate::drives::description::{Drive, JointDrive, RobotBus};
        let mut robot = RobotBus::builtin(Topology::HipsAndKnees);
        robot.joints[Joint::HipR.index()] = JointDrive {
            drive: Drive::ODrive { node_id: 4 },
            ..JointDrive::FOOTFALL
        };
        assert_eq!(robot.validate(), Ok(()));
        let now = Instant::from_ticks(1_000);
        let mut c = BusRobot::footfall_only(Loopback::new(), BusConfig::with_robot(robot), []);
        assert!(matches!(
            c.poll(now),
            Err(BusError::DriveKindUnsupported(Joint::HipR))
        ));
        // The same robot with the drives that run it, and Footfall's own robot with neither:
        // no error.
        let mut c = BusRobot::new(Loopback::new(), BusConfig::with_robot(robot));
        assert!(c.poll(now).is_ok());
        let mut c = BusRobot::footfall_only(Loopback::new(), BusConfig::default(), []);
        assert!(c.poll(now).is_ok());
    }

    #[test]
    fn set_torques_sends_one_packed_command() {
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        robot
            .set_torques(&JointTorques([1.5, -2.25, 0.001, 8.9]))
            .unwrap();
        let sent = robot.can_mut().wire();
        assert_eq!(sent.len(), 1);
        let frame = &robot.can().sent[0];
        assert_eq!(frame.id, Id::Standard(StandardId::new(0x010).unwrap()));
        // Little-endian i16 in mN·m, decoded by hand.
        let torque = |i: usize| i16::from_le_bytes([frame.data[2 * i], frame.data[2 * i + 1]]);
        assert_eq!(
            [torque(0), torque(1), torque(2), torque(3)],
            [1_500, -2_250, 1, 8_900]
        );
    }

    #[test]
    fn the_three_link_robot_turns_the_knees_off_and_reads_contacts_from_the_hips() {
        let config = BusConfig::new(Topology::HipsOnly);
        let mut robot = BusRobot::new(Loopback::new(), config);
        let mut nodes = Nodes::new(Topology::HipsOnly);
        nodes.contacts = [false, true];
        robot
            .set_torques(&JointTorques([1.0, 5.0, 2.0, 5.0]))
            .unwrap();
        let commands = nodes.answer(robot.can_mut());
        assert_eq!(commands[0].joint(Joint::KneeL), JointCommand::Off);
        assert_eq!(commands[0].joint(Joint::KneeR), JointCommand::Off);
        robot.poll(at_ms(1)).unwrap();
        let s = read_sensors(&mut robot).unwrap();
        assert!(!s.contact(Leg::Left) && s.contact(Leg::Right));
        assert_eq!(s.contacts[1].stamp, at_ms(1));
        assert_eq!(
            robot.read_joint(Joint::KneeL).unwrap_err().kind(),
            ErrorKind::Unsupported
        );
    }

    #[test]
    fn an_unencodable_torque_sends_torque_off_and_fails() {
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        let err = robot
            .set_torques(&JointTorques([0.0, f32::NAN, 0.0, 0.0]))
            .unwrap_err();
        assert_eq!(err.kind(), ErrorKind::OutOfRange);
        let err = robot
            .set_torques(&JointTorques([40.0, 0.0, 0.0, 0.0]))
            .unwrap_err();
        assert_eq!(err.kind(), ErrorKind::OutOfRange);
        let sent = robot.can_mut().wire();
        assert_eq!(
            sent,
            [
                Message::Command(CommandRepr::TORQUE_OFF),
                Message::Command(CommandRepr::TORQUE_OFF)
            ]
        );
    }

    #[test]
    fn any_frame_on_the_emergency_stop_identifier_stops_the_robot_in_the_same_poll() {
        use embedded_can::Frame as _;
        let e_stop_id = StandardId::new(0x000).unwrap();
        let tool = Node::Tool.id();
        let stop_code = ErrorCode::Gate(FaultCode::EmergencyStop).code();
        // (frame, the stop it must latch, whether it is malformed), the rule of docs/protocol.md
        // written out: two bytes say source and reason where they decode; any other length
        // says neither.
        let mut cases: Vec<(MemoryFrame, (Option<Node>, ErrorCode), bool)> = Vec::new();
        for len in 0..=8usize {
            for fill in [0x00u8, 0xFF, tool] {
                let data = [fill; 8];
                let frame = MemoryFrame::new(e_stop_id, &data[..len]).unwrap();
                cases.push((frame, (None, ErrorCode::Unknown), true));
            }
        }
        let two = |data: [u8; 2]| MemoryFrame::new(e_stop_id, &data).unwrap();
        cases[2 * 3 + 2] = (
            two([tool, tool]),
            (Some(Node::Tool), ErrorCode::Gate(FaultCode::EmergencyStop)),
            false,
        );
        cases.extend([
            (
                two([tool, stop_code]),
                (Some(Node::Tool), ErrorCode::Gate(FaultCode::EmergencyStop)),
                false,
            ),
            (two([tool, 0]), (Some(Node::Tool), ErrorCode::Unknown), true),
            (
                two([tool, 99]),
                (Some(Node::Tool), ErrorCode::Unknown),
                true,
            ),
            (
                two([0, stop_code]),
                (None, ErrorCode::Gate(FaultCode::EmergencyStop)),
                true,
            ),
            (two([42, 99]), (None, ErrorCode::Unknown), true),
            (
                MemoryFrame::new_remote(e_stop_id, 2).unwrap(),
                (None, ErrorCode::Unknown),
                true,
            ),
        ]);
        for (frame, (source, reason), malformed) in cases {
            let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
            let mut nodes = Nodes::new(Topology::HipsAndKnees);
            tick(&mut robot, &mut nodes, 0);
            robot.can_mut().inbox.push_back(Ok((frame, None)));
            robot.poll(at_ms(1)).unwrap();
            let what = std::format!("{frame:?}");
            assert_eq!(
                robot.emergency_stop(),
                Some(EmergencyStopRepr { source, reason }),
                "{what}"
            );
            assert_eq!(robot.stats().malformed, u32::from(malformed), "{what}");
            // Torque-off went out in the same poll, and no torque command gets through.
            let sent = robot.can_mut().wire();
            assert_eq!(sent[0], Message::Command(CommandRepr::TORQUE_OFF), "{what}");
            assert!(
                matches!(
                    robot.set_torques(&JointTorques::ZERO),
                    Err(BusError::EmergencyStop(_))
                ),
                "{what}"
            );
        }
        // An extended identifier 0 is not the e-stop's: it is refused, and nothing stops.
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        let extended = embedded_can::ExtendedId::new(0).unwrap();
        robot.can_mut().inbox.push_back(Ok((
            MemoryFrame::new(extended, &[tool, stop_code]).unwrap(),
            None,
        )));
        robot.poll(at_ms(1)).unwrap();
        assert_eq!(robot.emergency_stop(), None);
        assert_eq!(robot.stats().malformed, 1);
    }

    #[test]
    fn an_emergency_stop_frame_latches_torque_off() {
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        let mut nodes = Nodes::new(Topology::HipsAndKnees);
        tick(&mut robot, &mut nodes, 0);
        let stop = EmergencyStopRepr {
            source: Some(Node::Tool),
            reason: ErrorCode::Gate(FaultCode::EmergencyStop),
        };
        robot.can_mut().push(Message::EmergencyStop(stop).emit());
        robot.poll(at_ms(1)).unwrap();
        // Torque-off went out in the same poll, before any further command.
        let sent = robot.can_mut().wire();
        assert_eq!(sent[0], Message::Command(CommandRepr::TORQUE_OFF));
        let err = robot.set_torques(&JointTorques::ZERO).unwrap_err();
        assert_eq!(err, BusError::EmergencyStop(stop));
        assert_eq!(err.kind(), ErrorKind::DeviceFault);
        assert_eq!(
            robot.can_mut().wire(),
            [Message::Command(CommandRepr::TORQUE_OFF)]
        );
        assert_eq!(
            read_sensors(&mut robot).unwrap_err().kind(),
            ErrorKind::DeviceFault
        );
        // The controller's own heartbeat says so.
        assert_eq!(robot.own_heartbeat().state, NodeState::EmergencyStop);
        robot.clear_emergency_stop();
        assert!(robot.set_torques(&JointTorques::ZERO).is_ok());
    }

    #[test]
    fn a_clear_from_the_tool_is_handed_to_the_controller_once_and_from_anyone_else_ignored() {
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        let stop = EmergencyStopRepr {
            source: Some(Node::Tool),
            reason: ErrorCode::Gate(FaultCode::EmergencyStop),
        };
        robot.can_mut().push(Message::EmergencyStop(stop).emit());
        robot.poll(at_ms(1)).unwrap();
        // A drive, the controller itself and the boom board may not clear: counted, ignored,
        // and the stop stays latched.
        for source in [Node::Drive(Joint::HipL), Node::Controller, Node::Boom] {
            let clear = ClearRepr {
                source,
                ..ClearRepr::TOOL_ALL
            };
            robot.can_mut().push(Message::Clear(clear).emit());
        }
        robot.poll(at_ms(2)).unwrap();
        assert_eq!(robot.stats().clears_ignored, 3);
        assert_eq!(robot.stats().malformed, 0);
        assert_eq!(robot.take_clear_request(), None);
        assert_eq!(robot.emergency_stop(), Some(stop));
        // The tool's: handed over once; receiving it clears nothing by itself.
        let clear = ClearRepr {
            faults: false,
            ..ClearRepr::TOOL_ALL
        };
        robot.can_mut().push(Message::Clear(clear).emit());
        robot.poll(at_ms(3)).unwrap();
        assert_eq!(robot.take_clear_request(), Some(clear));
        assert_eq!(robot.take_clear_request(), None);
        assert_eq!(robot.emergency_stop(), Some(stop));
        assert_eq!(robot.stats().clears_ignored, 3);
        // The wire's bytes of a clear of nothing are malformed, not a clear.
        robot
            .can_mut()
            .push(RawFrame::from_parts(crate::protocol::ids::CLEAR, &[7, 0]).unwrap());
        robot.poll(at_ms(4)).unwrap();
        assert_eq!(robot.stats().malformed, 1);
        assert_eq!(robot.take_clear_request(), None);
    }

    #[test]
    fn the_controllers_own_emergency_stop_is_repeated_until_cleared() {
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        robot.poll(at_ms(0)).unwrap();
        robot
            .send_emergency_stop(ErrorCode::Gate(FaultCode::Fall))
            .unwrap();
        let mut stops = Vec::new();
        for ms in 0..=350 {
            if ms == 250 {
                robot.clear_emergency_stop();
            }
            robot.poll(at_ms(ms)).unwrap();
            for m in robot.can_mut().wire() {
                if let Message::EmergencyStop(e) = m {
                    assert_eq!(
                        (e.source, e.reason),
                        (Some(Node::Controller), ErrorCode::Gate(FaultCode::Fall))
                    );
                    stops.push(ms);
                }
            }
        }
        // Sent at 0 (by send_emergency_stop, wired at the first poll), repeated at 100 and 200.
        assert_eq!(stops, [0, 100, 200]);
    }

    #[test]
    fn a_drive_fault_bit_fails_reads_of_that_joint() {
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        let feedback = DriveFeedbackRepr::from_state(JointState::default(), false, true).unwrap();
        let joint = Joint::HipR;
        robot
            .can_mut()
            .push(Message::DriveFeedback { joint, feedback }.emit());
        robot.poll(at_ms(1)).unwrap();
        assert_eq!(
            robot.read_joint(joint).unwrap_err(),
            BusError::DriveFault(joint)
        );
        assert!(robot.read_joint(Joint::HipL).is_ok());
    }

    #[test]
    fn heartbeats_go_out_every_100_ms_with_state_and_sequence() {
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        let mut beats = Vec::new();
        for ms in 0..=250 {
            robot.poll(at_ms(ms)).unwrap();
            if ms == 120 {
                robot.set_torques(&JointTorques::ZERO).unwrap();
            }
            if ms == 180 {
                robot.set_fault(ErrorCode::Gate(FaultCode::Stale));
            }
            for m in robot.can_mut().wire() {
                if let Message::Heartbeat { node, heartbeat } = m {
                    assert_eq!(node, Node::Controller);
                    beats.push((ms, heartbeat));
                }
            }
        }
        let times: Vec<u64> = beats.iter().map(|b| b.0).collect();
        assert_eq!(times, [0, 100, 200]);
        let states: Vec<(NodeState, ErrorCode, u8)> = beats
            .iter()
            .map(|(_, h)| (h.state, h.code, h.sequence))
            .collect();
        assert_eq!(
            states,
            [
                (NodeState::Ready, ErrorCode::None, 0),
                (NodeState::Ready, ErrorCode::None, 1),
                (NodeState::Fault, ErrorCode::Gate(FaultCode::Stale), 2)
            ]
        );
    }

    #[test]
    fn other_nodes_heartbeats_are_kept_with_their_stamps() {
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        let hb = HeartbeatRepr {
            state: NodeState::Fault,
            code: ErrorCode::OverTemperature,
            sequence: 12,
            rx_lost: 3,
        };
        robot.can_mut().push(
            Message::Heartbeat {
                node: Node::Drive(Joint::KneeL),
                heartbeat: hb,
            }
            .emit(),
        );
        robot.poll(at_ms(7)).unwrap();
        assert_eq!(
            robot.heartbeat(Node::Drive(Joint::KneeL)),
            Some(Sample {
                value: hb,
                stamp: at_ms(7)
            })
        );
    }

    #[test]
    fn the_client_s_heartbeat_reports_the_frames_its_driver_lost() {
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        let own = |robot: &mut BusRobot<Loopback>| {
            robot.can_mut().wire().into_iter().find_map(|m| match m {
                Message::Heartbeat {
                    node: Node::Controller,
                    heartbeat,
                } => Some(heartbeat),
                _ => None,
            })
        };
        robot.poll(at_ms(0)).unwrap();
        assert_eq!(own(&mut robot).unwrap().rx_lost, 0);
        robot.can_mut().lost = 7;
        robot.poll(at_ms(100)).unwrap();
        assert_eq!(robot.stats().receive_lost, 7);
        assert_eq!(own(&mut robot).unwrap().rx_lost, 7);
        // Saturated, not wrapped.
        robot.can_mut().lost = 300;
        robot.poll(at_ms(200)).unwrap();
        assert_eq!(own(&mut robot).unwrap().rx_lost, 255);
    }

    #[test]
    fn a_drive_whose_heartbeat_sequence_starts_again_is_refused_as_restarted() {
        // Sequences 254, 255, 0 (the counter wraps), 3 (two heartbeats lost): one drive's life.
        // Then 0 again: it rebooted. A drive that says Boot after being heard: the same.
        let heartbeat = |sequence, state| {
            Message::Heartbeat {
                node: Node::Drive(Joint::HipL),
                heartbeat: HeartbeatRepr {
                    state,
                    code: ErrorCode::None,
                    sequence,
                    rx_lost: 0,
                },
            }
            .emit()
        };
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        let mut nodes = Nodes::new(Topology::HipsAndKnees);
        tick(&mut robot, &mut nodes, 0);
        for (ms, sequence) in [(1, 254), (2, 255), (3, 0), (4, 3)] {
            robot
                .can_mut()
                .push(heartbeat(sequence, NodeState::Operational));
            robot.poll(at_ms(ms)).unwrap();
            assert!(robot.read_joint(Joint::HipL).is_ok(), "sequence {sequence}");
        }
        assert_eq!(robot.stats().node_restarts, 0);
        robot.can_mut().push(heartbeat(0, NodeState::Ready));
        robot.poll(at_ms(5)).unwrap();
        assert_eq!(
            robot.read_joint(Joint::HipL),
            Err(BusError::DriveRestarted(Joint::HipL))
        );
        // Latched: later feedback without a fault bit does not clear it; other joints read on.
        tick(&mut robot, &mut nodes, 6);
        robot.poll(at_ms(7)).unwrap();
        assert!(robot.read_joint(Joint::HipL).is_err());
        assert!(robot.read_joint(Joint::KneeL).is_ok());
        assert_eq!(robot.stats().node_restarts, 1);

        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        robot.can_mut().push(heartbeat(0, NodeState::Boot));
        robot.poll(at_ms(1)).unwrap();
        assert_eq!(robot.stats().node_restarts, 0, "first heard while booting");
        robot.can_mut().push(heartbeat(1, NodeState::Ready));
        robot.can_mut().push(heartbeat(2, NodeState::Boot));
        robot.poll(at_ms(2)).unwrap();
        assert_eq!(robot.stats().node_restarts, 1);
    }

    #[test]
    fn a_policy_blob_sent_over_the_bus_is_received_whole() {
        let blob: Vec<u8> = (0..200u32).map(|i| (i * 7 + 3) as u8).collect();
        let mut robot =
            BusRobot::with_blob_storage(Loopback::new(), BusConfig::default(), [0u8; 256]);
        let mut sender = Sender::new(BlobKind::LearnedState, &blob).unwrap();
        let mut statuses = Vec::new();
        let mut t_us = 0u64;
        let period = u64::from(SEGMENT_PERIOD_US);
        loop {
            if let Some(frame) = sender.next() {
                robot.can_mut().push(frame);
            }
            robot.poll(Instant::from_ticks(t_us)).unwrap();
            for m in robot.can_mut().wire() {
                if let Message::BlobStatus(s) = m {
                    statuses.push((t_us, s.status));
                }
            }
            if statuses.iter().any(|s| s.1 == TransferStatus::Complete) || t_us > 2_000_000 {
                break;
            }
            t_us += period;
        }
        assert_eq!(robot.blob(), Some((BlobKind::LearnedState, &blob[..])));
        assert_eq!(statuses[0], (0, TransferStatus::Ready));
        assert_eq!(statuses.last().unwrap().1, TransferStatus::Complete);
        // 1 + ⌈200/7⌉ = 30 segments at 10 ms: complete at 290 ms, reported then (the last
        // status was ≥ 100 ms before).
        assert_eq!(statuses.last().unwrap().0, 290_000);
        // No status less than 100 ms after the previous one.
        for pair in statuses.windows(2) {
            assert!(pair[1].0 - pair[0].0 >= u64::from(STATUS_MIN_INTERVAL_US));
        }
    }

    #[test]
    fn without_storage_a_transfer_is_refused() {
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        let mut sender = Sender::new(BlobKind::LearnedState, &[1, 2, 3]).unwrap();
        robot.can_mut().push(sender.next().unwrap());
        robot.poll(at_ms(0)).unwrap();
        let refused = robot.can_mut().wire().into_iter().any(|m| {
            matches!(m, Message::BlobStatus(s)
                if s.status == TransferStatus::Failed(crate::protocol::segmented::TransferError::TooLarge))
        });
        assert!(refused);
    }

    #[test]
    fn a_receive_error_is_reported_and_the_frames_after_it_still_processed() {
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        let feedback = DriveFeedbackRepr::from_state(JointState::default(), false, false).unwrap();
        let bus = robot.can_mut();
        bus.inbox.push_back(Err(TestError));
        bus.push(
            Message::DriveFeedback {
                joint: Joint::HipL,
                feedback,
            }
            .emit(),
        );
        let err = robot.poll(at_ms(3)).unwrap_err();
        assert_eq!(err.kind(), ErrorKind::Bus);
        assert_eq!(robot.stats().receive_errors, 1);
        assert_eq!(robot.read_joint(Joint::HipL).unwrap().stamp, at_ms(3));
    }

    #[test]
    fn a_frame_displaced_from_the_mailboxes_is_sent_at_the_next_poll() {
        let mut bus = Loopback::new();
        bus.capacity = 1;
        let mut robot = BusRobot::new(bus, BusConfig::default());
        // The heartbeat takes the only mailbox; the COMMAND outranks it and displaces it.
        robot.poll(at_ms(0)).unwrap();
        robot.set_torques(&JointTorques::ZERO).unwrap();
        let first = robot.can_mut().wire();
        assert!(matches!(first[..], [Message::Command(_)]));
        robot.poll(at_ms(1)).unwrap();
        let second = robot.can_mut().wire();
        assert!(matches!(second[..], [Message::Heartbeat { .. }]));
        assert_eq!(robot.stats().transmit_dropped, 0);
    }

    #[test]
    fn a_full_transmit_queue_is_a_bus_error() {
        let mut bus = Loopback::new();
        bus.capacity = 1;
        let mut robot = BusRobot::new(bus, BusConfig::default());
        robot.set_torques(&JointTorques::ZERO).unwrap();
        // Same identifier: nothing to displace.
        let err = robot.set_torques(&JointTorques::ZERO).unwrap_err();
        assert_eq!(err, BusError::TransmitBusy);
        assert_eq!(err.kind(), ErrorKind::Bus);
    }
}
