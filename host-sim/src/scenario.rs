//! Scenario files: one simulated run, described in TOML, that `footfall-sim simulate` executes.
//!
//! A scenario names the robot, what holds it (the ground at a slope, or the boom in the air), the
//! initial state, how long to run, the controller and the sensors' imperfections. Every field is
//! spelled out; the only defaults are the sensors' (ideal encoders, [`SensorConfig::default`])
//! and the ground's swing-foot clearance (`off`). An unknown key, a missing field, a value of the
//! wrong kind or out of range is an error that names the field (as a dotted path such as
//! `controller.k_nm_per_rad`) and says what is allowed.
//!
//! ```toml
//! description = "3-link robot, sinusoidal hips, 1° downhill"   # optional
//! robot = "three-link"            # "three-link" | "five-link" | { file = "my-robot.toml" }
//! duration_s = 5.0                # (0, 3600]
//!
//! [mode]
//! kind = "ground"                 # "ground" | "stand"
//! slope_deg = 1.0                 # ground: degrees, positive = downhill in +x, (-45, 45)
//! foot_clearance = "compass-gait" # ground, optional: "off" (default) | "compass-gait"
//! # kind = "stand", hip_x_m = 0.0, hip_z_m = 0.6   (the hip held still in the air, no ground)
//!
//! [initial]                       # either an explicit state ...
//! q = { x = 0.0, z = 0.41, hip_l = 0.17, hip_r = -0.17 }        # m and rad
//! qd = { x = 0.2, z = 0.0, hip_l = 0.5, hip_r = 0.5 }           # m/s and rad/s
//! # ... or, on the ground only, legs straight in double support:
//! # double_support = { inter_leg_angle_rad = 0.35, forward_velocity_m_s = 0.2 }
//!
//! [controller]
//! kind = "sinusoid"               # "zero" | "pd" | "sinusoid" | "full"
//! amplitude_rad = 0.1745          # eqs. (5)-(6): a
//! k_nm_per_rad = 5.0              #               k
//! b_nm_s_per_rad = 0.1            #               b
//! omega_rad_s = 10.0              #               ω̂ (initial ω̂₀ with adaptation)
//! adaptation = { k_omega = 0.3, k_phi = 0.3, phi_bar_left_rad = 4.1416, phi_bar_right_rad = 1.0 }
//! initial_phase_rad = 1.0         # optional, φ at t = 0 (default 0: φ = ω̂t)
//!
//! [sensors]                       # optional; every field optional
//! encoder_counts_per_rev = 4096   # absent: exact angles
//! angle_noise_std_rad = 0.0
//! velocity_noise_std_rad_s = 0.0
//! contact_force_threshold_n = 2.0
//! seed = 0
//! velocity_pll_bandwidth_rad_s = 1000.0  # the drive's velocity estimate; absent: true velocity
//! velocity_pll_samples_per_period = 8     # its encoder samples per control period
//! delay_periods = 0               # readings held back this many control periods
//! ```
//!
//! The initial state (`q`, `qd`) gives every coordinate of the robot by name (`x`, `z`, `hip_l`,
//! `knee_l`, `hip_r`, `knee_r`; no knees for the 3-link robot). In stand mode the hip is held at
//! the mode's position, so `q` and `qd` give the joints only.
//!
//! Controllers:
//! - `zero`: zero torque on every joint (motors on, holding nothing).
//! - `pd`: eq. (8) with fixed targets: `k_nm_per_rad`, `b_nm_s_per_rad`, and `target_rad`, a table
//!   with every joint of the robot (`hip_l`, `knee_l`, `hip_r`, `knee_r`).
//! - `sinusoid`: the 3-link pattern of Section II-B, eqs. (5)-(6), with an oscillator at fixed
//!   frequency, or, with `adaptation`, with frequency adaptation and adaptive phase resetting
//!   (eqs. 1-4) at each touchdown. 3-link robot only.
//! - `full`: the complete controller of the firmware, optionally with a learned `policy` file.

use std::fmt;
use std::path::PathBuf;

use footfall_firmware::profile::{ProfileName, UnknownProfile};
use serde::de::{self, MapAccess, Visitor};
use serde::{Deserialize, Deserializer};

use crate::model::BUILTIN_NAMES;
use crate::robot::{SensorConfig, VelocityEstimate};

mod build;
mod run;

pub use run::{RunError, RunSummary};

/// The longest run a scenario may ask for, s. An hour of 1 kHz rows is a ~600 MB trace; a longer
/// run is a typing mistake, not an experiment.
pub const MAX_DURATION_S: f64 = 3600.0;
/// The steepest slope a scenario may ask for, degrees. The paper walks on 1° and 4°; beyond 45°
/// nothing walks or even stands with μ = 0.8.
pub const MAX_SLOPE_DEG: f64 = 45.0;

/// The robot of a scenario: a built-in one or a robot file.
#[derive(Debug, Clone, PartialEq)]
pub enum RobotSpec {
    /// A built-in robot, one of [`BUILTIN_NAMES`].
    Builtin(String),
    /// A robot file (see [`crate::model`]), relative to the scenario file's folder.
    File(PathBuf),
}

impl<'de> Deserialize<'de> for RobotSpec {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct RobotVisitor;
        const EXPECTED: &str =
            "one of \"three-link\", \"five-link\", or a table { file = \"robot.toml\" }";
        impl<'de> Visitor<'de> for RobotVisitor {
            type Value = RobotSpec;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str(EXPECTED)
            }
            fn visit_str<E: de::Error>(self, name: &str) -> Result<RobotSpec, E> {
                if BUILTIN_NAMES.contains(&name) {
                    Ok(RobotSpec::Builtin(name.to_string()))
                } else {
                    Err(E::custom(format!(
                        "unknown robot `{name}`, expected {EXPECTED}"
                    )))
                }
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<RobotSpec, A::Error> {
                let mut file = None;
                while let Some(key) = map.next_key::<String>()? {
                    if key != "file" {
                        return Err(de::Error::unknown_field(&key, &["file"]));
                    }
                    if file.is_some() {
                        return Err(de::Error::duplicate_field("file"));
                    }
                    file = Some(map.next_value::<PathBuf>()?);
                }
                file.map(RobotSpec::File)
                    .ok_or_else(|| de::Error::missing_field("file"))
            }
        }
        deserializer.deserialize_any(RobotVisitor)
    }
}

/// Swing-foot clearance on the ground ([`FootClearance`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClearanceSpec {
    /// Feet touch the ground whenever they reach it.
    #[default]
    Off,
    /// A straight swing leg passes through the ground until it is ahead of the stance foot (the
    /// compass-gait convention, for the 3-link robot).
    CompassGait,
}

/// What holds the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ModeSpec {
    /// On the sloped ground, free in x and z.
    Ground {
        /// Slope, degrees, positive = downhill in +x.
        slope_deg: f64,
        /// Swing-foot clearance.
        foot_clearance: ClearanceSpec,
    },
    /// Hanging on the boom with the hip held still; no ground.
    Stand {
        /// Hip x, m.
        hip_x_m: f64,
        /// Hip z, m.
        hip_z_m: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(rename_all = "kebab-case")]
enum ModeKind {
    Ground,
    Stand,
}

// The `[mode]` table as written: one flat table whose `kind` says which fields belong. Flat, so
// that a type error keeps the span of its field (serde's internally tagged enums lose it).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMode {
    kind: ModeKind,
    slope_deg: Option<f64>,
    foot_clearance: Option<ClearanceSpec>,
    hip_x_m: Option<f64>,
    hip_z_m: Option<f64>,
}

/// A value for some of the coordinates, by name.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CoordinateValues {
    /// Hip x: m or m/s.
    pub x: Option<f64>,
    /// Hip z: m or m/s.
    pub z: Option<f64>,
    /// Left hip: rad or rad/s.
    pub hip_l: Option<f64>,
    /// Left knee: rad or rad/s (5-link only).
    pub knee_l: Option<f64>,
    /// Right hip: rad or rad/s.
    pub hip_r: Option<f64>,
    /// Right knee: rad or rad/s (5-link only).
    pub knee_r: Option<f64>,
}

impl CoordinateValues {
    fn get(&self, name: &str) -> Option<f64> {
        match name {
            "x" => self.x,
            "z" => self.z,
            "hip_l" => self.hip_l,
            "knee_l" => self.knee_l,
            "hip_r" => self.hip_r,
            "knee_r" => self.knee_r,
            _ => None,
        }
    }

    fn given(&self) -> impl Iterator<Item = (&'static str, f64)> + '_ {
        ["x", "z", "hip_l", "knee_l", "hip_r", "knee_r"]
            .into_iter()
            .filter_map(|name| self.get(name).map(|v| (name, v)))
    }
}

/// Legs straight in double support just after the right foot's touchdown ([`State::double_support`]).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DoubleSupportSpec {
    /// Angle between the legs, rad, symmetric about the ground normal, right leg ahead.
    pub inter_leg_angle_rad: f64,
    /// Horizontal hip velocity, m/s, the robot rolling over its right foot.
    pub forward_velocity_m_s: f64,
}

/// The state at time zero: explicit `q` and `qd`, or `double_support`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialSpec {
    /// Coordinates, m and rad.
    pub q: Option<CoordinateValues>,
    /// Velocities, m/s and rad/s.
    pub qd: Option<CoordinateValues>,
    /// Double support instead of an explicit state.
    pub double_support: Option<DoubleSupportSpec>,
}

/// Timing adaptation of the sinusoid controller (eqs. 1-4).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptationSpec {
    /// Frequency adaptation gain K_ω, [0, 1].
    pub k_omega: f64,
    /// Phase adaptation gain K_φ, [0, 1].
    pub k_phi: f64,
    /// Initial average phase φ̄ of the left leg, rad (the paper: π + 1.0).
    pub phi_bar_left_rad: f64,
    /// Initial average phase φ̄ of the right leg, rad (the paper: 1.0).
    pub phi_bar_right_rad: f64,
}

/// The joint values of a PD target, by joint name.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointValues {
    /// Left hip, rad.
    pub hip_l: Option<f64>,
    /// Left knee, rad (5-link only).
    pub knee_l: Option<f64>,
    /// Right hip, rad.
    pub hip_r: Option<f64>,
    /// Right knee, rad (5-link only).
    pub knee_r: Option<f64>,
}

impl JointValues {
    fn as_coordinates(&self) -> CoordinateValues {
        CoordinateValues {
            hip_l: self.hip_l,
            knee_l: self.knee_l,
            hip_r: self.hip_r,
            knee_r: self.knee_r,
            ..Default::default()
        }
    }
}

/// The controller of a scenario.
#[derive(Debug, Clone, PartialEq)]
pub enum ControllerSpec {
    /// Zero torque on every joint.
    Zero,
    /// Eq. (8) with fixed targets.
    Pd {
        /// Position gain k, N·m/rad.
        k_nm_per_rad: f64,
        /// Velocity gain b, N·m·s/rad.
        b_nm_s_per_rad: f64,
        /// Target angle of every joint, rad.
        target_rad: JointValues,
    },
    /// The 3-link sinusoid of eqs. (5)-(6).
    Sinusoid {
        /// Amplitude a, rad.
        amplitude_rad: f64,
        /// Position gain k, N·m/rad.
        k_nm_per_rad: f64,
        /// Velocity gain b, N·m·s/rad.
        b_nm_s_per_rad: f64,
        /// Oscillator frequency ω̂ (initial value with adaptation), rad/s.
        omega_rad_s: f64,
        /// Timing adaptation; absent: fixed frequency, φ = ω̂t.
        adaptation: Option<AdaptationSpec>,
        /// The phase at t = 0, rad (the paper's φ = ω̂t starts at 0).
        initial_phase_rad: f64,
    },
    /// The firmware's complete controller ([`footfall_firmware::controller::Controller`]).
    Full {
        /// A learned-parameter blob ([`footfall_firmware::params`]), relative to the scenario's
        /// folder: its policy places the feet (no exploration, no learning) and its oscillator
        /// state is restored. Absent: the knee target is `theta_act_rad` at every step.
        policy: Option<PathBuf>,
        /// The 5-link controller's profile ([`footfall_firmware::profile`]): `learning` (the
        /// default, what `footfall-sim learn` writes policies for) or `as-printed` (the paper's
        /// servo gains); absent: `learning`. The 3-link robot learns nothing and takes the
        /// paper's gains (a profile there is an error).
        profile: Option<ProfileName>,
        /// The servo gains × this instead of the profile's scale.
        servo_gain_scale: Option<f64>,
        /// Frequency adaptation and adaptive phase resetting (Section IV-B).
        timing_adaptation: bool,
        /// θ_act, rad: the swing knee target of the first step, and of every step without a
        /// policy.
        theta_act_rad: f64,
        /// The phase at t = 0, rad.
        initial_phase_rad: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(rename_all = "kebab-case")]
enum ControllerKind {
    Zero,
    Pd,
    Sinusoid,
    Full,
}

// The `[controller]` table as written, flat like [`RawMode`].
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawController {
    kind: ControllerKind,
    k_nm_per_rad: Option<f64>,
    b_nm_s_per_rad: Option<f64>,
    target_rad: Option<JointValues>,
    amplitude_rad: Option<f64>,
    omega_rad_s: Option<f64>,
    adaptation: Option<AdaptationSpec>,
    initial_phase_rad: Option<f64>,
    policy: Option<PathBuf>,
    profile: Option<String>,
    servo_gain_scale: Option<f64>,
    timing_adaptation: Option<bool>,
    theta_act_rad: Option<f64>,
}

/// Sensor imperfections; an absent field takes [`SensorConfig::default`]'s value.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// Encoder counts per revolution; absent: exact angles.
    pub encoder_counts_per_rev: Option<u32>,
    /// Gaussian noise on each joint angle, rad.
    pub angle_noise_std_rad: Option<f64>,
    /// Gaussian noise on each joint velocity, rad/s.
    pub velocity_noise_std_rad_s: Option<f64>,
    /// A foot switch closes above this normal force, N.
    pub contact_force_threshold_n: Option<f64>,
    /// Seed of the noise generator.
    pub seed: Option<u64>,
    /// The drive's velocity from a tracking loop on the encoder's angle with this bandwidth,
    /// rad/s ([`crate::robot::VelocityEstimate::Pll`]; Footfall's drive: 200); absent: the
    /// true velocity.
    pub velocity_pll_bandwidth_rad_s: Option<f64>,
    /// Encoder samples per control period of that loop; absent: 8 (8 kHz at 1 kHz).
    pub velocity_pll_samples_per_period: Option<u32>,
    /// Whole control periods the readings lag the robot; absent: 0.
    pub delay_periods: Option<u32>,
}

impl SensorSpec {
    /// The sensor configuration this asks for.
    pub fn config(&self) -> SensorConfig {
        let d = SensorConfig::default();
        SensorConfig {
            encoder_counts_per_rev: self.encoder_counts_per_rev.or(d.encoder_counts_per_rev),
            angle_noise_std_rad: self.angle_noise_std_rad.unwrap_or(d.angle_noise_std_rad),
            velocity_noise_std_rad_s: self
                .velocity_noise_std_rad_s
                .unwrap_or(d.velocity_noise_std_rad_s),
            contact_force_threshold_n: self
                .contact_force_threshold_n
                .unwrap_or(d.contact_force_threshold_n),
            seed: self.seed.unwrap_or(d.seed),
            velocity_estimate: match self.velocity_pll_bandwidth_rad_s {
                Some(bandwidth_rad_s) => VelocityEstimate::Pll {
                    bandwidth_rad_s,
                    samples_per_period: self
                        .velocity_pll_samples_per_period
                        .unwrap_or(crate::robot::FOOTFALL_DRIVE_SAMPLES_PER_PERIOD),
                },
                None => d.velocity_estimate,
            },
            delay_periods: self.delay_periods.unwrap_or(d.delay_periods),
        }
    }
}

/// A parsed and checked scenario file.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Free text for people.
    pub description: Option<String>,
    /// The robot.
    pub robot: RobotSpec,
    /// How long to run, s.
    pub duration_s: f64,
    /// What holds the robot.
    pub mode: ModeSpec,
    /// The state at time zero.
    pub initial: InitialSpec,
    /// The controller.
    pub controller: ControllerSpec,
    /// The sensors.
    pub sensors: SensorSpec,
    /// Where relative paths in the file are resolved: the scenario file's folder.
    pub base_dir: PathBuf,
    /// The file's name, for messages.
    pub origin: String,
}

// The file as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    description: Option<String>,
    robot: RobotSpec,
    duration_s: f64,
    mode: RawMode,
    initial: InitialSpec,
    controller: RawController,
    #[serde(default)]
    sensors: SensorSpec,
}

/// What is wrong with a scenario.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{origin}: {source}")]
    Io {
        /// The file.
        origin: String,
        /// The failure.
        source: std::io::Error,
    },
    /// The file is not valid TOML, or does not fit the schema (unknown key, missing field,
    /// unknown kind, wrong type).
    #[error("{origin}{}: {}{message}", location(*line, *column), field_prefix(field))]
    Syntax {
        /// The file.
        origin: String,
        /// 1-based line, when known.
        line: Option<usize>,
        /// 1-based column, when known.
        column: Option<usize>,
        /// The dotted path of the field at the error, when it can be told.
        field: Option<String>,
        /// What the TOML reader said.
        message: String,
    },
    /// A field parsed but its value is not allowed.
    #[error("{origin}: `{field}`: {message}")]
    Invalid {
        /// The file.
        origin: String,
        /// The dotted path of the field.
        field: String,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// The robot file is missing or invalid.
    #[error("{origin}: `robot`: {path}: {message}")]
    Robot {
        /// The scenario file.
        origin: String,
        /// The robot file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

fn location(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!(":{l}:{c}"),
        (Some(l), None) => format!(":{l}"),
        _ => String::new(),
    }
}

fn field_prefix(field: &Option<String>) -> String {
    field
        .as_ref()
        .map(|f| format!("`{f}`: "))
        .unwrap_or_default()
}

/// The 1-based line and column of byte `offset` in `text`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = text.get(..offset).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// The dotted path of the key at byte `offset`: the enclosing `[table]` header, then the keys of
/// the line up to `offset` (nested through inline tables). A plain scan, good for the shape of
/// scenario files; `None` where it cannot tell.
fn field_at(text: &str, offset: usize) -> Option<String> {
    let offset = offset.min(text.len());
    let line_start = text.get(..offset)?.rfind('\n').map_or(0, |i| i + 1);
    let line_end = text[line_start..]
        .find('\n')
        .map_or(text.len(), |i| line_start + i);
    // An error at a table header is about that table.
    let mut path: Vec<String> = text[..line_end]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('['))
        .map(|h| {
            let h = h.trim_start_matches('[');
            h[..h.find(']').unwrap_or(h.len())]
                .split('.')
                .map(|k| k.trim().trim_matches('"').to_string())
                .collect()
        })
        .unwrap_or_default();
    let line = &text[line_start..line_end];
    let column = offset - line_start;
    if line.trim_start().starts_with('[') {
        return (!path.is_empty()).then(|| path.join("."));
    }
    // Keys of the line up to the offset, with the nesting of inline tables: (depth, key).
    let mut stack: Vec<(usize, String)> = Vec::new();
    let mut depth = 0usize;
    let mut token = String::new();
    let mut last = String::new();
    let mut string: Option<String> = None;
    // An error spanning the whole line starts at its first byte: scan the whole line then.
    let scan_to = if column == 0 { line.len() } else { column };
    for c in line[..scan_to.min(line.len())].chars() {
        if let Some(s) = string.as_mut() {
            if c == '"' {
                last = string.take().unwrap_or_default();
            } else {
                s.push(c);
            }
            continue;
        }
        if c.is_alphanumeric() || c == '_' || c == '-' || c == '.' {
            token.push(c);
            continue;
        }
        if !token.is_empty() {
            last = std::mem::take(&mut token);
        }
        match c {
            '#' => break,
            '"' => string = Some(String::new()),
            '=' => {
                stack.retain(|(d, _)| *d < depth);
                stack.push((depth, std::mem::take(&mut last)));
            }
            '{' => depth += 1,
            '}' => {
                stack.retain(|(d, _)| *d < depth);
                depth = depth.saturating_sub(1);
            }
            ',' => stack.retain(|(d, _)| *d < depth),
            _ => {}
        }
        if !c.is_whitespace() && c != '"' {
            last.clear();
        }
    }
    path.extend(stack.into_iter().map(|(_, k)| k));
    (!path.is_empty()).then(|| path.join("."))
}

// Checks the fields of a kinded table: each present field belongs to the kind, each required one
// is there. `present` lists every optional field of the raw table with whether it was given.
fn check_kind_fields(
    table: &str,
    kind: &str,
    present: &[(&str, bool)],
    required: &[&str],
    allowed: &[&str],
    invalid: &dyn Fn(&str, String) -> ScenarioError,
) -> Result<(), ScenarioError> {
    let fields = if allowed.is_empty() {
        "no other fields".to_string()
    } else {
        format!("its fields are {}", allowed.join(", "))
    };
    for &(name, given) in present {
        if given && !allowed.contains(&name) {
            return Err(invalid(
                &format!("{table}.{name}"),
                format!("not a field of kind \"{kind}\" ({fields})"),
            ));
        }
    }
    for &name in required {
        if !present.iter().any(|&(n, given)| n == name && given) {
            return Err(invalid(
                &format!("{table}.{name}"),
                format!("missing: kind \"{kind}\" needs {}", required.join(", ")),
            ));
        }
    }
    Ok(())
}

impl RawMode {
    fn resolve(
        self,
        invalid: &dyn Fn(&str, String) -> ScenarioError,
    ) -> Result<ModeSpec, ScenarioError> {
        let present = [
            ("slope_deg", self.slope_deg.is_some()),
            ("foot_clearance", self.foot_clearance.is_some()),
            ("hip_x_m", self.hip_x_m.is_some()),
            ("hip_z_m", self.hip_z_m.is_some()),
        ];
        match self.kind {
            ModeKind::Ground => {
                let fields = ["slope_deg", "foot_clearance"];
                check_kind_fields("mode", "ground", &present, &fields[..1], &fields, invalid)?;
                Ok(ModeSpec::Ground {
                    slope_deg: self.slope_deg.unwrap_or_default(),
                    foot_clearance: self.foot_clearance.unwrap_or_default(),
                })
            }
            ModeKind::Stand => {
                let fields = ["hip_x_m", "hip_z_m"];
                check_kind_fields("mode", "stand", &present, &fields, &fields, invalid)?;
                Ok(ModeSpec::Stand {
                    hip_x_m: self.hip_x_m.unwrap_or_default(),
                    hip_z_m: self.hip_z_m.unwrap_or_default(),
                })
            }
        }
    }
}

impl RawController {
    fn resolve(
        self,
        invalid: &dyn Fn(&str, String) -> ScenarioError,
    ) -> Result<ControllerSpec, ScenarioError> {
        let present = [
            ("k_nm_per_rad", self.k_nm_per_rad.is_some()),
            ("b_nm_s_per_rad", self.b_nm_s_per_rad.is_some()),
            ("target_rad", self.target_rad.is_some()),
            ("amplitude_rad", self.amplitude_rad.is_some()),
            ("omega_rad_s", self.omega_rad_s.is_some()),
            ("adaptation", self.adaptation.is_some()),
            ("initial_phase_rad", self.initial_phase_rad.is_some()),
            ("policy", self.policy.is_some()),
            ("profile", self.profile.is_some()),
            ("servo_gain_scale", self.servo_gain_scale.is_some()),
            ("timing_adaptation", self.timing_adaptation.is_some()),
            ("theta_act_rad", self.theta_act_rad.is_some()),
        ];
        let check = |kind, required: &[&str], allowed: &[&str]| {
            check_kind_fields("controller", kind, &present, required, allowed, invalid)
        };
        match self.kind {
            ControllerKind::Zero => {
                check("zero", &[], &[])?;
                Ok(ControllerSpec::Zero)
            }
            ControllerKind::Pd => {
                let fields = ["k_nm_per_rad", "b_nm_s_per_rad", "target_rad"];
                check("pd", &fields, &fields)?;
                Ok(ControllerSpec::Pd {
                    k_nm_per_rad: self.k_nm_per_rad.unwrap_or_default(),
                    b_nm_s_per_rad: self.b_nm_s_per_rad.unwrap_or_default(),
                    target_rad: self.target_rad.unwrap_or_default(),
                })
            }
            ControllerKind::Sinusoid => {
                let fields = [
                    "amplitude_rad",
                    "k_nm_per_rad",
                    "b_nm_s_per_rad",
                    "omega_rad_s",
                    "adaptation",
                    "initial_phase_rad",
                ];
                check("sinusoid", &fields[..4], &fields)?;
                Ok(ControllerSpec::Sinusoid {
                    amplitude_rad: self.amplitude_rad.unwrap_or_default(),
                    k_nm_per_rad: self.k_nm_per_rad.unwrap_or_default(),
                    b_nm_s_per_rad: self.b_nm_s_per_rad.unwrap_or_default(),
                    omega_rad_s: self.omega_rad_s.unwrap_or_default(),
                    adaptation: self.adaptation,
                    initial_phase_rad: self.initial_phase_rad.unwrap_or_default(),
                })
            }
            ControllerKind::Full => {
                check(
                    "full",
                    &[],
                    &[
                        "policy",
                        "profile",
                        "servo_gain_scale",
                        "timing_adaptation",
                        "theta_act_rad",
                        "initial_phase_rad",
                    ],
                )?;
                let profile = match self.profile.as_deref() {
                    None => None,
                    Some(name) => Some(ProfileName::parse(name).ok_or_else(|| {
                        invalid("controller.profile", format!("`{name}`: {UnknownProfile}"))
                    })?),
                };
                if let Some(scale) = self.servo_gain_scale
                    && !(scale.is_finite() && scale > 0.0)
                {
                    return Err(invalid(
                        "controller.servo_gain_scale",
                        format!("{scale}: must be a number > 0 (1 is the paper's gains)"),
                    ));
                }
                Ok(ControllerSpec::Full {
                    policy: self.policy,
                    profile,
                    servo_gain_scale: self.servo_gain_scale,
                    timing_adaptation: self.timing_adaptation.unwrap_or(false),
                    theta_act_rad: self.theta_act_rad.unwrap_or_default(),
                    initial_phase_rad: self.initial_phase_rad.unwrap_or_default(),
                })
            }
        }
    }
}

// The sensor checks of `SensorConfig::validate` name their field in the error.
fn sensor_field(error: &crate::world::WorldError) -> String {
    match error {
        crate::world::WorldError::Config { field, .. } => (*field).to_string(),
        _ => "sensors".to_string(),
    }
}

#[cfg(test)]
mod tests;
