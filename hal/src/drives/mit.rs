//! The MIT mini-cheetah actuator protocol: the frames of Ben Katz's motor-controller firmware,
//! spoken by the CubeMars AK series and other quasi-direct-drive actuators in their "MIT mode".
//!
//! The drive runs the PD law itself, τ = kp·(p_des − p) + kd·(v_des − v) + τ_ff, at its own
//! rate; the controller sends the five terms each cycle and the drive answers with its state.
//! Every value is an unsigned integer spread linearly over a range the drive's model fixes
//! (its `P_MAX`, `V_MAX`, `T_MAX`, and kp and kd from 0): [`MitRanges`].
//!
//! ```text
//!  command, controller → drive (identifier: the drive's id), 8 bytes, big-endian fields:
//!    byte  0        1        2        3        4        5        6        7
//!          pppppppp pppppppp vvvvvvvv vvvvKKKK KKKKKKKK dddddddd ddddtttt tttttttt
//!          p position 16 bits · v velocity 12 · K kp 12 · d kd 12 · t feed-forward torque 12
//!
//!  reply, drive → controller, 6 bytes, or 8 (CubeMars firmware that adds its status):
//!    byte  0        1        2        3        4        5        6        7
//!          iiiiiiii pppppppp pppppppp vvvvvvvv vvvvtttt tttttttt TTTTTTTT eeeeeeee
//!          i the drive's id · p position 16 · v velocity 12 · t torque 12
//!          T temperature, °C (signed byte) · e error code (0: none)
//!
//!  special commands, 8 bytes: FF FF FF FF FF FF FF FC  enter motor mode
//!                             FF FF FF FF FF FF FF FD  exit motor mode
//!                             FF FF FF FF FF FF FF FE  set the present position as zero
//! ```
//!
//! A value x in [min, max] is sent as ⌊(x − min)·(2^bits − 1)/(max − min)⌋ and read back as
//! u·(max − min)/(2^bits − 1) + min, both in f32: the reference firmware's `float_to_uint` and
//! `uint_to_float`, so that a frame written here is the frame the reference tools write
//! (docs/choices.md, "MIT drives"). Where the reference clamps a value outside its range, this
//! codec refuses it, as the Footfall codec does: a target the drive cannot take is an error of
//! the caller's configuration, not a value to change silently.

use core::fmt;

/// The encoding ranges of one drive model: position ±`position_rad`, velocity
/// ±`velocity_rad_s`, torque ±`torque_nm`, kp in [0, `kp_max`], kd in [0, `kd_max`]. They are a
/// property of the drive's firmware (its `P_MAX`, `V_MAX`, `T_MAX`, `KP_MAX`, `KD_MAX`), and the
/// controller must use the drive's own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MitRanges {
    /// P_MAX, rad (of the output shaft).
    pub position_rad: f32,
    /// V_MAX, rad/s.
    pub velocity_rad_s: f32,
    /// T_MAX, N·m.
    pub torque_nm: f32,
    /// KP_MAX, N·m/rad.
    pub kp_max_nm_per_rad: f32,
    /// KD_MAX, N·m·s/rad.
    pub kd_max_nm_s_per_rad: f32,
}

// The CubeMars AK series' MIT-mode ranges, from "AK Series Actuator Driver Manual" V1.0.8
// (CubeMars), section 5.3 "MIT power mode communication protocol", the table of each module's
// position, speed, torque, Kp and Kd ranges (pp. 49–50): position ±12.5 rad, Kp 0–500 and Kd
// 0–5 for every module; speed and torque per module. docs/choices.md, "MIT actuator models".
const fn ak(velocity_rad_s: f32, torque_nm: f32) -> MitRanges {
    MitRanges {
        position_rad: 12.5,
        velocity_rad_s,
        torque_nm,
        kp_max_nm_per_rad: 500.0,
        kd_max_nm_s_per_rad: 5.0,
    }
}

impl MitRanges {
    /// The mini-cheetah actuator's firmware (Ben Katz's motor controller, `P_MAX` … `KD_MAX` of
    /// its `CAN_com`): ±12.5 rad, ±65 rad/s, ±18 N·m, kp ≤ 500, kd ≤ 5.
    pub const MINI_CHEETAH: MitRanges = MitRanges {
        position_rad: 12.5,
        velocity_rad_s: 65.0,
        torque_nm: 18.0,
        kp_max_nm_per_rad: 500.0,
        kd_max_nm_s_per_rad: 5.0,
    };
    /// CubeMars AK10-9 in MIT mode: ±12.5 rad, ±50 rad/s, ±65 N·m, kp ≤ 500, kd ≤ 5 (AK Series
    /// Actuator Driver Manual V1.0.8, section 5.3).
    pub const AK10_9: MitRanges = ak(50.0, 65.0);
    /// CubeMars AK60-6 in MIT mode: ±12.5 rad, ±45 rad/s, ±15 N·m, kp ≤ 500, kd ≤ 5 (AK Series
    /// Actuator Driver Manual V1.0.8, section 5.3).
    pub const AK60_6: MitRanges = ak(45.0, 15.0);
    /// CubeMars AK70-10 in MIT mode: ±12.5 rad, ±50 rad/s, ±25 N·m, kp ≤ 500, kd ≤ 5 (AK Series
    /// Actuator Driver Manual V1.0.8, section 5.3).
    pub const AK70_10: MitRanges = ak(50.0, 25.0);
    /// CubeMars AK80-6 in MIT mode: ±12.5 rad, ±76 rad/s, ±12 N·m, kp ≤ 500, kd ≤ 5 (AK Series
    /// Actuator Driver Manual V1.0.8, section 5.3).
    pub const AK80_6: MitRanges = ak(76.0, 12.0);
    /// CubeMars AK80-9 in MIT mode: ±12.5 rad, ±50 rad/s, ±18 N·m, kp ≤ 500, kd ≤ 5 (AK Series
    /// Actuator Driver Manual V1.0.8, section 5.3).
    pub const AK80_9: MitRanges = ak(50.0, 18.0);
    /// CubeMars AK80-64 in MIT mode: ±12.5 rad, ±8 rad/s, ±144 N·m, kp ≤ 500, kd ≤ 5 (AK Series
    /// Actuator Driver Manual V1.0.8, section 5.3).
    pub const AK80_64: MitRanges = ak(8.0, 144.0);

    /// Every range finite and wider than zero.
    pub fn validate(&self) -> Result<(), MitError> {
        let fields = [
            ("P_MAX", self.position_rad),
            ("V_MAX", self.velocity_rad_s),
            ("T_MAX", self.torque_nm),
            ("KP_MAX", self.kp_max_nm_per_rad),
            ("KD_MAX", self.kd_max_nm_s_per_rad),
        ];
        match fields.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            Some(&(field, value)) => Err(MitError::Range { field, value }),
            None => Ok(()),
        }
    }
}

/// A MIT actuator model whose ranges are known here: `model = "AK80-9"` in a robot bus file
/// instead of its five ranges.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MitModel {
    /// CubeMars AK10-9.
    Ak10_9,
    /// CubeMars AK60-6.
    Ak60_6,
    /// CubeMars AK70-10.
    Ak70_10,
    /// CubeMars AK80-6.
    Ak80_6,
    /// CubeMars AK80-9.
    Ak80_9,
    /// CubeMars AK80-64.
    Ak80_64,
    /// The mini-cheetah actuator's firmware.
    MiniCheetah,
}

impl MitModel {
    /// Every model, in the order a message lists them.
    pub const ALL: [MitModel; 7] = [
        MitModel::Ak80_9,
        MitModel::Ak10_9,
        MitModel::Ak60_6,
        MitModel::Ak70_10,
        MitModel::Ak80_64,
        MitModel::Ak80_6,
        MitModel::MiniCheetah,
    ];

    /// The model's name in a robot bus file.
    pub const fn name(self) -> &'static str {
        match self {
            MitModel::Ak10_9 => "AK10-9",
            MitModel::Ak60_6 => "AK60-6",
            MitModel::Ak70_10 => "AK70-10",
            MitModel::Ak80_6 => "AK80-6",
            MitModel::Ak80_9 => "AK80-9",
            MitModel::Ak80_64 => "AK80-64",
            MitModel::MiniCheetah => "mini-cheetah",
        }
    }

    /// The model of a name ([`MitModel::name`], exactly).
    pub fn from_name(name: &str) -> Option<MitModel> {
        MitModel::ALL.into_iter().find(|m| m.name() == name)
    }

    /// Its encoding ranges.
    pub const fn ranges(self) -> MitRanges {
        match self {
            MitModel::Ak10_9 => MitRanges::AK10_9,
            MitModel::Ak60_6 => MitRanges::AK60_6,
            MitModel::Ak70_10 => MitRanges::AK70_10,
            MitModel::Ak80_6 => MitRanges::AK80_6,
            MitModel::Ak80_9 => MitRanges::AK80_9,
            MitModel::Ak80_64 => MitRanges::AK80_64,
            MitModel::MiniCheetah => MitRanges::MINI_CHEETAH,
        }
    }
}

/// A field of a MIT frame: its name, its width on the wire and its range.
#[derive(Debug, Clone, Copy)]
struct Field {
    name: &'static str,
    bits: u32,
    min: f32,
    max: f32,
}

impl Field {
    const fn max_int(self) -> u32 {
        (1 << self.bits) - 1
    }

    // The reference's float_to_uint, for a value already checked to be in [min, max].
    fn to_uint(self, x: f32) -> u32 {
        let span = self.max - self.min;
        // In range, the product is in [0, max_int]; `as` saturates anyway.
        (((x - self.min) * self.max_int() as f32) / span) as u32
    }

    // The reference's uint_to_float.
    fn to_float(self, u: u32) -> f32 {
        let span = self.max - self.min;
        u as f32 * span / self.max_int() as f32 + self.min
    }

    fn encode(self, x: f32) -> Result<u32, MitError> {
        if !x.is_finite() {
            return Err(MitError::NonFinite { field: self.name });
        }
        if !(self.min..=self.max).contains(&x) {
            return Err(MitError::OutOfRange {
                field: self.name,
                value: x,
                min: self.min,
                max: self.max,
            });
        }
        Ok(self.to_uint(x))
    }
}

fn fields(r: &MitRanges) -> [Field; 5] {
    [
        Field {
            name: "position",
            bits: 16,
            min: -r.position_rad,
            max: r.position_rad,
        },
        Field {
            name: "velocity",
            bits: 12,
            min: -r.velocity_rad_s,
            max: r.velocity_rad_s,
        },
        Field {
            name: "kp",
            bits: 12,
            min: 0.0,
            max: r.kp_max_nm_per_rad,
        },
        Field {
            name: "kd",
            bits: 12,
            min: 0.0,
            max: r.kd_max_nm_s_per_rad,
        },
        Field {
            name: "torque",
            bits: 12,
            min: -r.torque_nm,
            max: r.torque_nm,
        },
    ]
}

/// Why a MIT frame could not be written or read.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum MitError {
    /// A value to send is NaN or infinite.
    NonFinite {
        /// The field.
        field: &'static str,
    },
    /// A value to send is outside the drive's range for it.
    OutOfRange {
        /// The field.
        field: &'static str,
        /// The value.
        value: f32,
        /// The range's lower end.
        min: f32,
        /// The range's upper end.
        max: f32,
    },
    /// A reply that is not 6 or 8 bytes long.
    Length {
        /// Its length, bytes.
        actual: usize,
    },
    /// A range of [`MitRanges`] that is not finite and positive.
    Range {
        /// The drive firmware's name for it.
        field: &'static str,
        /// Its value.
        value: f32,
    },
}

impl fmt::Display for MitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            MitError::NonFinite { field } => {
                write!(
                    f,
                    "the MIT command's {field} is not finite: nothing was sent"
                )
            }
            MitError::OutOfRange {
                field,
                value,
                min,
                max,
            } => write!(
                f,
                "the MIT command's {field} {value} is outside the drive's range [{min}, {max}]: \
                 lower the target or gain, or set the drive model's range to its firmware's"
            ),
            MitError::Length { actual } => write!(
                f,
                "a MIT reply has 6 or 8 data bytes, this frame {actual}: is another protocol's \
                 node on this identifier?"
            ),
            MitError::Range { field, value } => write!(
                f,
                "the MIT range {field} = {value} must be finite and positive: copy it from the \
                 drive's firmware or datasheet"
            ),
        }
    }
}

impl core::error::Error for MitError {}

/// A command's data length, bytes.
pub const COMMAND_LEN: usize = 8;
/// A reply's data length, bytes (the state only; the bus load is costed at it).
pub const REPLY_LEN: usize = 6;
/// The data length of a reply that carries the drive's status as well, bytes.
pub const REPLY_WITH_STATUS_LEN: usize = 8;

/// The data of a command that enters motor mode (the drive starts servoing).
pub const ENTER_MOTOR_MODE: [u8; 8] = special(0xFC);
/// The data of a command that exits motor mode (the drive's torque goes off).
pub const EXIT_MOTOR_MODE: [u8; 8] = special(0xFD);
/// The data of a command that makes the present position the zero.
pub const SET_ZERO: [u8; 8] = special(0xFE);

const fn special(last: u8) -> [u8; 8] {
    [0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, last]
}

/// One cycle's command to a MIT drive: the terms of the PD law it runs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MitCommand {
    /// p_des, rad.
    pub position_rad: f32,
    /// v_des, rad/s.
    pub velocity_rad_s: f32,
    /// kp, N·m/rad.
    pub kp_nm_per_rad: f32,
    /// kd, N·m·s/rad.
    pub kd_nm_s_per_rad: f32,
    /// τ_ff, N·m.
    pub torque_nm: f32,
}

impl MitCommand {
    /// The 8 data bytes, or the first field that cannot be sent.
    pub fn emit(&self, ranges: &MitRanges) -> Result<[u8; 8], MitError> {
        let [p, v, kp, kd, t] = fields(ranges);
        Ok(pack_command([
            p.encode(self.position_rad)?,
            v.encode(self.velocity_rad_s)?,
            kp.encode(self.kp_nm_per_rad)?,
            kd.encode(self.kd_nm_s_per_rad)?,
            t.encode(self.torque_nm)?,
        ]))
    }

    /// The command that 8 data bytes stand for (a drive's reading of them; the special
    /// commands read as a command too, and are told apart by their bytes).
    pub fn parse(data: &[u8; 8], ranges: &MitRanges) -> MitCommand {
        let [p, v, kp, kd, t] = fields(ranges);
        let [pu, vu, kpu, kdu, tu] = unpack_command(data);
        MitCommand {
            position_rad: p.to_float(pu),
            velocity_rad_s: v.to_float(vu),
            kp_nm_per_rad: kp.to_float(kpu),
            kd_nm_s_per_rad: kd.to_float(kdu),
            torque_nm: t.to_float(tu),
        }
    }
}

// The five unsigned fields (16, 12, 12, 12, 12 bits) into 8 bytes, big-endian.
fn pack_command([p, v, kp, kd, t]: [u32; 5]) -> [u8; 8] {
    [
        (p >> 8) as u8,
        p as u8,
        (v >> 4) as u8,
        (((v & 0xF) << 4) | (kp >> 8)) as u8,
        kp as u8,
        (kd >> 4) as u8,
        (((kd & 0xF) << 4) | (t >> 8)) as u8,
        t as u8,
    ]
}

fn unpack_command(d: &[u8; 8]) -> [u32; 5] {
    let b = d.map(u32::from);
    [
        (b[0] << 8) | b[1],
        (b[2] << 4) | (b[3] >> 4),
        ((b[3] & 0xF) << 8) | b[4],
        (b[5] << 4) | (b[6] >> 4),
        ((b[6] & 0xF) << 8) | b[7],
    ]
}

/// What an 8-byte reply adds to the state: the drive's temperature and error code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MitStatus {
    /// The motor's temperature, °C (byte 6, read as a signed byte).
    pub temperature_c: i8,
    /// The drive's error code (byte 7): 0 none, any other a fault of the drive's.
    pub error_code: u8,
}

impl MitStatus {
    /// Whether the drive reports a fault.
    pub const fn is_fault(&self) -> bool {
        self.error_code != 0
    }
}

/// A MIT drive's answer: its id and its state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MitReply {
    /// The drive's id, as it sends it in the first byte.
    pub drive_id: u8,
    /// Position, rad.
    pub position_rad: f32,
    /// Velocity, rad/s.
    pub velocity_rad_s: f32,
    /// Torque (the drive's current times its torque constant), N·m.
    pub torque_nm: f32,
    /// The temperature and error code of an 8-byte reply; `None` for a 6-byte one.
    pub status: Option<MitStatus>,
}

impl MitReply {
    /// Reads a reply of 6 bytes, or of 8 with the drive's status; any 6 or 8 bytes are one
    /// (every field's whole range is valid). Other lengths are refused.
    pub fn parse(data: &[u8], ranges: &MitRanges) -> Result<MitReply, MitError> {
        let (state, status) = match *data {
            [id, p0, p1, v0, vt, t1] => ([id, p0, p1, v0, vt, t1], None),
            [id, p0, p1, v0, vt, t1, temperature, error_code] => (
                [id, p0, p1, v0, vt, t1],
                Some(MitStatus {
                    temperature_c: temperature as i8,
                    error_code,
                }),
            ),
            _ => return Err(MitError::Length { actual: data.len() }),
        };
        let [id, p0, p1, v0, vt, t1] = state;
        let [p, v, _, _, t] = fields(ranges);
        let (p0, p1, v0, vt, t1) = (
            u32::from(p0),
            u32::from(p1),
            u32::from(v0),
            u32::from(vt),
            u32::from(t1),
        );
        Ok(MitReply {
            drive_id: id,
            position_rad: p.to_float((p0 << 8) | p1),
            velocity_rad_s: v.to_float((v0 << 4) | (vt >> 4)),
            torque_nm: t.to_float(((vt & 0xF) << 8) | t1),
            status,
        })
    }

    /// The 6 data bytes a drive sends for this state (the simulator's drive): each value
    /// clamped into the drive's range, as a drive's firmware does, then encoded as a command's
    /// fields are. NaN is sent as the range's lower end. The status, if any, is not sent.
    pub fn emit(&self, ranges: &MitRanges) -> [u8; 6] {
        let [p, v, _, _, t] = fields(ranges);
        let clamp = |f: Field, x: f32| {
            let x = if x.is_nan() {
                f.min
            } else {
                x.clamp(f.min, f.max)
            };
            f.to_uint(x)
        };
        let (pu, vu, tu) = (
            clamp(p, self.position_rad),
            clamp(v, self.velocity_rad_s),
            clamp(t, self.torque_nm),
        );
        [
            self.drive_id,
            (pu >> 8) as u8,
            pu as u8,
            (vu >> 4) as u8,
            (((vu & 0xF) << 4) | (tu >> 8)) as u8,
            tu as u8,
        ]
    }

    /// The 8 data bytes of a drive that sends its status: [`MitReply::emit`]'s 6, then the
    /// temperature and the error code (no status given: 0 °C, no error).
    pub fn emit_with_status(&self, ranges: &MitRanges) -> [u8; 8] {
        let [a, b, c, d, e, f] = self.emit(ranges);
        let s = self.status.unwrap_or_default();
        [a, b, c, d, e, f, s.temperature_c as u8, s.error_code]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const R: MitRanges = MitRanges::MINI_CHEETAH;

    #[test]
    fn the_fields_sit_where_the_reference_firmware_puts_them() {
        // Distinct nibbles in every field: p 0xABCD, v 0x123, kp 0x456, kd 0x789, t 0xABC.
        let data = pack_command([0xABCD, 0x123, 0x456, 0x789, 0xABC]);
        assert_eq!(data, [0xAB, 0xCD, 0x12, 0x34, 0x56, 0x78, 0x9A, 0xBC]);
        assert_eq!(unpack_command(&data), [0xABCD, 0x123, 0x456, 0x789, 0xABC]);
    }

    #[test]
    fn the_zero_command_is_the_middle_of_each_range_and_zero_gains() {
        // p = v = kp = kd = τ = 0 with the mini-cheetah ranges, by hand from the reference's
        // formula: ⌊12.5·65535/25⌋ = 32767, ⌊65·4095/130⌋ = ⌊18·4095/36⌋ = 2047, the gains 0.
        let data = MitCommand::default().emit(&R).unwrap();
        assert_eq!(data, [0x7F, 0xFF, 0x7F, 0xF0, 0x00, 0x00, 0x07, 0xFF]);
    }

    #[test]
    fn the_special_commands_are_seven_ff_and_a_code() {
        assert_eq!(
            ENTER_MOTOR_MODE,
            [0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFC]
        );
        assert_eq!(EXIT_MOTOR_MODE[7], 0xFD);
        assert_eq!(SET_ZERO[7], 0xFE);
    }

    #[test]
    fn a_reply_reads_as_the_reference_reads_it() {
        // The reference's uint_to_float in f64, independently: id 1, p 0x8000, v 0x800, t 0x7FF.
        let reply = MitReply::parse(&[0x01, 0x80, 0x00, 0x80, 0x07, 0xFF], &R).unwrap();
        let back =
            |u: f64, bits: u32, max: f64| u * 2.0 * max / f64::from((1u32 << bits) - 1) - max;
        assert_eq!(reply.drive_id, 1);
        assert!((f64::from(reply.position_rad) - back(32768.0, 16, 12.5)).abs() < 1e-5);
        assert!((f64::from(reply.velocity_rad_s) - back(2048.0, 12, 65.0)).abs() < 1e-4);
        assert!((f64::from(reply.torque_nm) - back(2047.0, 12, 18.0)).abs() < 1e-4);
        assert_eq!(reply.status, None);
        for len in [0, 5, 7, 9] {
            assert_eq!(
                MitReply::parse(&[0; 9][..len], &R),
                Err(MitError::Length { actual: len })
            );
        }
    }

    #[test]
    fn an_eight_byte_reply_reads_its_state_as_six_bytes_do_then_temperature_and_error_code() {
        // AK10-9's ranges (±12.5 rad, ±50 rad/s, ±65 N·m). By hand: p 0x4000 = 16384 →
        // 16384·25/65535 − 12.5 = −6.249905…; v 0xC00 = 3072 → 3072·100/4095 − 50 = 25.018315…;
        // t 0x3FF = 1023 → 1023·130/4095 − 65 = −32.523809…; byte 6 0x28 = 40 °C, byte 7 0.
        let r = MitRanges::AK10_9;
        let six = [0x07, 0x40, 0x00, 0xC0, 0x03, 0xFF];
        let eight = [0x07, 0x40, 0x00, 0xC0, 0x03, 0xFF, 0x28, 0x00];
        let long = MitReply::parse(&eight, &r).unwrap();
        assert_eq!(long.drive_id, 7);
        assert!((f64::from(long.position_rad) - -6.249_905).abs() < 2e-5);
        assert!((f64::from(long.velocity_rad_s) - 25.018_315).abs() < 2e-4);
        assert!((f64::from(long.torque_nm) - -32.523_809).abs() < 2e-4);
        assert_eq!(
            long.status,
            Some(MitStatus {
                temperature_c: 40,
                error_code: 0
            })
        );
        assert!(!long.status.unwrap().is_fault());
        let short = MitReply::parse(&six, &r).unwrap();
        assert_eq!(
            (short.position_rad, short.velocity_rad_s, short.torque_nm),
            (long.position_rad, long.velocity_rad_s, long.torque_nm)
        );
        // A signed temperature byte (0xE2 = −30 °C) and an error code.
        let fault = MitReply::parse(&[0x07, 0x40, 0x00, 0xC0, 0x03, 0xFF, 0xE2, 0x03], &r)
            .unwrap()
            .status
            .unwrap();
        assert_eq!((fault.temperature_c, fault.error_code), (-30, 3));
        assert!(fault.is_fault());
        // Written back: the same bytes.
        assert_eq!(long.emit(&r), six);
        assert_eq!(long.emit_with_status(&r), eight);
    }

    #[test]
    fn the_model_table_is_the_manuals() {
        // AK Series Actuator Driver Manual V1.0.8, section 5.3, typed from its table: (name,
        // speed ±rad/s, torque ±N·m); position ±12.5 rad, Kp 0–500, Kd 0–5 for every module.
        let manual = [
            ("AK10-9", 50.0, 65.0),
            ("AK60-6", 45.0, 15.0),
            ("AK70-10", 50.0, 25.0),
            ("AK80-6", 76.0, 12.0),
            ("AK80-9", 50.0, 18.0),
            ("AK80-64", 8.0, 144.0),
            // Ben Katz's mini-cheetah motor controller firmware.
            ("mini-cheetah", 65.0, 18.0),
        ];
        for (name, v, t) in manual {
            let model = MitModel::from_name(name).unwrap();
            assert_eq!(model.name(), name);
            assert_eq!(
                model.ranges(),
                MitRanges {
                    position_rad: 12.5,
                    velocity_rad_s: v,
                    torque_nm: t,
                    kp_max_nm_per_rad: 500.0,
                    kd_max_nm_s_per_rad: 5.0,
                },
                "{name}"
            );
            assert_eq!(model.ranges().validate(), Ok(()));
        }
        assert_eq!(MitModel::ALL.len(), manual.len());
        assert_eq!(MitModel::from_name("ak80-9"), None);
        assert_eq!(MitModel::from_name("AK80-8"), None);
    }

    #[test]
    fn values_the_drive_cannot_take_are_refused_with_the_field_named() {
        let too_far = MitCommand {
            position_rad: 13.0,
            ..MitCommand::default()
        };
        assert!(matches!(
            too_far.emit(&R),
            Err(MitError::OutOfRange {
                field: "position",
                ..
            })
        ));
        let negative_gain = MitCommand {
            kd_nm_s_per_rad: -0.1,
            ..MitCommand::default()
        };
        assert!(matches!(
            negative_gain.emit(&R),
            Err(MitError::OutOfRange { field: "kd", .. })
        ));
        let nan = MitCommand {
            torque_nm: f32::NAN,
            ..MitCommand::default()
        };
        assert_eq!(nan.emit(&R), Err(MitError::NonFinite { field: "torque" }));
        let bad = MitRanges {
            torque_nm: 0.0,
            ..R
        };
        assert_eq!(
            bad.validate(),
            Err(MitError::Range {
                field: "T_MAX",
                value: 0.0
            })
        );
        assert_eq!(R.validate(), Ok(()));
    }

    proptest! {
        #[test]
        fn a_command_reads_back_within_one_step_of_what_was_sent(
            p in -12.5f32..=12.5, v in -65.0f32..=65.0, kp in 0.0f32..=500.0,
            kd in 0.0f32..=5.0, t in -18.0f32..=18.0,
        ) {
            let sent = MitCommand { position_rad: p, velocity_rad_s: v, kp_nm_per_rad: kp, kd_nm_s_per_rad: kd, torque_nm: t };
            let got = MitCommand::parse(&sent.emit(&R).unwrap(), &R);
            // Truncation: the value read is at most one step below; f32 rounding on both ways
            // can put it a few ulps above.
            for (x, y, f) in [
                (p, got.position_rad, fields(&R)[0]), (v, got.velocity_rad_s, fields(&R)[1]),
                (kp, got.kp_nm_per_rad, fields(&R)[2]), (kd, got.kd_nm_s_per_rad, fields(&R)[3]),
                (t, got.torque_nm, fields(&R)[4]),
            ] {
                let step = (f.max - f.min) / f.max_int() as f32;
                prop_assert!(y - x <= 0.01 * step && x - y <= 1.01 * step, "{} {} → {}", f.name, x, y);
            }
        }

        #[test]
        fn a_reply_a_drive_sends_reads_back_within_one_step(
            id in any::<u8>(), p in -12.5f32..=12.5, v in -65.0f32..=65.0, t in -18.0f32..=18.0,
        ) {
            let sent = MitReply { drive_id: id, position_rad: p, velocity_rad_s: v, torque_nm: t, status: None };
            let got = MitReply::parse(&sent.emit(&R), &R).unwrap();
            prop_assert_eq!(got.drive_id, id);
            prop_assert!((got.position_rad - p).abs() <= 25.0 / 65535.0 * 1.001);
            prop_assert!((got.velocity_rad_s - v).abs() <= 130.0 / 4095.0 * 1.001);
            prop_assert!((got.torque_nm - t).abs() <= 36.0 / 4095.0 * 1.001);
        }

        #[test]
        fn any_bytes_read_as_a_reply_or_a_length_error_without_a_panic(
            data in proptest::collection::vec(any::<u8>(), 0..=9),
        ) {
            let r = MitReply::parse(&data, &R);
            prop_assert_eq!(r.is_ok(), data.len() == 6 || data.len() == 8);
            prop_assert_eq!(r.is_ok_and(|r| r.status.is_some()), data.len() == 8);
            if let Ok(reply) = r {
                prop_assert!(reply.position_rad.abs() <= 12.5 + 1e-5);
                prop_assert!(reply.velocity_rad_s.abs() <= 65.0 + 1e-4);
                prop_assert!(reply.torque_nm.abs() <= 18.0 + 1e-4);
            }
        }
    }
}
