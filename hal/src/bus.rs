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

use crate::drives::client::{
    AxisCondition, DriveError, DriveFrame, DriveSet, Drives, FootfallOnly, Frames, Received,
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

mod config;
mod error;
mod receive;
mod send;
mod traits;

pub use crate::can::{MemoryFrame, StampedReceive, Unstamped};
pub use crate::drives::description::switch_drive;
pub use config::BusConfig;
pub use error::{BusError, BusStats};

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
}

impl<C: StampedReceive, B: AsRef<[u8]> + AsMut<[u8]>, D: DriveSet> BusRobot<C, B, D> {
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

#[cfg(test)]
mod tests;
