//! The cycle, heartbeat, e-stop and clear messages: a `Packet` view over each data field, and a
//! validated `Repr`.
//!
//! A `XPacket::new_checked(bytes)` checks the length once; after it, no accessor can panic.
//! `XRepr::parse(&packet)` checks every value and returns the message in protocol units;
//! `XRepr::emit(&self, &mut packet)` writes it back. Layouts (byte offsets, little-endian):
//!
//! ```text
//! EMERGENCY_STOP  0x000  2 B  [0] source node id  [1] reason (ErrorCode, ≠ 0)
//! CLEAR           0x001  2 B  [0] source node id  [1] what: bit 0 the e-stop, bit 1 the
//!                             controller's latched faults (≠ 0; bits 2–7 reserved, 0)
//! COMMAND         0x010  8 B  [0..2] HipL  [2..4] KneeL  [4..6] HipR  [6..8] KneeR: i16 torque,
//!                             1 mN·m; −32768 (0x8000) = torque off for that joint
//! DRIVE_FEEDBACK  0x02j  4 B  [0..2] angle i16, 0.1 mrad, |raw| ≤ 31416
//!                             [2..4] bits 0–13 velocity i14, 0.01 rad/s; bit 14 foot switch
//!                             closed; bit 15 drive fault
//! BOOM_FEEDBACK   0x028  6 B  [0..4] hip x i32, 10 µm  [4..6] hip z i16, 0.1 mm
//! HEARTBEAT       0x70n  4 B  [0] NodeState  [1] ErrorCode  [2] sequence (wraps; 0 after boot)
//!                             [3] frames lost on receive since boot (saturates at 255)
//! ```
//!
//! # Foot switches on the drives
//!
//! Each leg's foot switch is wired to the drive of its most distal joint — the knee on the
//! 5-link robot, the hip on the 3-link one — and reported in that drive's feedback at 1 kHz.
//! Other drives send the bit as 0. Reasons: the switch cable crosses one joint instead of
//! running up the whole leg to the boom board; the touchdown edge is sampled at the same instant
//! as the stance leg's angles; and it costs one bit of a frame that is sent anyway, which lets
//! the boom board report at 500 Hz and keeps the 1 kHz cycle inside the 60 % bus budget.

use super::signals::{Angle, HipX, HipZ, Torque, Velocity};
use super::{Error, Node, check_len};
use crate::types::{HipPosition, Joint, JointState, JointTorques, Topology};

fn read_u16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn read_i32(b: &[u8], at: usize) -> i32 {
    i32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn write_u16(b: &mut [u8], at: usize, v: u16) {
    b[at..at + 2].copy_from_slice(&v.to_le_bytes());
}

/// The state a node reports in its heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum NodeState {
    /// Starting up; not yet ready to apply torque.
    Boot = 0,
    /// Ready, torque off.
    Ready = 1,
    /// Applying commanded torque (a drive), or running the control loop with torque on (the
    /// controller).
    Operational = 2,
    /// Latched fault, torque off; the error code says why.
    Fault = 3,
    /// Latched emergency stop, torque off.
    EmergencyStop = 4,
}

impl NodeState {
    /// The state with wire code `code`.
    pub const fn from_code(code: u8) -> Option<NodeState> {
        Some(match code {
            0 => NodeState::Boot,
            1 => NodeState::Ready,
            2 => NodeState::Operational,
            3 => NodeState::Fault,
            4 => NodeState::EmergencyStop,
            _ => return None,
        })
    }

    /// The wire code.
    pub const fn code(self) -> u8 {
        self as u8
    }
}

/// Why the controller's safety gate latched torque-off: codes 1–7 of [`ErrorCode`]
/// ([`ErrorCode::Gate`]). The numbers
/// are stable: they go on the bus in heartbeats and into logs, so a number is never reused for
/// another meaning.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum FaultCode {
    /// A reading was NaN or infinite.
    NonFinite = 1,
    /// A reading was outside what the sensor can physically report.
    OutOfRange = 2,
    /// A reading was older than the stale timeout.
    Stale = 3,
    /// A joint was beyond its mechanical limit.
    JointLimit = 4,
    /// The hip fell below the fall height.
    Fall = 5,
    /// The robot implementation returned an error (bus failure, device fault).
    RobotError = 6,
    /// An operator or a bus node asked for an emergency stop.
    EmergencyStop = 7,
}

impl FaultCode {
    /// Every gate fault.
    pub const ALL: [FaultCode; 7] = [
        FaultCode::NonFinite,
        FaultCode::OutOfRange,
        FaultCode::Stale,
        FaultCode::JointLimit,
        FaultCode::Fall,
        FaultCode::RobotError,
        FaultCode::EmergencyStop,
    ];

    /// The stable numeric code.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The fault for a numeric code, if it is one.
    pub const fn from_code(code: u8) -> Option<FaultCode> {
        Some(match code {
            1 => FaultCode::NonFinite,
            2 => FaultCode::OutOfRange,
            3 => FaultCode::Stale,
            4 => FaultCode::JointLimit,
            5 => FaultCode::Fall,
            6 => FaultCode::RobotError,
            7 => FaultCode::EmergencyStop,
            _ => return None,
        })
    }

    /// The name the DBC's value table gives this code.
    pub const fn name(self) -> &'static str {
        match self {
            FaultCode::NonFinite => "NonFinite",
            FaultCode::OutOfRange => "OutOfRange",
            FaultCode::Stale => "Stale",
            FaultCode::JointLimit => "JointLimit",
            FaultCode::Fall => "Fall",
            FaultCode::RobotError => "RobotError",
            FaultCode::EmergencyStop => "EmergencyStop",
        }
    }

    /// A short description.
    pub const fn description(self) -> &'static str {
        match self {
            FaultCode::NonFinite => "a reading was NaN or infinite",
            FaultCode::OutOfRange => "a reading was outside the sensor's range",
            FaultCode::Stale => "a reading was stale",
            FaultCode::JointLimit => "a joint was beyond its limit",
            FaultCode::Fall => "the robot fell",
            FaultCode::RobotError => "the robot reported an error",
            FaultCode::EmergencyStop => "emergency stop",
        }
    }
}

impl core::fmt::Display for FaultCode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.description())
    }
}

/// The wire code of a gate fault: the same number.
impl From<FaultCode> for ErrorCode {
    fn from(fault: FaultCode) -> Self {
        ErrorCode::Gate(fault)
    }
}

/// A stable error code: in heartbeats, e-stops and logs. A number is never reused for another
/// meaning.
///
/// Codes 1–7 are the controller's safety-gate faults, [`ErrorCode::Gate`] with a [`FaultCode`]
/// of the same number; 8–15 are reserved for later gate faults; 16 and up are faults of a drive
/// or the boom board.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ErrorCode {
    /// No error (0).
    None,
    /// Gate (1–7): the controller's safety gate latched torque-off.
    Gate(FaultCode),
    /// Node (16): a motor or its power stage is too hot.
    OverTemperature,
    /// Node (17): the motor current exceeded its limit.
    OverCurrent,
    /// Node (18): the supply voltage is too low.
    UnderVoltage,
    /// Node (19): a joint encoder, the boom encoders or a foot switch failed its self-check.
    SensorFault,
    /// Node (20): a drive received no `COMMAND` within its watchdog time and removed torque.
    CommandTimeout,
    /// Node (21): the CAN controller went bus-off or error-passive.
    BusError,
    /// Node (22): an internal error (watchdog reset, failed self-test).
    Internal,
    /// Any (23): the reason is not known: the reason of an e-stop frame that did not decode (a
    /// wrong length, no reason, an unknown code), which is obeyed all the same.
    Unknown,
}

impl ErrorCode {
    /// Every code, in the order of their numbers.
    pub const ALL: [ErrorCode; 16] = {
        let mut all = [ErrorCode::None; 16];
        let (mut n, mut code) = (0, 0u8);
        loop {
            if let Some(c) = ErrorCode::from_code(code) {
                all[n] = c;
                n += 1;
            }
            if code == u8::MAX {
                break;
            }
            code += 1;
        }
        assert!(n == all.len(), "ALL must list every code");
        all
    };

    /// The code with number `code`, if it is one.
    pub const fn from_code(code: u8) -> Option<ErrorCode> {
        Some(match code {
            0 => ErrorCode::None,
            16 => ErrorCode::OverTemperature,
            17 => ErrorCode::OverCurrent,
            18 => ErrorCode::UnderVoltage,
            19 => ErrorCode::SensorFault,
            20 => ErrorCode::CommandTimeout,
            21 => ErrorCode::BusError,
            22 => ErrorCode::Internal,
            23 => ErrorCode::Unknown,
            _ => match FaultCode::from_code(code) {
                Some(fault) => ErrorCode::Gate(fault),
                None => return None,
            },
        })
    }

    /// The number.
    pub const fn code(self) -> u8 {
        match self {
            ErrorCode::None => 0,
            ErrorCode::Gate(fault) => fault.code(),
            ErrorCode::OverTemperature => 16,
            ErrorCode::OverCurrent => 17,
            ErrorCode::UnderVoltage => 18,
            ErrorCode::SensorFault => 19,
            ErrorCode::CommandTimeout => 20,
            ErrorCode::BusError => 21,
            ErrorCode::Internal => 22,
            ErrorCode::Unknown => 23,
        }
    }

    /// The gate fault this code carries, if it is one (codes 1–7).
    pub const fn fault(self) -> Option<FaultCode> {
        match self {
            ErrorCode::Gate(fault) => Some(fault),
            _ => None,
        }
    }

    /// The name the DBC's value table gives this code (`Fall`, `OverCurrent`, …).
    pub const fn name(self) -> &'static str {
        match self {
            ErrorCode::None => "None",
            ErrorCode::Gate(fault) => fault.name(),
            ErrorCode::OverTemperature => "OverTemperature",
            ErrorCode::OverCurrent => "OverCurrent",
            ErrorCode::UnderVoltage => "UnderVoltage",
            ErrorCode::SensorFault => "SensorFault",
            ErrorCode::CommandTimeout => "CommandTimeout",
            ErrorCode::BusError => "BusError",
            ErrorCode::Internal => "Internal",
            ErrorCode::Unknown => "Unknown",
        }
    }

    /// A short description.
    pub const fn description(self) -> &'static str {
        match self {
            ErrorCode::None => "no error",
            ErrorCode::Gate(fault) => fault.description(),
            ErrorCode::OverTemperature => "over-temperature",
            ErrorCode::OverCurrent => "over-current",
            ErrorCode::UnderVoltage => "under-voltage",
            ErrorCode::SensorFault => "sensor fault",
            ErrorCode::CommandTimeout => "no command within the watchdog time",
            ErrorCode::BusError => "CAN bus-off or error-passive",
            ErrorCode::Internal => "internal error",
            ErrorCode::Unknown => "unknown reason (a malformed e-stop frame)",
        }
    }
}

impl core::fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.description())
    }
}

// ---------------------------------------------------------------------------------------------
// EMERGENCY_STOP

/// A view over the data of an `EMERGENCY_STOP` frame.
#[derive(Debug, Clone)]
pub struct EmergencyStopPacket<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> EmergencyStopPacket<T> {
    /// The data length, bytes.
    pub const LEN: usize = 2;

    /// A view without a length check; accessors may panic on a short buffer.
    pub const fn new_unchecked(buffer: T) -> Self {
        EmergencyStopPacket { buffer }
    }

    /// A view whose accessors never panic: the length is checked here.
    pub fn new_checked(buffer: T) -> Result<Self, Error> {
        let packet = Self::new_unchecked(buffer);
        packet.check_len()?;
        Ok(packet)
    }

    /// Checks the length.
    pub fn check_len(&self) -> Result<(), Error> {
        check_len("EmergencyStop", self.buffer.as_ref().len(), 2, 2)
    }

    /// The buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// The raw source node id.
    pub fn source(&self) -> u8 {
        self.buffer.as_ref()[0]
    }

    /// The raw reason code.
    pub fn reason(&self) -> u8 {
        self.buffer.as_ref()[1]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> EmergencyStopPacket<T> {
    /// Sets the raw source node id.
    pub fn set_source(&mut self, v: u8) {
        self.buffer.as_mut()[0] = v;
    }

    /// Sets the raw reason code.
    pub fn set_reason(&mut self, v: u8) {
        self.buffer.as_mut()[1] = v;
    }
}

/// An emergency stop: every drive removes torque at once and latches until it is reset; the
/// controller latches too. Sent by any node, repeated every 100 ms while the stop is active so
/// that a node that starts later sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct EmergencyStopRepr {
    /// Who asked for the stop; `None` when the frame did not say (a malformed e-stop, see
    /// [`EmergencyStopRepr::of_any`]).
    pub source: Option<Node>,
    /// Why (never [`ErrorCode::None`]).
    pub reason: ErrorCode,
}

impl EmergencyStopRepr {
    /// Decodes and validates.
    pub fn parse<T: AsRef<[u8]>>(packet: &EmergencyStopPacket<T>) -> Result<Self, Error> {
        let source = Node::from_id(packet.source()).ok_or(Error::OutOfRange {
            signal: "Source",
            raw: packet.source() as i64,
        })?;
        let reason = match ErrorCode::from_code(packet.reason()) {
            Some(ErrorCode::None) | None => {
                return Err(Error::OutOfRange {
                    signal: "Reason",
                    raw: packet.reason() as i64,
                });
            }
            Some(code) => code,
        };
        Ok(EmergencyStopRepr {
            source: Some(source),
            reason,
        })
    }

    /// The stop that a frame on the e-stop identifier stands for, whatever it holds: any frame
    /// on 0x000 stops the robot (docs/protocol.md). The frame's source and reason where its
    /// two bytes say, else `None` and [`ErrorCode::Unknown`]; a frame of any other length
    /// (a remote frame is one of length 0) says neither. A frame that [`EmergencyStopRepr::parse`]
    /// accepts gives the same stop here.
    pub fn of_any(data: &[u8]) -> EmergencyStopRepr {
        let [source, reason] = *data else {
            return EmergencyStopRepr {
                source: None,
                reason: ErrorCode::Unknown,
            };
        };
        EmergencyStopRepr {
            source: Node::from_id(source),
            reason: match ErrorCode::from_code(reason) {
                Some(ErrorCode::None) | None => ErrorCode::Unknown,
                Some(code) => code,
            },
        }
    }

    /// Who asked, for messages: the node's name, or "an unknown node".
    pub fn source_name(&self) -> &'static str {
        self.source.map_or("an unknown node", Node::name)
    }

    /// The data length, bytes.
    pub const fn buffer_len(&self) -> usize {
        2
    }

    /// Encodes into `packet`.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut EmergencyStopPacket<T>) {
        // No source is 0, which no node has: the frame reads back as a malformed stop, a stop.
        packet.set_source(self.source.map_or(0, Node::id));
        packet.set_reason(self.reason.code());
    }
}

// ---------------------------------------------------------------------------------------------
// CLEAR (its own file)

mod clear;
pub use clear::{CLEAR_EMERGENCY_STOP, CLEAR_FAULTS, ClearPacket, ClearRepr};

// ---------------------------------------------------------------------------------------------
// COMMAND

/// The raw torque that means "torque off" in a `COMMAND` slot.
pub const TORQUE_OFF_RAW: i16 = i16::MIN;

/// A view over the data of a `COMMAND` frame.
#[derive(Debug, Clone)]
pub struct CommandPacket<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> CommandPacket<T> {
    /// The data length, bytes.
    pub const LEN: usize = 8;

    /// A view without a length check; accessors may panic on a short buffer.
    pub const fn new_unchecked(buffer: T) -> Self {
        CommandPacket { buffer }
    }

    /// A view whose accessors never panic: the length is checked here.
    pub fn new_checked(buffer: T) -> Result<Self, Error> {
        let packet = Self::new_unchecked(buffer);
        packet.check_len()?;
        Ok(packet)
    }

    /// Checks the length.
    pub fn check_len(&self) -> Result<(), Error> {
        check_len("Command", self.buffer.as_ref().len(), 8, 8)
    }

    /// The buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// The raw torque slot of `joint`.
    pub fn torque_raw(&self, joint: Joint) -> i16 {
        read_u16(self.buffer.as_ref(), 2 * joint.index()) as i16
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> CommandPacket<T> {
    /// Sets the raw torque slot of `joint`.
    pub fn set_torque_raw(&mut self, joint: Joint, raw: i16) {
        write_u16(self.buffer.as_mut(), 2 * joint.index(), raw as u16);
    }
}

/// What one joint's drive is told to do this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum JointCommand {
    /// Remove torque (drive disabled, joint free).
    Off,
    /// Apply this torque.
    Torque(Torque),
}

/// The command of one cycle: what each of the four drives does. Sent by the controller every
/// millisecond; its arrival is the cycle's sync for every node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CommandRepr {
    /// Per joint, in [`Joint::ALL`] order.
    pub joints: [JointCommand; 4],
}

impl CommandRepr {
    /// Every drive torque-off.
    pub const TORQUE_OFF: CommandRepr = CommandRepr {
        joints: [JointCommand::Off; 4],
    };

    /// Torques for the joints `topology` has; the others are off. A torque that is NaN,
    /// infinite or beyond ±32.767 N·m is an error.
    pub fn from_torques(torques: &JointTorques, topology: Topology) -> Result<Self, Error> {
        let mut joints = [JointCommand::Off; 4];
        for joint in Joint::ALL {
            if topology.has(joint) {
                joints[joint.index()] = JointCommand::Torque(Torque::from_nm(torques.get(joint))?);
            }
        }
        Ok(CommandRepr { joints })
    }

    /// The command of `joint`.
    pub const fn joint(&self, joint: Joint) -> JointCommand {
        self.joints[joint.index()]
    }

    /// Whether every drive is told to be torque-off.
    pub fn is_torque_off(&self) -> bool {
        self.joints.iter().all(|c| *c == JointCommand::Off)
    }

    /// Decodes. Every raw value is valid: −32768 is off, the rest are torques.
    pub fn parse<T: AsRef<[u8]>>(packet: &CommandPacket<T>) -> Result<Self, Error> {
        let mut joints = [JointCommand::Off; 4];
        for joint in Joint::ALL {
            let raw = packet.torque_raw(joint);
            if raw != TORQUE_OFF_RAW {
                joints[joint.index()] = JointCommand::Torque(Torque::from_raw(raw)?);
            }
        }
        Ok(CommandRepr { joints })
    }

    /// The data length, bytes.
    pub const fn buffer_len(&self) -> usize {
        8
    }

    /// Encodes into `packet`.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut CommandPacket<T>) {
        for joint in Joint::ALL {
            let raw = match self.joints[joint.index()] {
                JointCommand::Off => TORQUE_OFF_RAW,
                JointCommand::Torque(t) => t.raw(),
            };
            packet.set_torque_raw(joint, raw);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// DRIVE_FEEDBACK

const VELOCITY_MASK: u16 = 0x3FFF;
const FOOT_SWITCH_BIT: u16 = 1 << 14;
const FAULT_BIT: u16 = 1 << 15;

/// A view over the data of a `DRIVE_FEEDBACK` frame.
#[derive(Debug, Clone)]
pub struct DriveFeedbackPacket<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> DriveFeedbackPacket<T> {
    /// The data length, bytes.
    pub const LEN: usize = 4;

    /// A view without a length check; accessors may panic on a short buffer.
    pub const fn new_unchecked(buffer: T) -> Self {
        DriveFeedbackPacket { buffer }
    }

    /// A view whose accessors never panic: the length is checked here.
    pub fn new_checked(buffer: T) -> Result<Self, Error> {
        let packet = Self::new_unchecked(buffer);
        packet.check_len()?;
        Ok(packet)
    }

    /// Checks the length.
    pub fn check_len(&self) -> Result<(), Error> {
        check_len("DriveFeedback", self.buffer.as_ref().len(), 4, 4)
    }

    /// The buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// The raw angle.
    pub fn angle_raw(&self) -> i16 {
        read_u16(self.buffer.as_ref(), 0) as i16
    }

    /// The raw velocity, sign-extended from 14 bits.
    pub fn velocity_raw(&self) -> i16 {
        let bits = read_u16(self.buffer.as_ref(), 2) & VELOCITY_MASK;
        // Shift the 14-bit field to the top and back: an arithmetic shift sign-extends.
        ((bits << 2) as i16) >> 2
    }

    /// Whether the foot switch is closed.
    pub fn foot_switch(&self) -> bool {
        read_u16(self.buffer.as_ref(), 2) & FOOT_SWITCH_BIT != 0
    }

    /// Whether the drive reports a fault.
    pub fn fault(&self) -> bool {
        read_u16(self.buffer.as_ref(), 2) & FAULT_BIT != 0
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> DriveFeedbackPacket<T> {
    /// Sets the raw angle.
    pub fn set_angle_raw(&mut self, raw: i16) {
        write_u16(self.buffer.as_mut(), 0, raw as u16);
    }

    /// Sets the velocity and the two flags (`velocity_raw` is truncated to 14 bits).
    pub fn set_status(&mut self, velocity_raw: i16, foot_switch: bool, fault: bool) {
        let mut word = velocity_raw as u16 & VELOCITY_MASK;
        if foot_switch {
            word |= FOOT_SWITCH_BIT;
        }
        if fault {
            word |= FAULT_BIT;
        }
        write_u16(self.buffer.as_mut(), 2, word);
    }
}

/// One drive's reading, sampled when the cycle's `COMMAND` arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct DriveFeedbackRepr {
    /// Joint angle.
    pub angle: Angle,
    /// Joint angular velocity.
    pub velocity: Velocity,
    /// The leg's foot switch is closed (only the leg's most distal drive reports it).
    pub foot_switch: bool,
    /// The drive has a fault and applies no torque; its heartbeat carries the code.
    pub fault: bool,
}

impl DriveFeedbackRepr {
    /// From a joint state in SI units.
    pub fn from_state(state: JointState, foot_switch: bool, fault: bool) -> Result<Self, Error> {
        Ok(DriveFeedbackRepr {
            angle: Angle::from_rad(state.angle_rad)?,
            velocity: Velocity::from_rad_s(state.velocity_rad_s)?,
            foot_switch,
            fault,
        })
    }

    /// The joint state in SI units.
    pub fn state(&self) -> JointState {
        JointState {
            angle_rad: self.angle.rad(),
            velocity_rad_s: self.velocity.rad_s(),
        }
    }

    /// Decodes and validates (the angle must be within ±π).
    pub fn parse<T: AsRef<[u8]>>(packet: &DriveFeedbackPacket<T>) -> Result<Self, Error> {
        Ok(DriveFeedbackRepr {
            angle: Angle::from_raw(packet.angle_raw())?,
            velocity: Velocity::from_raw(packet.velocity_raw())?,
            foot_switch: packet.foot_switch(),
            fault: packet.fault(),
        })
    }

    /// The data length, bytes.
    pub const fn buffer_len(&self) -> usize {
        4
    }

    /// Encodes into `packet`.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut DriveFeedbackPacket<T>) {
        packet.set_angle_raw(self.angle.raw());
        packet.set_status(self.velocity.raw(), self.foot_switch, self.fault);
    }
}

// ---------------------------------------------------------------------------------------------
// BOOM_FEEDBACK

/// A view over the data of a `BOOM_FEEDBACK` frame.
#[derive(Debug, Clone)]
pub struct BoomFeedbackPacket<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> BoomFeedbackPacket<T> {
    /// The data length, bytes.
    pub const LEN: usize = 6;
    /// The data length of a boom board that reports the foot switches, bytes.
    pub const LEN_WITH_SWITCHES: usize = 7;

    /// A view without a length check; accessors may panic on a short buffer.
    pub const fn new_unchecked(buffer: T) -> Self {
        BoomFeedbackPacket { buffer }
    }

    /// A view whose accessors never panic: the length is checked here.
    pub fn new_checked(buffer: T) -> Result<Self, Error> {
        let packet = Self::new_unchecked(buffer);
        packet.check_len()?;
        Ok(packet)
    }

    /// Checks the length.
    pub fn check_len(&self) -> Result<(), Error> {
        check_len("BoomFeedback", self.buffer.as_ref().len(), 6, 7)
    }

    /// The buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// The raw hip x.
    pub fn x_raw(&self) -> i32 {
        read_i32(self.buffer.as_ref(), 0)
    }

    /// The raw hip z.
    pub fn z_raw(&self) -> i16 {
        read_u16(self.buffer.as_ref(), 4) as i16
    }

    /// The raw foot-switch byte of a 7-byte frame (bit 0 left, bit 1 right); `None` in a
    /// 6-byte one.
    pub fn switches_raw(&self) -> Option<u8> {
        self.buffer.as_ref().get(6).copied()
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> BoomFeedbackPacket<T> {
    /// Sets the raw hip x.
    pub fn set_x_raw(&mut self, raw: i32) {
        self.buffer.as_mut()[0..4].copy_from_slice(&raw.to_le_bytes());
    }

    /// Sets the raw hip z.
    pub fn set_z_raw(&mut self, raw: i16) {
        write_u16(self.buffer.as_mut(), 4, raw as u16);
    }

    /// Sets the raw foot-switch byte (a 7-byte buffer).
    pub fn set_switches_raw(&mut self, raw: u8) {
        self.buffer.as_mut()[6] = raw;
    }
}

/// The hip position measured by the boom board, sent on every second `COMMAND` (500 Hz); on
/// a robot whose drives cannot carry the foot switches (ODrive, MIT), the boom board reads
/// them too, sends them in a 7th byte and answers every `COMMAND` (1 kHz).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BoomFeedbackRepr {
    /// Horizontal position, along the walking direction.
    pub x: HipX,
    /// Height above the ground below the hip.
    pub z: HipZ,
    /// The foot switches `[left, right]`, closed = `true`, from a boom board that reads them.
    pub foot_switches: Option<[bool; 2]>,
}

impl BoomFeedbackRepr {
    /// From a hip position in SI units.
    pub fn from_hip(hip: HipPosition) -> Result<Self, Error> {
        Ok(BoomFeedbackRepr {
            x: HipX::from_m(hip.x_m)?,
            z: HipZ::from_m(hip.z_m)?,
            foot_switches: None,
        })
    }

    /// The hip position in SI units.
    pub fn hip(&self) -> HipPosition {
        HipPosition {
            x_m: self.x.m(),
            z_m: self.z.m(),
        }
    }

    /// Decodes. Every raw value is a valid position; a switch byte with a bit above bit 1
    /// set is out of range.
    pub fn parse<T: AsRef<[u8]>>(packet: &BoomFeedbackPacket<T>) -> Result<Self, Error> {
        let foot_switches = match packet.switches_raw() {
            None => None,
            Some(raw @ 0..=3) => Some([raw & 1 != 0, raw & 2 != 0]),
            Some(raw) => {
                return Err(Error::OutOfRange {
                    signal: "FootSwitches",
                    raw: i64::from(raw),
                });
            }
        };
        Ok(BoomFeedbackRepr {
            x: HipX::from_raw(packet.x_raw())?,
            z: HipZ::from_raw(packet.z_raw())?,
            foot_switches,
        })
    }

    /// The data length, bytes.
    pub const fn buffer_len(&self) -> usize {
        match self.foot_switches {
            None => 6,
            Some(_) => 7,
        }
    }

    /// Encodes into `packet`.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut BoomFeedbackPacket<T>) {
        packet.set_x_raw(self.x.raw());
        packet.set_z_raw(self.z.raw());
        if let Some([left, right]) = self.foot_switches {
            packet.set_switches_raw(u8::from(left) | u8::from(right) << 1);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// HEARTBEAT

/// A view over the data of a `HEARTBEAT` frame.
#[derive(Debug, Clone)]
pub struct HeartbeatPacket<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> HeartbeatPacket<T> {
    /// The data length, bytes.
    pub const LEN: usize = 4;

    /// A view without a length check; accessors may panic on a short buffer.
    pub const fn new_unchecked(buffer: T) -> Self {
        HeartbeatPacket { buffer }
    }

    /// A view whose accessors never panic: the length is checked here.
    pub fn new_checked(buffer: T) -> Result<Self, Error> {
        let packet = Self::new_unchecked(buffer);
        packet.check_len()?;
        Ok(packet)
    }

    /// Checks the length.
    pub fn check_len(&self) -> Result<(), Error> {
        check_len("Heartbeat", self.buffer.as_ref().len(), 4, 4)
    }

    /// The buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// The raw state.
    pub fn state(&self) -> u8 {
        self.buffer.as_ref()[0]
    }

    /// The raw error code.
    pub fn code(&self) -> u8 {
        self.buffer.as_ref()[1]
    }

    /// The sequence counter.
    pub fn sequence(&self) -> u8 {
        self.buffer.as_ref()[2]
    }

    /// Frames the node lost on receive since boot, saturated at 255.
    pub fn rx_lost(&self) -> u8 {
        self.buffer.as_ref()[3]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> HeartbeatPacket<T> {
    /// Sets the raw state.
    pub fn set_state(&mut self, v: u8) {
        self.buffer.as_mut()[0] = v;
    }

    /// Sets the raw error code.
    pub fn set_code(&mut self, v: u8) {
        self.buffer.as_mut()[1] = v;
    }

    /// Sets the sequence counter.
    pub fn set_sequence(&mut self, v: u8) {
        self.buffer.as_mut()[2] = v;
    }

    /// Sets the count of frames lost on receive.
    pub fn set_rx_lost(&mut self, v: u8) {
        self.buffer.as_mut()[3] = v;
    }
}

/// A node's heartbeat, every 100 ms: its state and error code, a counter that wraps, so a
/// reboot (the counter back at 0 with state `Boot`) and lost heartbeats can be told apart, and
/// the frames it lost on receive (a full FIFO or queue, a full socket), so that no loss is
/// silent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct HeartbeatRepr {
    /// The node's state.
    pub state: NodeState,
    /// Why it is in `Fault` or `EmergencyStop` (else usually [`ErrorCode::None`]).
    pub code: ErrorCode,
    /// Heartbeats sent since boot, modulo 256.
    pub sequence: u8,
    /// Frames the node lost on receive since boot, saturated at 255 (0: none lost).
    pub rx_lost: u8,
}

impl HeartbeatRepr {
    /// Decodes and validates the state and the code.
    pub fn parse<T: AsRef<[u8]>>(packet: &HeartbeatPacket<T>) -> Result<Self, Error> {
        Ok(HeartbeatRepr {
            state: NodeState::from_code(packet.state()).ok_or(Error::OutOfRange {
                signal: "State",
                raw: packet.state() as i64,
            })?,
            code: ErrorCode::from_code(packet.code()).ok_or(Error::OutOfRange {
                signal: "ErrorCode",
                raw: packet.code() as i64,
            })?,
            sequence: packet.sequence(),
            rx_lost: packet.rx_lost(),
        })
    }

    /// The data length, bytes.
    pub const fn buffer_len(&self) -> usize {
        4
    }

    /// Encodes into `packet`.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut HeartbeatPacket<T>) {
        packet.set_state(self.state.code());
        packet.set_code(self.code.code());
        packet.set_sequence(self.sequence);
        packet.set_rx_lost(self.rx_lost);
    }
}

#[cfg(test)]
mod tests;
