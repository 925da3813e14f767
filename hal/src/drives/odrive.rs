//! ODrive's CANSimple protocol (firmware 0.6): the subset a torque-controlled joint needs.
//!
//! Every axis is a node with an id of 0–63; a frame's 11-bit identifier is `node << 5 | cmd`.
//! Multi-byte fields are little-endian, floats IEEE 754 binary32 (ODrive's CAN protocol
//! documentation, "CAN Messages").
//!
//! | cmd | message | direction | data |
//! | --- | --- | --- | --- |
//! | 0x001 | `Heartbeat` | axis → host, cyclic | `Axis_Error` u32, `Axis_State` u8, `Procedure_Result` u8, `Trajectory_Done_Flag` u8 (bit 0), 8 B |
//! | 0x002 | `Estop` | host → axis | none |
//! | 0x007 | `Set_Axis_State` | host → axis | `Axis_Requested_State` u32 |
//! | 0x009 | `Get_Encoder_Estimates` | axis → host, cyclic | `Pos_Estimate` f32 (turns), `Vel_Estimate` f32 (turns/s) |
//! | 0x00B | `Set_Controller_Mode` | host → axis | `Control_Mode` u32, `Input_Mode` u32 |
//! | 0x00E | `Set_Input_Torque` | host → axis | `Input_Torque` f32 (N·m) |
//! | 0x018 | `Clear_Errors` | host → axis | `Identify` u8 |
//!
//! The axis's watchdog, if enabled, disarms it when no command arrives in time; its errors show
//! in the heartbeat's `Axis_Error` bits, and `Clear_Errors` clears them.

use core::fmt;

/// The highest node id of a CANSimple axis (6 bits).
pub const MAX_NODE_ID: u8 = 0x3F;

/// A CANSimple command id (the lower 5 bits of the identifier).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Cmd {
    /// 0x001, axis → host.
    Heartbeat,
    /// 0x002, host → axis.
    Estop,
    /// 0x007, host → axis.
    SetAxisState,
    /// 0x009, axis → host.
    GetEncoderEstimates,
    /// 0x00B, host → axis.
    SetControllerMode,
    /// 0x00E, host → axis.
    SetInputTorque,
    /// 0x018, host → axis.
    ClearErrors,
}

impl Cmd {
    /// The command id.
    pub const fn id(self) -> u16 {
        match self {
            Cmd::Heartbeat => 0x001,
            Cmd::Estop => 0x002,
            Cmd::SetAxisState => 0x007,
            Cmd::GetEncoderEstimates => 0x009,
            Cmd::SetControllerMode => 0x00B,
            Cmd::SetInputTorque => 0x00E,
            Cmd::ClearErrors => 0x018,
        }
    }

    /// The command of an id, if it is one of the subset.
    pub const fn from_id(id: u16) -> Option<Cmd> {
        Some(match id {
            0x001 => Cmd::Heartbeat,
            0x002 => Cmd::Estop,
            0x007 => Cmd::SetAxisState,
            0x009 => Cmd::GetEncoderEstimates,
            0x00B => Cmd::SetControllerMode,
            0x00E => Cmd::SetInputTorque,
            0x018 => Cmd::ClearErrors,
            _ => return None,
        })
    }

    /// Its data length, bytes.
    pub const fn data_len(self) -> usize {
        match self {
            Cmd::Heartbeat | Cmd::GetEncoderEstimates | Cmd::SetControllerMode => 8,
            Cmd::Estop => 0,
            Cmd::SetAxisState | Cmd::SetInputTorque => 4,
            Cmd::ClearErrors => 1,
        }
    }
}

/// The 11-bit identifier of `cmd` for the axis `node` (at most [`MAX_NODE_ID`]).
pub const fn frame_id(node: u8, cmd: Cmd) -> Option<u16> {
    if node > MAX_NODE_ID {
        return None;
    }
    Some((node as u16) << 5 | cmd.id())
}

/// The axis and command of an 11-bit identifier (`None` for a command outside the subset).
pub const fn split_id(id: u16) -> Option<(u8, Cmd)> {
    if id > 0x7FF {
        return None;
    }
    match Cmd::from_id(id & 0x1F) {
        Some(cmd) => Some(((id >> 5) as u8, cmd)),
        None => None,
    }
}

/// An axis state (ODrive's `AxisState`), the values this subset uses; others are kept as read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AxisState {
    /// 0: not yet known (an axis reports it while it powers up).
    Undefined,
    /// 1: disarmed, no current.
    Idle,
    /// 2: the power-up procedure its `config.startup_*` flags choose.
    StartupSequence,
    /// 8: the controller runs; torque commands act.
    ClosedLoopControl,
    /// Any other state (calibration, homing, ...), by its number.
    Other(u8),
}

impl AxisState {
    /// Its number on the wire.
    pub const fn code(self) -> u8 {
        match self {
            AxisState::Undefined => 0,
            AxisState::Idle => 1,
            AxisState::StartupSequence => 2,
            AxisState::ClosedLoopControl => 8,
            AxisState::Other(code) => code,
        }
    }

    /// The state of a number.
    pub const fn from_code(code: u8) -> AxisState {
        match code {
            0 => AxisState::Undefined,
            1 => AxisState::Idle,
            2 => AxisState::StartupSequence,
            8 => AxisState::ClosedLoopControl,
            other => AxisState::Other(other),
        }
    }

    /// Whether the axis is busy with a procedure of its own, from which it returns to idle: its
    /// power-up (undefined, the startup sequence) or a calibration (full sequence 3, motor 4,
    /// encoder index search 6, encoder offset 7), run at power-up or from ODrive's tool. Torque
    /// waits for it to end.
    pub const fn is_procedure(self) -> bool {
        matches!(
            self,
            AxisState::Undefined | AxisState::StartupSequence | AxisState::Other(3 | 4 | 6 | 7)
        )
    }

    /// ODrive's name of the state.
    pub const fn name(self) -> &'static str {
        match self.code() {
            0 => "UNDEFINED",
            1 => "IDLE",
            2 => "STARTUP_SEQUENCE",
            3 => "FULL_CALIBRATION_SEQUENCE",
            4 => "MOTOR_CALIBRATION",
            6 => "ENCODER_INDEX_SEARCH",
            7 => "ENCODER_OFFSET_CALIBRATION",
            8 => "CLOSED_LOOP_CONTROL",
            9 => "LOCKIN_SPIN",
            10 => "ENCODER_DIR_FIND",
            11 => "HOMING",
            _ => "(a state outside CANSimple 0.6's list)",
        }
    }
}

/// ODrive 0.6's `ODriveError` bits (`Axis_Error` of the heartbeat), the ones the client acts on.
pub mod axis_error {
    /// The axis is starting up or reconfiguring: it clears itself.
    pub const INITIALIZING: u32 = 0x0000_0001;
    /// The axis was armed and no torque command came within `axis.config.watchdog_timeout`.
    pub const WATCHDOG_TIMER_EXPIRED: u32 = 0x0100_0000;
    /// An `Estop` (CAN, or the axis's own e-stop input): latched until `Clear_Errors`.
    pub const ESTOP_REQUESTED: u32 = 0x0200_0000;

    /// ODrive's names of the bits of `error`, the known ones, in bit order.
    pub fn names(error: u32) -> impl Iterator<Item = &'static str> {
        const NAMES: [(u32, &str); 22] = [
            (0x0000_0001, "INITIALIZING"),
            (0x0000_0002, "SYSTEM_LEVEL"),
            (0x0000_0004, "TIMING_ERROR"),
            (0x0000_0008, "MISSING_ESTIMATE"),
            (0x0000_0010, "BAD_CONFIG"),
            (0x0000_0020, "DRV_FAULT"),
            (0x0000_0040, "MISSING_INPUT"),
            (0x0000_0100, "DC_BUS_OVER_VOLTAGE"),
            (0x0000_0200, "DC_BUS_UNDER_VOLTAGE"),
            (0x0000_0400, "DC_BUS_OVER_CURRENT"),
            (0x0000_0800, "DC_BUS_OVER_REGEN_CURRENT"),
            (0x0000_1000, "CURRENT_LIMIT_VIOLATION"),
            (0x0000_2000, "MOTOR_OVER_TEMP"),
            (0x0000_4000, "INVERTER_OVER_TEMP"),
            (0x0000_8000, "VELOCITY_LIMIT_VIOLATION"),
            (0x0001_0000, "POSITION_LIMIT_VIOLATION"),
            (0x0100_0000, "WATCHDOG_TIMER_EXPIRED"),
            (0x0200_0000, "ESTOP_REQUESTED"),
            (0x0400_0000, "SPINOUT_DETECTED"),
            (0x0800_0000, "BRAKE_RESISTOR_DISARMED"),
            (0x1000_0000, "THERMISTOR_DISCONNECTED"),
            (0x4000_0000, "CALIBRATION_ERROR"),
        ];
        NAMES
            .into_iter()
            .filter(move |(bit, _)| error & bit != 0)
            .map(|(_, name)| name)
    }
}

/// `Control_Mode` 1: torque control.
pub const CONTROL_MODE_TORQUE: u32 = 1;
/// `Input_Mode` 1: passthrough (the input is applied as it arrives).
pub const INPUT_MODE_PASSTHROUGH: u32 = 1;

/// Why an ODrive frame could not be written or read.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum OdriveError {
    /// A frame's data has the wrong length for its command.
    Length {
        /// The command.
        cmd: Cmd,
        /// Its length, bytes.
        actual: usize,
    },
    /// A torque to send is NaN or infinite.
    NonFinite,
}

impl fmt::Display for OdriveError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            OdriveError::Length { cmd, actual } => write!(
                f,
                "an ODrive {cmd:?} frame has {} data bytes, this one {actual}: check the axis's \
                 firmware version (CANSimple 0.6 is read here)",
                cmd.data_len()
            ),
            OdriveError::NonFinite => {
                f.write_str("the torque for an ODrive axis is not finite: nothing was sent")
            }
        }
    }
}

impl core::error::Error for OdriveError {}

fn exact<const N: usize>(cmd: Cmd, data: &[u8]) -> Result<[u8; N], OdriveError> {
    data.try_into().map_err(|_| OdriveError::Length {
        cmd,
        actual: data.len(),
    })
}

/// `Heartbeat`: the axis's errors and state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Heartbeat {
    /// `Axis_Error`: the active error bits (0: none).
    pub axis_error: u32,
    /// `Axis_State`.
    pub axis_state: AxisState,
    /// `Procedure_Result`.
    pub procedure_result: u8,
    /// `Trajectory_Done_Flag`.
    pub trajectory_done: bool,
}

impl Heartbeat {
    /// Reads a heartbeat's 8 bytes.
    pub fn parse(data: &[u8]) -> Result<Heartbeat, OdriveError> {
        let d: [u8; 8] = exact(Cmd::Heartbeat, data)?;
        Ok(Heartbeat {
            axis_error: u32::from_le_bytes([d[0], d[1], d[2], d[3]]),
            axis_state: AxisState::from_code(d[4]),
            procedure_result: d[5],
            trajectory_done: d[6] & 1 != 0,
        })
    }

    /// Its 8 bytes (the simulator's axis).
    pub fn emit(&self) -> [u8; 8] {
        let e = self.axis_error.to_le_bytes();
        [
            e[0],
            e[1],
            e[2],
            e[3],
            self.axis_state.code(),
            self.procedure_result,
            u8::from(self.trajectory_done),
            0,
        ]
    }
}

/// `Get_Encoder_Estimates`: the axis's position and velocity, in turns of its motor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EncoderEstimates {
    /// `Pos_Estimate`, turns.
    pub position_turns: f32,
    /// `Vel_Estimate`, turns/s.
    pub velocity_turns_s: f32,
}

impl EncoderEstimates {
    /// Reads the estimates' 8 bytes.
    pub fn parse(data: &[u8]) -> Result<EncoderEstimates, OdriveError> {
        let d: [u8; 8] = exact(Cmd::GetEncoderEstimates, data)?;
        Ok(EncoderEstimates {
            position_turns: f32::from_le_bytes([d[0], d[1], d[2], d[3]]),
            velocity_turns_s: f32::from_le_bytes([d[4], d[5], d[6], d[7]]),
        })
    }

    /// Their 8 bytes (the simulator's axis).
    pub fn emit(&self) -> [u8; 8] {
        let (p, v) = (
            self.position_turns.to_le_bytes(),
            self.velocity_turns_s.to_le_bytes(),
        );
        [p[0], p[1], p[2], p[3], v[0], v[1], v[2], v[3]]
    }
}

/// `Set_Input_Torque`'s 4 bytes for `torque_nm` (of the motor, as the axis is configured).
pub fn input_torque(torque_nm: f32) -> Result<[u8; 4], OdriveError> {
    if !torque_nm.is_finite() {
        return Err(OdriveError::NonFinite);
    }
    Ok(torque_nm.to_le_bytes())
}

/// The torque a `Set_Input_Torque` frame asks for (the simulator's axis).
pub fn parse_input_torque(data: &[u8]) -> Result<f32, OdriveError> {
    Ok(f32::from_le_bytes(exact(Cmd::SetInputTorque, data)?))
}

/// `Set_Axis_State`'s 4 bytes.
pub fn axis_state_request(state: AxisState) -> [u8; 4] {
    u32::from(state.code()).to_le_bytes()
}

/// The state a `Set_Axis_State` frame asks for; a number beyond a byte reads as `Other(255)`.
pub fn parse_axis_state_request(data: &[u8]) -> Result<AxisState, OdriveError> {
    let code = u32::from_le_bytes(exact(Cmd::SetAxisState, data)?);
    Ok(AxisState::from_code(u8::try_from(code).unwrap_or(u8::MAX)))
}

/// `Set_Controller_Mode`'s 8 bytes: torque control, passthrough input.
pub fn torque_control_mode() -> [u8; 8] {
    let (c, i) = (
        CONTROL_MODE_TORQUE.to_le_bytes(),
        INPUT_MODE_PASSTHROUGH.to_le_bytes(),
    );
    [c[0], c[1], c[2], c[3], i[0], i[1], i[2], i[3]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn identifiers_are_the_node_above_the_command() {
        // ODrive's documentation: "an Axis ID of 0x01 with a command of 0x0C would result in a
        // message ID 0x2C"; 0x0C is not in this subset, so the same arithmetic on 0x0E and 0x09.
        assert_eq!((0x01u16 << 5) | 0x0C, 0x2C);
        assert_eq!(frame_id(0x01, Cmd::SetInputTorque), Some(0x2E));
        assert_eq!(frame_id(0x3F, Cmd::GetEncoderEstimates), Some(0x7E9));
        assert_eq!(frame_id(0x40, Cmd::Heartbeat), None);
        assert_eq!(split_id(0x2E), Some((1, Cmd::SetInputTorque)));
        assert_eq!(split_id(0x2C), None, "Set_Input_Pos is outside the subset");
        for cmd in [
            Cmd::Heartbeat,
            Cmd::Estop,
            Cmd::SetAxisState,
            Cmd::GetEncoderEstimates,
            Cmd::SetControllerMode,
            Cmd::SetInputTorque,
            Cmd::ClearErrors,
        ] {
            for node in [0, 7, MAX_NODE_ID] {
                assert_eq!(split_id(frame_id(node, cmd).unwrap()), Some((node, cmd)));
            }
        }
    }

    #[test]
    fn a_heartbeat_reads_as_odrives_dbc_reads_it() {
        // The odrive_can package's example of ODrive's DBC: Axis_Error 1, Axis_State 11
        // (HOMING) encode as 01 00 00 00 0b 00 00 00.
        let hb = Heartbeat::parse(&[0x01, 0, 0, 0, 0x0B, 0, 0, 0]).unwrap();
        assert_eq!(hb.axis_error, 1);
        assert_eq!(hb.axis_state, AxisState::Other(11));
        assert!(!hb.trajectory_done);
        assert_eq!(hb.emit(), [0x01, 0, 0, 0, 0x0B, 0, 0, 0]);
        let armed = Heartbeat {
            axis_error: 0x0100_0000, // WATCHDOG_TIMER_EXPIRED
            axis_state: AxisState::ClosedLoopControl,
            procedure_result: 0,
            trajectory_done: true,
        };
        assert_eq!(armed.emit(), [0, 0, 0, 0x01, 8, 0, 1, 0]);
        assert_eq!(Heartbeat::parse(&armed.emit()), Ok(armed));
        assert_eq!(
            Heartbeat::parse(&[0; 7]),
            Err(OdriveError::Length {
                cmd: Cmd::Heartbeat,
                actual: 7
            })
        );
    }

    #[test]
    fn floats_are_little_endian_ieee_754() {
        // 1.5 = 0x3FC00000; −2.0 = 0xC0000000.
        assert_eq!(input_torque(1.5).unwrap(), [0x00, 0x00, 0xC0, 0x3F]);
        assert_eq!(input_torque(f32::NAN), Err(OdriveError::NonFinite));
        let e = EncoderEstimates::parse(&[0, 0, 0xC0, 0x3F, 0, 0, 0, 0xC0]).unwrap();
        assert_eq!((e.position_turns, e.velocity_turns_s), (1.5, -2.0));
        assert_eq!(parse_input_torque(&[0, 0, 0xC0, 0x3F]), Ok(1.5));
        assert_eq!(torque_control_mode(), [1, 0, 0, 0, 1, 0, 0, 0]);
        assert_eq!(
            axis_state_request(AxisState::ClosedLoopControl),
            [8, 0, 0, 0]
        );
        assert_eq!(
            parse_axis_state_request(&[8, 0, 0, 0]),
            Ok(AxisState::ClosedLoopControl)
        );
        assert_eq!(
            parse_axis_state_request(&[0, 1, 0, 0]),
            Ok(AxisState::Other(255))
        );
    }

    proptest! {
        #[test]
        fn any_bytes_parse_or_name_the_length_without_a_panic(
            data in proptest::collection::vec(any::<u8>(), 0..=8),
        ) {
            prop_assert_eq!(Heartbeat::parse(&data).is_ok(), data.len() == 8);
            prop_assert_eq!(EncoderEstimates::parse(&data).is_ok(), data.len() == 8);
            prop_assert_eq!(parse_input_torque(&data).is_ok(), data.len() == 4);
            prop_assert_eq!(parse_axis_state_request(&data).is_ok(), data.len() == 4);
        }

        #[test]
        fn estimates_round_trip_bit_for_bit(p in any::<u32>(), v in any::<u32>()) {
            let e = EncoderEstimates { position_turns: f32::from_bits(p), velocity_turns_s: f32::from_bits(v) };
            let back = EncoderEstimates::parse(&e.emit()).unwrap();
            prop_assert_eq!((back.position_turns.to_bits(), back.velocity_turns_s.to_bits()), (p, v));
        }
    }
}
