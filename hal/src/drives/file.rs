//! `robot-bus.toml`: a robot's bus description as a user writes it (feature `toml`).
//!
//! ```toml
//! robot = "five-link"          # or "three-link"
//! foot_switches = "boom"       # "drives": in the Footfall drives' feedback (the default)
//!
//! [[bus]]                      # one, or two (one per leg); numbered from 0
//! interface = "can0"
//! bitrate = 1000000
//!
//! [boom]
//! bus = 0
//!
//! [joints.hip_l]
//! kind = "odrive"              # "footfall", "odrive" or "mit"
//! node_id = 2                  # ODrive: axis.config.can.node_id
//! bus = 0
//! sign = 1                     # -1 if the motor turns against the joint's positive direction
//! zero_offset_rad = 0.0        # the joint's angle when the motor reads zero
//! gear_ratio = 1.0             # motor turns per joint turn
//! torque_limit_nm = 5.0        # at the joint
//! velocity_limit_rad_s = 30.0  # at the joint
//! # servo = "controller"       # where eq. (8) runs: "controller" (torque over the bus), or
//! #                            # "drive" (MIT only: θ_d, k, b over the bus)
//!
//! [joints.knee_l]
//! kind = "mit"
//! drive_id = 3                 # its CAN id
//! reply_id = 0x0F3             # its CAN master id: never 0 (Footfall's e-stop)
//! model = "AK80-9"             # its encoding ranges: "AK80-9", "AK10-9", "AK60-6", "AK70-10",
//!                              # "AK80-64", "AK80-6" or "mini-cheetah"; for other firmware,
//!                              # instead of model, its own:
//! # mit_ranges = { p_max_rad = 12.5, v_max_rad_s = 50.0, t_max_nm = 18.0, kp_max = 500.0, kd_max = 5.0 }
//! ```
//!
//! A MIT joint names its `model` or gives its `mit_ranges`, exactly one of the two: the ranges
//! are the drive firmware's, and a reply read with another model's is read wrong (an AK10-9's
//! ±65 N·m read as ±18 N·m is 3.6 times too small).
//!
//! Every joint of the robot must be described, and nothing else: an unknown key is an error
//! that names it. A joint of kind `footfall` takes no address and no unit map. The parsed file
//! is checked with [`RobotBus::validate`].

use std::fmt;
use std::string::{String, ToString};
use std::vec::Vec;

use serde::Deserialize;

use super::description::{
    DescriptionError, Drive, FootSwitches, JointDrive, MAX_BUSES, RobotBus, joint_key,
};
use super::mit::{MitModel, MitRanges};
use crate::protocol::schedule::BIT_RATE_BPS;
use crate::types::{Joint, Topology};

/// One CAN interface of the robot.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BusFile {
    /// The SocketCAN interface (`can0`, `vcan0`); on a board, its peripheral (`can1`, `can2`).
    pub interface: String,
    /// Bit/s; the protocol's 1 Mbit/s.
    #[serde(default = "default_bitrate")]
    pub bitrate: u32,
}

fn default_bitrate() -> u32 {
    BIT_RATE_BPS
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct BoomFile {
    #[serde(default)]
    bus: u8,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "lowercase")]
enum KindFile {
    Footfall,
    #[serde(rename = "odrive")]
    ODrive,
    Mit,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
struct RangesFile {
    p_max_rad: f32,
    v_max_rad_s: f32,
    t_max_nm: f32,
    kp_max: f32,
    kd_max: f32,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct JointFile {
    kind: KindFile,
    #[serde(default)]
    bus: u8,
    node_id: Option<u8>,
    drive_id: Option<u16>,
    reply_id: Option<u16>,
    model: Option<String>,
    mit_ranges: Option<RangesFile>,
    sign: Option<f32>,
    zero_offset_rad: Option<f32>,
    gear_ratio: Option<f32>,
    torque_constant_nm_per_a: Option<f32>,
    torque_limit_nm: Option<f32>,
    velocity_limit_rad_s: Option<f32>,
    servo: Option<ServoFile>,
}

#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
enum ServoFile {
    Controller,
    Drive,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct JointsFile {
    hip_l: Option<JointFile>,
    knee_l: Option<JointFile>,
    hip_r: Option<JointFile>,
    knee_r: Option<JointFile>,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "lowercase")]
enum SwitchesFile {
    Drives,
    Boom,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotBusFile {
    robot: String,
    #[serde(default)]
    foot_switches: Option<SwitchesFile>,
    bus: Vec<BusFile>,
    #[serde(default)]
    boom: Option<BoomFile>,
    joints: JointsFile,
}

/// A parsed and checked `robot-bus.toml`: the description and the interfaces' names.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotBusDescription {
    /// What the bus client runs with.
    pub robot: RobotBus,
    /// Bus `i`'s interface and bitrate.
    pub buses: Vec<BusFile>,
}

impl RobotBusDescription {
    /// Footfall's own robot on one interface.
    pub fn builtin(topology: Topology, interface: &str) -> Self {
        RobotBusDescription {
            robot: RobotBus::builtin(topology),
            buses: std::vec![BusFile {
                interface: interface.to_string(),
                bitrate: BIT_RATE_BPS,
            }],
        }
    }

    /// Parses and checks a file's text.
    pub fn from_toml_str(text: &str) -> Result<Self, FileError> {
        let file: RobotBusFile =
            toml::from_str(text).map_err(|e| FileError::Toml(e.to_string()))?;
        let topology = match file.robot.as_str() {
            "five-link" => Topology::HipsAndKnees,
            "three-link" => Topology::HipsOnly,
            other => {
                return Err(FileError::Invalid(std::format!(
                    "robot = {other:?}: expected \"five-link\" or \"three-link\""
                )));
            }
        };
        if file.bus.is_empty() || file.bus.len() > MAX_BUSES {
            return Err(FileError::Description(DescriptionError::Buses {
                count: u8::try_from(file.bus.len()).unwrap_or(u8::MAX),
            }));
        }
        for (i, b) in file.bus.iter().enumerate() {
            if b.bitrate != BIT_RATE_BPS {
                return Err(FileError::Invalid(std::format!(
                    "bus[{i}].bitrate = {}: the controller's 1 kHz cycle is budgeted at \
                     {BIT_RATE_BPS} bit/s (docs/protocol.md); set the interface and the drives \
                     to 1 Mbit/s",
                    b.bitrate
                )));
            }
            if b.interface.is_empty() {
                return Err(FileError::Invalid(std::format!(
                    "bus[{i}].interface is empty: name the SocketCAN interface (can0)"
                )));
            }
        }
        let mut joints = [JointDrive::FOOTFALL; 4];
        let given = [
            (Joint::HipL, &file.joints.hip_l),
            (Joint::KneeL, &file.joints.knee_l),
            (Joint::HipR, &file.joints.hip_r),
            (Joint::KneeR, &file.joints.knee_r),
        ];
        for (joint, entry) in given {
            match (topology.has(joint), entry) {
                (true, Some(j)) => joints[joint.index()] = joint_drive(joint, j)?,
                (true, None) => {
                    return Err(FileError::Invalid(std::format!(
                        "[joints.{}] is missing: describe every joint of the {} robot",
                        joint_key(joint),
                        file.robot
                    )));
                }
                (false, Some(_)) => {
                    return Err(FileError::Invalid(std::format!(
                        "[joints.{}]: the {} robot has no such joint; remove the table",
                        joint_key(joint),
                        file.robot
                    )));
                }
                (false, None) => {}
            }
        }
        let robot = RobotBus {
            topology,
            buses: file.bus.len() as u8,
            joints,
            boom_bus: file.boom.map_or(0, |b| b.bus),
            foot_switches: match file.foot_switches {
                None | Some(SwitchesFile::Drives) => FootSwitches::Drives,
                Some(SwitchesFile::Boom) => FootSwitches::Boom,
            },
        };
        robot.validate().map_err(FileError::Description)?;
        Ok(RobotBusDescription {
            robot,
            buses: file.bus,
        })
    }

    /// Reads and checks a file.
    pub fn read(path: &std::path::Path) -> Result<Self, FileError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| FileError::Io(std::format!("{}: {e}", path.display())))?;
        Self::from_toml_str(&text)
    }
}

fn joint_drive(joint: Joint, j: &JointFile) -> Result<JointDrive, FileError> {
    let key = joint_key(joint);
    let needs = |field: &str, what: &str| {
        FileError::Invalid(std::format!(
            "[joints.{key}] kind = {:?} needs {field} ({what})",
            j.kind
        ))
    };
    let refuse = |field: &str| {
        FileError::Invalid(std::format!(
            "[joints.{key}].{field}: a joint of kind {:?} has no {field}; remove it",
            j.kind
        ))
    };
    let drive = match j.kind {
        KindFile::Footfall => {
            let extra = [
                ("node_id", j.node_id.is_some()),
                ("drive_id", j.drive_id.is_some()),
                ("reply_id", j.reply_id.is_some()),
                ("model", j.model.is_some()),
                ("mit_ranges", j.mit_ranges.is_some()),
            ];
            if let Some((field, _)) = extra.iter().find(|(_, given)| *given) {
                return Err(refuse(field));
            }
            Drive::Footfall
        }
        KindFile::ODrive => {
            if j.drive_id.is_some() {
                return Err(refuse("drive_id"));
            }
            if j.reply_id.is_some() {
                return Err(refuse("reply_id"));
            }
            if j.model.is_some() {
                return Err(refuse("model"));
            }
            if j.mit_ranges.is_some() {
                return Err(refuse("mit_ranges"));
            }
            Drive::ODrive {
                node_id: j
                    .node_id
                    .ok_or_else(|| needs("node_id", "the axis's axis.config.can.node_id"))?,
            }
        }
        KindFile::Mit => {
            if j.node_id.is_some() {
                return Err(refuse("node_id"));
            }
            Drive::Mit {
                drive_id: j
                    .drive_id
                    .ok_or_else(|| needs("drive_id", "the actuator's CAN id"))?,
                reply_id: j
                    .reply_id
                    .ok_or_else(|| needs("reply_id", "the actuator's CAN master id, not 0"))?,
                ranges: mit_ranges(key, j)?,
            }
        }
    };
    let d = JointDrive::FOOTFALL;
    Ok(JointDrive {
        drive,
        bus: j.bus,
        sign: j.sign.unwrap_or(d.sign),
        zero_offset_rad: j.zero_offset_rad.unwrap_or(d.zero_offset_rad),
        gear_ratio: j.gear_ratio.unwrap_or(d.gear_ratio),
        torque_constant_nm_per_a: j.torque_constant_nm_per_a,
        torque_limit_nm: j.torque_limit_nm.unwrap_or(d.torque_limit_nm),
        velocity_limit_rad_s: j.velocity_limit_rad_s.unwrap_or(d.velocity_limit_rad_s),
        servo_in_drive: j.servo == Some(ServoFile::Drive),
    })
}

// The models a message lists: "AK80-9", "AK10-9", … .
fn model_list() -> String {
    let names: Vec<String> = MitModel::ALL
        .iter()
        .map(|m| std::format!("{:?}", m.name()))
        .collect();
    names.join(", ")
}

// A MIT joint's ranges: its model's, or its own; exactly one of the two.
fn mit_ranges(key: &str, j: &JointFile) -> Result<MitRanges, FileError> {
    let own = "mit_ranges = { p_max_rad, v_max_rad_s, t_max_nm, kp_max, kd_max }";
    match (&j.model, j.mit_ranges) {
        (Some(name), None) => MitModel::from_name(name)
            .map(MitModel::ranges)
            .ok_or_else(|| {
                FileError::Invalid(std::format!(
                    "[joints.{key}].model = {name:?}: not a model known here; give one of {} \
                 (as written), or, for another firmware, its own ranges instead: {own}",
                    model_list()
                ))
            }),
        (None, Some(r)) => Ok(MitRanges {
            position_rad: r.p_max_rad,
            velocity_rad_s: r.v_max_rad_s,
            torque_nm: r.t_max_nm,
            kp_max_nm_per_rad: r.kp_max,
            kd_max_nm_s_per_rad: r.kd_max,
        }),
        (None, None) => Err(FileError::Invalid(std::format!(
            "[joints.{key}] kind = \"mit\" needs the drive's encoding ranges: add model = one \
             of {} (the actuator's model, as its firmware is), or, for another firmware, {own} \
             from its source or datasheet",
            model_list()
        ))),
        (Some(name), Some(_)) => Err(FileError::Invalid(std::format!(
            "[joints.{key}]: model = {name:?} and mit_ranges are both given: keep one, model for \
             one of {}, or mit_ranges for another firmware",
            model_list()
        ))),
    }
}

/// Why a `robot-bus.toml` was refused.
#[derive(Debug, Clone, PartialEq)]
pub enum FileError {
    /// It could not be read.
    Io(String),
    /// Not TOML, or a key that is not known, or a value of the wrong type (toml's message, with
    /// the line).
    Toml(String),
    /// A value that cannot be right.
    Invalid(String),
    /// The description does not hold together.
    Description(DescriptionError),
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("robot bus description: ")?;
        match self {
            FileError::Io(e) | FileError::Toml(e) | FileError::Invalid(e) => f.write_str(e),
            FileError::Description(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for FileError {}

/// `r` as a Rust expression of its own types (`RobotBus { … }`, every path from
/// `::footfall_hal`), every `f32` by its bits (`f32::from_bits(0x…)`), so that a board's build
/// script can embed the very description the Linux runner reads.
pub fn rust_literal(r: &RobotBus) -> String {
    use fmt::Write as _;
    use std::format;
    let f = |x: f32| format!("f32::from_bits({:#010x})", x.to_bits());
    // Every path whole: the file that includes it needs no imports.
    let d = "::footfall_hal::drives::description::";
    let mut s = String::new();
    let topology = match r.topology {
        Topology::HipsAndKnees => "HipsAndKnees",
        Topology::HipsOnly => "HipsOnly",
    };
    let switches = match r.foot_switches {
        FootSwitches::Drives => "Drives",
        FootSwitches::Boom => "Boom",
    };
    let _ = write!(
        s,
        "{d}RobotBus {{ topology: ::footfall_hal::types::Topology::{topology}, buses: {}, \
         boom_bus: {}, foot_switches: {d}FootSwitches::{switches}, joints: [",
        r.buses, r.boom_bus
    );
    for j in &r.joints {
        let JointDrive {
            drive,
            bus,
            sign,
            zero_offset_rad,
            gear_ratio,
            torque_constant_nm_per_a,
            torque_limit_nm,
            velocity_limit_rad_s,
            servo_in_drive,
        } = *j;
        let drive = match drive {
            Drive::Footfall => format!("{d}Drive::Footfall"),
            Drive::ODrive { node_id } => format!("{d}Drive::ODrive {{ node_id: {node_id} }}"),
            Drive::Mit {
                drive_id,
                reply_id,
                ranges,
            } => format!(
                "{d}Drive::Mit {{ drive_id: {drive_id}, reply_id: {reply_id}, ranges: \
                 ::footfall_hal::drives::mit::MitRanges {{ \
                 position_rad: {}, velocity_rad_s: {}, torque_nm: {}, kp_max_nm_per_rad: {}, \
                 kd_max_nm_s_per_rad: {} }} }}",
                f(ranges.position_rad),
                f(ranges.velocity_rad_s),
                f(ranges.torque_nm),
                f(ranges.kp_max_nm_per_rad),
                f(ranges.kd_max_nm_s_per_rad)
            ),
        };
        let kt = match torque_constant_nm_per_a {
            None => "None".to_string(),
            Some(kt) => format!("Some({})", f(kt)),
        };
        let _ = write!(
            s,
            "{d}JointDrive {{ drive: {drive}, bus: {bus}, sign: {}, \
             zero_offset_rad: {}, gear_ratio: {}, torque_constant_nm_per_a: {kt}, torque_limit_nm: {}, \
             velocity_limit_rad_s: {}, servo_in_drive: {servo_in_drive} }}, ",
            f(sign),
            f(zero_offset_rad),
            f(gear_ratio),
            f(torque_limit_nm),
            f(velocity_limit_rad_s)
        );
    }
    s.push_str("] }");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const ODRIVE: &str = r#"
robot = "five-link"
foot_switches = "boom"
[[bus]]
interface = "vcan0"
[joints.hip_l]
kind = "odrive"
node_id = 2
[joints.knee_l]
kind = "odrive"
node_id = 3
sign = -1
gear_ratio = 6.0
[joints.hip_r]
kind = "mit"
drive_id = 4
reply_id = 0x0F0
model = "AK10-9"
[joints.knee_r]
kind = "mit"
drive_id = 5
reply_id = 0x0F0
mit_ranges = { p_max_rad = 12.5, v_max_rad_s = 65.0, t_max_nm = 18.0, kp_max = 500.0, kd_max = 5.0 }
"#;

    #[test]
    fn a_mixed_robot_reads_with_defaults_and_shared_mit_reply_ids() {
        let d = RobotBusDescription::from_toml_str(ODRIVE).unwrap();
        assert_eq!(d.buses[0].bitrate, 1_000_000);
        assert_eq!(d.robot.foot_switches, FootSwitches::Boom);
        let knee = d.robot.joint(Joint::KneeL);
        assert_eq!(knee.drive, Drive::ODrive { node_id: 3 });
        assert_eq!(
            (knee.sign, knee.gear_ratio, knee.torque_limit_nm),
            (-1.0, 6.0, 5.0)
        );
        assert!(matches!(
            d.robot.joint(Joint::KneeR).drive,
            Drive::Mit { drive_id: 5, reply_id: 0x0F0, ranges } if ranges == MitRanges::MINI_CHEETAH
        ));
        // The AK10-9's ±65 N·m and ±50 rad/s (the manual's table), by its name.
        let Drive::Mit { ranges, .. } = d.robot.joint(Joint::HipR).drive else {
            panic!("hip_r is a MIT joint");
        };
        assert_eq!((ranges.torque_nm, ranges.velocity_rad_s), (65.0, 50.0));
    }

    #[test]
    fn the_rust_literal_holds_every_value_bit_for_bit_in_field_order() {
        let d = RobotBusDescription::from_toml_str(ODRIVE).unwrap();
        let literal = rust_literal(&d.robot);
        // The f32s as the literal spells them, in order, against the fields read another way.
        let spelled: Vec<f32> = literal
            .split("f32::from_bits(")
            .skip(1)
            .map(|rest| {
                let hex = rest.split(')').next().unwrap().trim_start_matches("0x");
                f32::from_bits(u32::from_str_radix(hex, 16).unwrap())
            })
            .collect();
        let mut expected = Vec::new();
        for j in &d.robot.joints {
            if let Drive::Mit { ranges, .. } = j.drive {
                expected.extend([
                    ranges.position_rad,
                    ranges.velocity_rad_s,
                    ranges.torque_nm,
                    ranges.kp_max_nm_per_rad,
                    ranges.kd_max_nm_s_per_rad,
                ]);
            }
            expected.extend([j.sign, j.zero_offset_rad, j.gear_ratio]);
            expected.extend(j.torque_constant_nm_per_a);
            expected.extend([j.torque_limit_nm, j.velocity_limit_rad_s]);
        }
        assert_eq!(
            spelled.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            expected.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
        for needle in [
            "Topology::HipsAndKnees",
            "FootSwitches::Boom",
            "Drive::ODrive { node_id: 2 }",
            "Drive::ODrive { node_id: 3 }",
            "drive_id: 4, reply_id: 240",
            "drive_id: 5, reply_id: 240",
        ] {
            assert!(literal.contains(needle), "{needle} in {literal}");
        }
        assert_eq!(literal.matches("JointDrive {").count(), 4);
    }

    #[test]
    fn a_mit_joint_names_its_model_or_gives_its_ranges_but_not_neither_or_both() {
        let models = "\"AK80-9\", \"AK10-9\", \"AK60-6\", \"AK70-10\", \"AK80-64\", \"AK80-6\", \
                      \"mini-cheetah\"";
        let ranges_line = "mit_ranges = { p_max_rad = 12.5, v_max_rad_s = 65.0, t_max_nm = 18.0, \
                           kp_max = 500.0, kd_max = 5.0 }\n";
        let neither = ODRIVE.replace("model = \"AK10-9\"\n", "");
        let e = error_of(&neither);
        assert!(
            e.contains("[joints.hip_r] kind = \"mit\" needs")
                && e.contains("add model = ")
                && e.contains(models)
                && e.contains("mit_ranges = {"),
            "{e}"
        );
        let both = ODRIVE.replace(
            "model = \"AK10-9\"\n",
            &std::format!("model = \"AK10-9\"\n{ranges_line}"),
        );
        let e = error_of(&both);
        assert!(
            e.contains("[joints.hip_r]: model = \"AK10-9\" and mit_ranges are both given")
                && e.contains(models),
            "{e}"
        );
        let unknown = ODRIVE.replace("\"AK10-9\"", "\"AK80-8\"");
        let e = error_of(&unknown);
        assert!(
            e.contains("[joints.hip_r].model = \"AK80-8\": not a model") && e.contains(models),
            "{e}"
        );
        // Every model by its name (at 5 rad/s: the AK80-64 turns at most 8); a model on an
        // ODrive joint is refused.
        for name in [
            "AK80-9",
            "AK10-9",
            "AK60-6",
            "AK70-10",
            "AK80-64",
            "AK80-6",
            "mini-cheetah",
        ] {
            let text = ODRIVE.replace(
                "model = \"AK10-9\"\n",
                &std::format!("model = {name:?}\nvelocity_limit_rad_s = 5.0\n"),
            );
            let d = RobotBusDescription::from_toml_str(&text);
            assert!(d.is_ok(), "{name}: {d:?}");
        }
        let odrive_model = ODRIVE.replace("node_id = 2\n", "node_id = 2\nmodel = \"AK80-9\"\n");
        assert!(error_of(&odrive_model).contains("no model; remove it"));
    }

    fn error_of(text: &str) -> String {
        RobotBusDescription::from_toml_str(text)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn every_mistake_is_named_with_its_fix() {
        let cases = [
            (ODRIVE.replace("gear_ratio", "gera_ratio"), "gera_ratio"),
            (ODRIVE.replace("node_id = 3\n", ""), "needs node_id"),
            (
                ODRIVE.replace("reply_id = 0x0F0\nmodel", "reply_id = 0\nmodel"),
                "master id",
            ),
            (
                ODRIVE.replace("node_id = 3", "node_id = 1"),
                "DRIVE_FEEDBACK",
            ),
            (
                ODRIVE.replace("\"boom\"", "\"drives\""),
                "foot_switches = \"boom\"",
            ),
            (ODRIVE.replace("five-link", "six-link"), "three-link"),
            (
                ODRIVE.replace(
                    "interface = \"vcan0\"",
                    "interface = \"vcan0\"\nbitrate = 500000",
                ),
                "1 Mbit/s",
            ),
            (ODRIVE.replace("sign = -1", "sign = 2"), "1 or -1"),
            (
                ODRIVE.replace("[joints.hip_l]\nkind = \"odrive\"\nnode_id = 2\n", ""),
                "[joints.hip_l] is missing",
            ),
            (
                ODRIVE.replace("node_id = 3", "node_id = 3\ndrive_id = 9"),
                "no drive_id",
            ),
            (
                ODRIVE.replace("[[bus]]", "[boom]\nbus = 1\n[[bus]]"),
                "boom: bus = 1",
            ),
            (
                ODRIVE.replace(
                    "gear_ratio = 6.0",
                    "gear_ratio = 6.0\ntorque_constant_nm_per_a = 0.083",
                ),
                "joints.knee_l.torque_constant_nm_per_a: this drive takes torque in N·m",
            ),
            (
                ODRIVE.replace(
                    "drive_id = 5",
                    "drive_id = 5\ntorque_constant_nm_per_a = 0.1",
                ),
                "joints.knee_r.torque_constant_nm_per_a: this drive takes torque in N·m",
            ),
        ];
        for (text, expected) in cases {
            let e = error_of(&text);
            assert!(e.contains(expected), "expected {expected:?} in: {e}");
        }
        assert!(error_of("robot = ").contains("TOML") || !error_of("robot = ").is_empty());
    }

    #[test]
    fn the_three_link_robot_takes_hips_only() {
        let text = r#"
robot = "three-link"
foot_switches = "boom"
[[bus]]
interface = "can0"
[joints.hip_l]
kind = "odrive"
node_id = 2
[joints.hip_r]
kind = "odrive"
node_id = 3
"#;
        let d = RobotBusDescription::from_toml_str(text).unwrap();
        assert_eq!(d.robot.topology, Topology::HipsOnly);
        let with_knee = std::format!("{text}[joints.knee_l]\nkind = \"odrive\"\nnode_id = 4\n");
        assert!(error_of(&with_knee).contains("no such joint"));
    }
}
