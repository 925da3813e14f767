//! The robot description: the paper's Tables I and II as data.
//!
//! A robot is a trunk held upright by the boom and two identical legs, each a thigh and, on the
//! 5-link robot, a shin. Every link is a rigid body described by its mass, its length and its
//! moment of inertia about its own centre of mass; the centre of mass sits at mid-length
//! (docs/architecture.md). The 3-link robot's straight leg is its `thigh` with no `shin`.
//!
//! Generalized coordinates, in this order (the simulator's state and the CSV columns):
//!
//! | index | 5-link   | 3-link  | meaning                                                           |
//! |-------|----------|---------|-------------------------------------------------------------------|
//! | 0     | `x`      | `x`     | hip position, m, forward (world frame, horizontal)                |
//! | 1     | `z`      | `z`     | hip position, m, up (world frame, vertical)                       |
//! | 2     | `hip_l`  | `hip_l` | left thigh from the downward vertical, rad, + = foot behind hip   |
//! | 3     | `knee_l` | `hip_r` | 5-link: left shin relative to thigh, rad, + = flexion             |
//! | 4     | `hip_r`  |         | right thigh, as `hip_l`                                           |
//! | 5     | `knee_r` |         | right shin, as `knee_l`                                           |
//!
//! Angles follow Table III: with the trunk upright, the thigh points along
//! `(-sin hip, -cos hip)` and the shin along `(-sin(hip + knee), -cos(hip + knee))` in world
//! (x, z). The foot is a sphere of radius [`RobotModel::foot_radius_m`] centred on the leg tip.
//!
//! A robot file (TOML) names every field; nothing has a silent default:
//!
//! ```toml
//! name = "five-link"
//! foot_radius_m = 0.01
//! joint_radius_m = 0.01
//! hip_torque_limit_nm = 5.0
//! knee_torque_limit_nm = 5.0
//! trunk = { mass_kg = 2.0, length_m = 0.01, inertia_kg_m2 = 1.0e-4 }
//! [legs]
//! thigh = { mass_kg = 0.64, length_m = 0.2, inertia_kg_m2 = 6.9e-4 }
//! shin = { mass_kg = 0.15, length_m = 0.2, inertia_kg_m2 = 1.4e-4 }
//! ```

use anyhow::Context;
use footfall_hal::types::{Joint, Leg, Topology};
use serde::{Deserialize, Serialize};

/// Coordinate names of the 5-link robot, in state order.
pub const FIVE_LINK_COORDINATES: [&str; 6] = ["x", "z", "hip_l", "knee_l", "hip_r", "knee_r"];
/// Coordinate names of the 3-link robot, in state order.
pub const THREE_LINK_COORDINATES: [&str; 4] = ["x", "z", "hip_l", "hip_r"];

/// Names of the built-in robots, as [`RobotModel::builtin`] accepts them.
pub const BUILTIN_NAMES: [&str; 2] = ["three-link", "five-link"];

/// One rigid link: mass, length, and moment of inertia about its centre of mass (at mid-length).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Link {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Length, m: from the proximal joint to the distal joint (or the leg tip).
    pub length_m: f64,
    /// Moment of inertia about the link's centre of mass, out of the sagittal plane, kg·m².
    pub inertia_kg_m2: f64,
}

impl Link {
    /// Distance from the proximal joint to the centre of mass, m (mid-length, docs/architecture.md).
    pub fn com_distance_m(&self) -> f64 {
        0.5 * self.length_m
    }
}

/// The two identical legs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegModel {
    /// The thigh (hip to knee); on the 3-link robot the whole straight leg.
    pub thigh: Link,
    /// The shin (knee to foot); `None` for a robot without knees (the 3-link robot).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shin: Option<Link>,
}

/// A biped on a boom: the trunk, the legs, the feet and the actuator limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotModel {
    /// A name for logs and plots.
    pub name: String,
    /// The trunk (the boom holds its pitch; it only translates). Its centre of mass sits half its
    /// length above the hip.
    pub trunk: Link,
    /// The legs, both the same.
    pub legs: LegModel,
    /// Radius of each foot sphere, m, centred on the leg tip.
    pub foot_radius_m: f64,
    /// Radius of the contact spheres at the knees and the hip, m: they touch the ground only in a
    /// fall.
    pub joint_radius_m: f64,
    /// Largest torque a hip motor delivers, N·m (either sign).
    pub hip_torque_limit_nm: f64,
    /// Largest torque a knee motor delivers, N·m (either sign); unused without knees.
    pub knee_torque_limit_nm: f64,
}

/// A robot description that cannot be simulated, naming the field and what it may be.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// The TOML text did not parse into a robot description (unknown or missing field, wrong type).
    #[error("robot file: {0}")]
    Parse(String),
    /// A field parsed but its value is outside the physical range.
    #[error("robot field `{field}` = {value}: must be {allowed}")]
    Invalid {
        /// The field, as a TOML path (`legs.thigh.mass_kg`).
        field: &'static str,
        /// The value found.
        value: f64,
        /// The values allowed.
        allowed: &'static str,
    },
    /// No built-in robot of this name.
    #[error("unknown robot `{0}`: allowed values are \"three-link\", \"five-link\"")]
    UnknownBuiltin(String),
}

// Not in the paper: 5 N·m is above the paper's PD gains times any tracking error seen in walking
// (k = 8 N·m/rad on the stance knee × < 0.5 rad), so the limit never binds in normal gait, and is a
// plausible peak for a small geared DC drive.
const DEFAULT_TORQUE_LIMIT_NM: f64 = 5.0;
// docs/architecture.md: feet are small spheres of 1 cm radius.
const DEFAULT_FOOT_RADIUS_M: f64 = 0.01;
// A knee or hip joint housing of about 2 cm diameter: only seen when the robot falls.
const DEFAULT_JOINT_RADIUS_M: f64 = 0.01;

impl RobotModel {
    /// The 3-link robot of Table I: trunk 2.0 kg / 0.01 m / 1e-4 kg·m², straight legs
    /// 0.8 kg / 0.4 m / 0.01 kg·m².
    pub fn three_link() -> Self {
        RobotModel {
            name: "three-link".into(),
            trunk: Link {
                mass_kg: 2.0,
                length_m: 0.01,
                inertia_kg_m2: 1.0e-4,
            },
            legs: LegModel {
                thigh: Link {
                    mass_kg: 0.8,
                    length_m: 0.4,
                    inertia_kg_m2: 0.01,
                },
                shin: None,
            },
            foot_radius_m: DEFAULT_FOOT_RADIUS_M,
            joint_radius_m: DEFAULT_JOINT_RADIUS_M,
            hip_torque_limit_nm: DEFAULT_TORQUE_LIMIT_NM,
            knee_torque_limit_nm: DEFAULT_TORQUE_LIMIT_NM,
        }
    }

    /// The 5-link robot of Table II: trunk 2.0 kg / 0.01 m / 1.0e-4 kg·m², thigh
    /// 0.64 kg / 0.2 m / 6.9e-4 kg·m², shin 0.15 kg / 0.2 m / 1.4e-4 kg·m².
    pub fn five_link() -> Self {
        RobotModel {
            name: "five-link".into(),
            trunk: Link {
                mass_kg: 2.0,
                length_m: 0.01,
                inertia_kg_m2: 1.0e-4,
            },
            legs: LegModel {
                thigh: Link {
                    mass_kg: 0.64,
                    length_m: 0.2,
                    inertia_kg_m2: 6.9e-4,
                },
                shin: Some(Link {
                    mass_kg: 0.15,
                    length_m: 0.2,
                    inertia_kg_m2: 1.4e-4,
                }),
            },
            foot_radius_m: DEFAULT_FOOT_RADIUS_M,
            joint_radius_m: DEFAULT_JOINT_RADIUS_M,
            hip_torque_limit_nm: DEFAULT_TORQUE_LIMIT_NM,
            knee_torque_limit_nm: DEFAULT_TORQUE_LIMIT_NM,
        }
    }

    /// A built-in robot by name: `"three-link"` or `"five-link"` (see [`BUILTIN_NAMES`]).
    pub fn builtin(name: &str) -> Option<Self> {
        match name {
            "three-link" => Some(Self::three_link()),
            "five-link" => Some(Self::five_link()),
            _ => None,
        }
    }

    /// A built-in robot by name, or an error that lists the allowed names.
    pub fn try_builtin(name: &str) -> Result<Self, ModelError> {
        Self::builtin(name).ok_or_else(|| ModelError::UnknownBuiltin(name.into()))
    }

    /// Parses and validates a robot file (the format is in the module documentation).
    pub fn from_toml_str(text: &str) -> Result<Self, ModelError> {
        let model: RobotModel =
            toml::from_str(text).map_err(|e| ModelError::Parse(e.to_string()))?;
        model.validate()?;
        Ok(model)
    }

    /// The model as a robot file that [`RobotModel::from_toml_str`] reads back.
    pub fn to_toml_string(&self) -> String {
        // Serializing plain numbers, strings and tables into TOML cannot fail.
        toml::to_string(self).unwrap_or_default()
    }

    /// Checks that every value is physical: masses, lengths and torque limits positive and finite,
    /// inertias non-negative, the feet smaller than the legs.
    pub fn validate(&self) -> Result<(), ModelError> {
        fn positive(field: &'static str, value: f64) -> Result<(), ModelError> {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(ModelError::Invalid {
                    field,
                    value,
                    allowed: "a finite number > 0",
                })
            }
        }
        fn non_negative(field: &'static str, value: f64) -> Result<(), ModelError> {
            if value.is_finite() && value >= 0.0 {
                Ok(())
            } else {
                Err(ModelError::Invalid {
                    field,
                    value,
                    allowed: "a finite number >= 0",
                })
            }
        }
        positive("trunk.mass_kg", self.trunk.mass_kg)?;
        non_negative("trunk.length_m", self.trunk.length_m)?;
        non_negative("trunk.inertia_kg_m2", self.trunk.inertia_kg_m2)?;
        positive("legs.thigh.mass_kg", self.legs.thigh.mass_kg)?;
        positive("legs.thigh.length_m", self.legs.thigh.length_m)?;
        non_negative("legs.thigh.inertia_kg_m2", self.legs.thigh.inertia_kg_m2)?;
        if let Some(shin) = &self.legs.shin {
            positive("legs.shin.mass_kg", shin.mass_kg)?;
            positive("legs.shin.length_m", shin.length_m)?;
            non_negative("legs.shin.inertia_kg_m2", shin.inertia_kg_m2)?;
        }
        non_negative("foot_radius_m", self.foot_radius_m)?;
        if self.foot_radius_m >= self.leg_length_m() {
            return Err(ModelError::Invalid {
                field: "foot_radius_m",
                value: self.foot_radius_m,
                allowed: "smaller than the leg length",
            });
        }
        non_negative("joint_radius_m", self.joint_radius_m)?;
        positive("hip_torque_limit_nm", self.hip_torque_limit_nm)?;
        positive("knee_torque_limit_nm", self.knee_torque_limit_nm)?;
        Ok(())
    }

    /// Which joints the robot has.
    pub fn topology(&self) -> Topology {
        if self.legs.shin.is_some() {
            Topology::HipsAndKnees
        } else {
            Topology::HipsOnly
        }
    }

    /// Number of generalized coordinates: 6 with knees, 4 without.
    pub fn dof(&self) -> usize {
        self.coordinate_names().len()
    }

    /// Names of the generalized coordinates, in state order (module documentation).
    pub fn coordinate_names(&self) -> &'static [&'static str] {
        match self.topology() {
            Topology::HipsAndKnees => &FIVE_LINK_COORDINATES,
            Topology::HipsOnly => &THREE_LINK_COORDINATES,
        }
    }

    /// Index of `joint`'s coordinate in the state, `None` for a knee of a robot without knees.
    pub fn coordinate_index(&self, joint: Joint) -> Option<usize> {
        match (self.topology(), joint) {
            (Topology::HipsAndKnees, j) => Some(2 + j.index()),
            (Topology::HipsOnly, Joint::HipL) => Some(2),
            (Topology::HipsOnly, Joint::HipR) => Some(3),
            (Topology::HipsOnly, _) => None,
        }
    }

    /// Total mass, kg.
    pub fn total_mass_kg(&self) -> f64 {
        let leg = self.legs.thigh.mass_kg + self.legs.shin.map_or(0.0, |s| s.mass_kg);
        self.trunk.mass_kg + 2.0 * leg
    }

    /// Hip to leg tip (foot sphere centre) with the knee straight, m.
    pub fn leg_length_m(&self) -> f64 {
        self.legs.thigh.length_m + self.legs.shin.map_or(0.0, |s| s.length_m)
    }

    /// The torque limit of every joint, N·m, in [`Joint::ALL`] order, for the controller's
    /// servo ([`footfall_firmware::profile::Profile::with_torque_limits`]): it saturates where
    /// these motors do. A joint the robot lacks gets its kind's limit (it is never driven).
    pub fn torque_limits_nm(&self) -> [f32; 4] {
        Joint::ALL.map(|j| self.torque_limit_nm(j) as f32)
    }

    /// The torque limit of `joint`, N·m.
    pub fn torque_limit_nm(&self, joint: Joint) -> f64 {
        if joint.is_knee() {
            self.knee_torque_limit_nm
        } else {
            self.hip_torque_limit_nm
        }
    }

    /// Joint points in the world (x, z) for drawing: hip, knees, feet (leg tips, the foot sphere
    /// centres). `q` is in state order; `None` if it holds fewer than [`RobotModel::dof`] values.
    pub fn link_points(&self, q: &[f64]) -> Option<Skeleton> {
        if q.len() < self.dof() {
            return None;
        }
        let hip = Point {
            x_m: q[0],
            z_m: q[1],
        };
        let trunk_top = Point {
            x_m: q[0],
            z_m: q[1] + self.trunk.length_m,
        };
        let mut knees = [None; 2];
        let mut feet = [hip; 2];
        for leg in Leg::BOTH {
            let i = leg.index();
            // Coordinate indices were checked by the length test above.
            let hip_angle = q[self.coordinate_index(Joint::hip(leg)).unwrap_or(2)];
            let thigh = self.legs.thigh.length_m;
            let knee = hip.offset(thigh, hip_angle);
            feet[i] = match (self.legs.shin, self.coordinate_index(Joint::knee(leg))) {
                (Some(shin), Some(k)) => {
                    knees[i] = Some(knee);
                    knee.offset(shin.length_m, hip_angle + q[k])
                }
                _ => knee,
            };
        }
        Some(Skeleton {
            hip,
            trunk_top,
            knees,
            feet,
        })
    }
}

/// A point in the sagittal plane, world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Point {
    /// Forward, m.
    pub x_m: f64,
    /// Up, m.
    pub z_m: f64,
}

impl Point {
    /// The point `length_m` away along a link at `angle_rad` from the downward vertical
    /// (positive = pointing backwards, Table III).
    fn offset(self, length_m: f64, angle_rad: f64) -> Point {
        let (s, c) = angle_rad.sin_cos();
        Point {
            x_m: self.x_m - length_m * s,
            z_m: self.z_m - length_m * c,
        }
    }
}

/// The robot's joint points for drawing stick figures.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Skeleton {
    /// The hip (both thighs hang from it).
    pub hip: Point,
    /// The top of the trunk.
    pub trunk_top: Point,
    /// The knees, `[left, right]`; `None` without knees.
    pub knees: [Option<Point>; 2],
    /// The leg tips (foot sphere centres), `[left, right]`.
    pub feet: [Point; 2],
}

/// A robot named on the command line: a built-in name (`five-link`, `three-link`) or a robot
/// file (TOML).
pub fn load_robot(reference: &str) -> anyhow::Result<RobotModel> {
    if let Some(model) = RobotModel::builtin(reference) {
        return Ok(model);
    }
    let path = std::path::Path::new(reference);
    let text = std::fs::read_to_string(path).with_context(|| {
        format!(
            "robot `{reference}` is neither a built-in robot ({}) nor a readable robot file",
            BUILTIN_NAMES.join(", ")
        )
    })?;
    // TOML errors quote the offending line over several lines; an error here is one line.
    RobotModel::from_toml_str(&text)
        .map_err(|e| {
            anyhow::anyhow!(
                e.to_string()
                    .split_whitespace()
                    .collect::<Vec<_>>()
                    .join(" ")
            )
        })
        .with_context(|| format!("robot file {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtins_match_the_tables() {
        let three = RobotModel::builtin("three-link").unwrap();
        assert!((three.total_mass_kg() - 3.6).abs() < 1e-12);
        assert_eq!(three.dof(), 4);
        let five = RobotModel::builtin("five-link").unwrap();
        assert!((five.total_mass_kg() - 3.58).abs() < 1e-12);
        assert_eq!(five.dof(), 6);
        assert_eq!(five.coordinate_names()[3], "knee_l");
        assert!(RobotModel::builtin("six-link").is_none());
    }

    #[test]
    fn a_robot_file_round_trips() {
        for model in [RobotModel::three_link(), RobotModel::five_link()] {
            let text = model.to_toml_string();
            assert_eq!(RobotModel::from_toml_str(&text).unwrap(), model, "{text}");
        }
    }

    #[test]
    fn a_bad_robot_file_names_the_field() {
        let text = RobotModel::five_link()
            .to_toml_string()
            .replace("mass_kg = 0.64", "mass_kg = -0.64");
        let err = RobotModel::from_toml_str(&text).unwrap_err();
        assert!(err.to_string().contains("legs.thigh.mass_kg"), "{err}");
        let text = RobotModel::five_link().to_toml_string() + "\nfoot_size = 1.0\n";
        let err = RobotModel::from_toml_str(&text).unwrap_err();
        assert!(err.to_string().contains("foot_size"), "{err}");
    }

    #[test]
    fn a_positive_hip_angle_puts_the_foot_behind_the_hip() {
        let five = RobotModel::five_link();
        let s = five.link_points(&[0.0, 0.5, 0.2, 0.0, -0.2, 0.5]).unwrap();
        assert!(s.feet[0].x_m < 0.0);
        assert!(
            s.feet[1].x_m < 0.0,
            "knee flexion swings the right shin back"
        );
        assert!(s.knees[1].unwrap().x_m > 0.0);
        assert!(five.link_points(&[0.0; 4]).is_none());
    }
}
