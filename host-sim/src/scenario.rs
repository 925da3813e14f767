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
use std::path::{Path, PathBuf};

use footfall_firmware::controller::{
    Controller, ControllerConfig, Event, FixedPlacement, LegGeometry, Pattern, Telemetry,
    TickOutput, TrialStart,
};
use footfall_firmware::learner::{
    Decision, FootPlacement, Policy, PolicyOnly, State as LearnerState, TrialEnd,
};
use footfall_firmware::oscillator::OscillatorConfig;
use footfall_firmware::profile::{LoadError, Profile, ProfileName, UnknownProfile};
use footfall_firmware::servo::{PdGains, ServoConfig};
use footfall_firmware::trajectory::ThreeLinkPattern;
use footfall_hal::robot::{apply, read_sensors};
use footfall_hal::types::{Command, Joint, JointTorques, Leg, Sensors, Topology};
use serde::de::{self, MapAccess, Visitor};
use serde::{Deserialize, Deserializer};

use crate::model::{BUILTIN_NAMES, RobotModel};
use crate::robot::{SensorConfig, SimConfig, SimRobot, VelocityEstimate};
use crate::trace::TraceRow;
use crate::world::{FootClearance, Mode, State, WorldConfig, WorldError};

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

impl Scenario {
    /// Parses and checks a scenario. `origin` names it in messages; relative paths inside it are
    /// resolved against `base_dir`.
    pub fn from_toml_str(
        text: &str,
        origin: &str,
        base_dir: &Path,
    ) -> Result<Scenario, ScenarioError> {
        let raw: RawScenario = toml::from_str(text).map_err(|e| {
            let (line, column, field) = match e.span() {
                Some(span) => {
                    let (l, c) = line_column(text, span.start);
                    (Some(l), Some(c), field_at(text, span.start))
                }
                None => (None, None, None),
            };
            ScenarioError::Syntax {
                origin: origin.to_string(),
                line,
                column,
                field,
                message: e.message().trim().to_string(),
            }
        })?;
        let invalid = |field: &str, message: String| ScenarioError::Invalid {
            origin: origin.to_string(),
            field: field.to_string(),
            message,
        };
        let scenario = Scenario {
            mode: raw.mode.resolve(&invalid)?,
            controller: raw.controller.resolve(&invalid)?,
            description: raw.description,
            robot: raw.robot,
            duration_s: raw.duration_s,
            initial: raw.initial,
            sensors: raw.sensors,
            base_dir: base_dir.to_path_buf(),
            origin: origin.to_string(),
        };
        scenario.validate()?;
        Ok(scenario)
    }

    /// Reads, parses and checks the scenario file at `path`.
    pub fn from_path(path: &Path) -> Result<Scenario, ScenarioError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            origin: origin.clone(),
            source,
        })?;
        let base_dir = path.parent().unwrap_or(Path::new("."));
        Self::from_toml_str(&text, &origin, base_dir)
    }

    fn invalid(&self, field: impl Into<String>, message: impl Into<String>) -> ScenarioError {
        ScenarioError::Invalid {
            origin: self.origin.clone(),
            field: field.into(),
            message: message.into(),
        }
    }

    fn check(&self, field: &str, value: f64, ok: bool, allowed: &str) -> Result<(), ScenarioError> {
        if value.is_finite() && ok {
            Ok(())
        } else {
            Err(self.invalid(field, format!("{value} is not allowed: must be {allowed}")))
        }
    }

    /// Checks every value that does not need the robot file, and the initial state against the
    /// robot when it is built in. [`Scenario::from_toml_str`] runs it.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let d = self.duration_s;
        self.check(
            "duration_s",
            d,
            d > 0.0 && d <= MAX_DURATION_S,
            "a number of seconds in (0, 3600]",
        )?;
        match self.mode {
            ModeSpec::Ground { slope_deg, .. } => self.check(
                "mode.slope_deg",
                slope_deg,
                slope_deg.abs() < MAX_SLOPE_DEG,
                "a number of degrees in (-45, 45), positive = downhill",
            )?,
            ModeSpec::Stand { hip_x_m, hip_z_m } => {
                self.check("mode.hip_x_m", hip_x_m, true, "a finite number of metres")?;
                self.check("mode.hip_z_m", hip_z_m, true, "a finite number of metres")?;
            }
        }
        self.validate_initial_form()?;
        self.validate_controller()?;
        self.sensors
            .config()
            .validate()
            .map_err(|e| self.invalid(sensor_field(&e), e.to_string()))?;
        if let RobotSpec::Builtin(name) = &self.robot {
            let model =
                RobotModel::try_builtin(name).map_err(|e| self.invalid("robot", e.to_string()))?;
            self.validate_for(&model)?;
        }
        Ok(())
    }

    fn validate_initial_form(&self) -> Result<(), ScenarioError> {
        let i = &self.initial;
        if let Some(ds) = i.double_support {
            if i.q.is_some() || i.qd.is_some() {
                return Err(self.invalid(
                    "initial",
                    "give either `q` and `qd`, or `double_support`, not both",
                ));
            }
            if !matches!(self.mode, ModeSpec::Ground { .. }) {
                return Err(self.invalid(
                    "initial.double_support",
                    "needs the ground: allowed only with mode.kind = \"ground\"",
                ));
            }
            let a = ds.inter_leg_angle_rad;
            self.check(
                "initial.double_support.inter_leg_angle_rad",
                a,
                (0.0..std::f64::consts::FRAC_PI_2).contains(&a),
                "an angle in [0, π/2) rad",
            )?;
            self.check(
                "initial.double_support.forward_velocity_m_s",
                ds.forward_velocity_m_s,
                true,
                "a finite number of m/s",
            )?;
            return Ok(());
        }
        for (table, values) in [("q", i.q), ("qd", i.qd)] {
            let Some(values) = values else {
                return Err(self.invalid(
                    format!("initial.{table}"),
                    "missing: give `q` and `qd` (every coordinate by name), or `double_support`",
                ));
            };
            for (name, v) in values.given() {
                self.check(
                    &format!("initial.{table}.{name}"),
                    v,
                    true,
                    "a finite number",
                )?;
            }
        }
        Ok(())
    }

    fn validate_controller(&self) -> Result<(), ScenarioError> {
        let gains = |k: f64, b: f64| -> Result<(), ScenarioError> {
            self.check(
                "controller.k_nm_per_rad",
                k,
                k >= 0.0,
                "a finite number >= 0",
            )?;
            self.check(
                "controller.b_nm_s_per_rad",
                b,
                b >= 0.0,
                "a finite number >= 0",
            )
        };
        match &self.controller {
            ControllerSpec::Zero => Ok(()),
            ControllerSpec::Full {
                theta_act_rad,
                initial_phase_rad,
                ..
            } => {
                self.check(
                    "controller.theta_act_rad",
                    *theta_act_rad,
                    theta_act_rad.abs() <= std::f64::consts::FRAC_PI_2,
                    "a knee angle in [-π/2, π/2] rad",
                )?;
                self.check(
                    "controller.initial_phase_rad",
                    *initial_phase_rad,
                    true,
                    "a finite phase in rad",
                )
            }
            ControllerSpec::Pd {
                k_nm_per_rad,
                b_nm_s_per_rad,
                target_rad,
            } => {
                gains(*k_nm_per_rad, *b_nm_s_per_rad)?;
                for (name, v) in target_rad.as_coordinates().given() {
                    self.check(
                        &format!("controller.target_rad.{name}"),
                        v,
                        true,
                        "a finite number of rad",
                    )?;
                }
                Ok(())
            }
            ControllerSpec::Sinusoid {
                amplitude_rad,
                k_nm_per_rad,
                b_nm_s_per_rad,
                omega_rad_s,
                adaptation,
                initial_phase_rad,
            } => {
                gains(*k_nm_per_rad, *b_nm_s_per_rad)?;
                self.check(
                    "controller.initial_phase_rad",
                    *initial_phase_rad,
                    true,
                    "a finite phase in rad",
                )?;
                self.check(
                    "controller.amplitude_rad",
                    *amplitude_rad,
                    amplitude_rad.abs() <= std::f64::consts::FRAC_PI_2,
                    "an angle in [-π/2, π/2] rad",
                )?;
                self.check(
                    "controller.omega_rad_s",
                    *omega_rad_s,
                    *omega_rad_s > 0.0,
                    "a finite number of rad/s > 0",
                )?;
                if let Some(a) = adaptation {
                    for (field, k) in [
                        ("controller.adaptation.k_omega", a.k_omega),
                        ("controller.adaptation.k_phi", a.k_phi),
                    ] {
                        self.check(field, k, (0.0..=1.0).contains(&k), "a gain in [0, 1]")?;
                    }
                    for (field, p) in [
                        ("controller.adaptation.phi_bar_left_rad", a.phi_bar_left_rad),
                        (
                            "controller.adaptation.phi_bar_right_rad",
                            a.phi_bar_right_rad,
                        ),
                    ] {
                        self.check(field, p, true, "a finite phase in rad")?;
                    }
                }
                Ok(())
            }
        }
    }

    /// Checks the parts of the scenario that depend on the robot: the initial state names exactly
    /// the robot's coordinates, the PD targets every joint, the sinusoid a robot without knees.
    pub fn validate_for(&self, model: &RobotModel) -> Result<(), ScenarioError> {
        let names = model.coordinate_names();
        let stand = matches!(self.mode, ModeSpec::Stand { .. });
        let robot = model.name.as_str();
        let knees_absent = |field: String| {
            self.invalid(
                field,
                format!(
                    "the {robot} robot has no knees (its coordinates are {})",
                    names.join(", ")
                ),
            )
        };
        for (table, values) in [("q", self.initial.q), ("qd", self.initial.qd)] {
            let Some(values) = values else { continue };
            for (name, _) in values.given() {
                let field = format!("initial.{table}.{name}");
                if !names.contains(&name) {
                    return Err(knees_absent(field));
                }
                if stand && (name == "x" || name == "z") {
                    return Err(self.invalid(
                        field,
                        "in stand mode the hip is held at mode.hip_x_m, mode.hip_z_m: give the joints only",
                    ));
                }
            }
            for &name in names {
                let held = stand && (name == "x" || name == "z");
                if !held && values.get(name).is_none() {
                    let expected: Vec<_> = names
                        .iter()
                        .filter(|n| !(stand && (**n == "x" || **n == "z")))
                        .copied()
                        .collect();
                    return Err(self.invalid(
                        format!("initial.{table}.{name}"),
                        format!(
                            "missing: the {robot} robot{} needs {}",
                            if stand { " in stand mode" } else { "" },
                            expected.join(", ")
                        ),
                    ));
                }
            }
        }
        match &self.controller {
            ControllerSpec::Pd { target_rad, .. } => {
                let joints = &names[2..];
                for (name, _) in target_rad.as_coordinates().given() {
                    if !joints.contains(&name) {
                        return Err(knees_absent(format!("controller.target_rad.{name}")));
                    }
                }
                for &name in joints {
                    if target_rad.as_coordinates().get(name).is_none() {
                        return Err(self.invalid(
                            format!("controller.target_rad.{name}"),
                            format!("missing: the {robot} robot needs {}", joints.join(", ")),
                        ));
                    }
                }
            }
            ControllerSpec::Full {
                policy: Some(_), ..
            } if model.topology() == Topology::HipsOnly => {
                return Err(self.invalid(
                    "controller.policy",
                    format!(
                        "the {robot} robot walks by eqs. (5)-(6) and has no knees to place its feet with: remove the policy"
                    ),
                ));
            }
            ControllerSpec::Full {
                profile: Some(_), ..
            } if model.topology() == Topology::HipsOnly => {
                return Err(self.invalid(
                    "controller.profile",
                    format!(
                        "the {robot} robot learns nothing and runs the paper's gains: remove the profile (servo_gain_scale scales its gains)"
                    ),
                ));
            }
            ControllerSpec::Sinusoid { .. } if model.topology() != Topology::HipsOnly => {
                return Err(self.invalid(
                    "controller.kind",
                    format!(
                        "\"sinusoid\" is the 3-link pattern of eqs. (5)-(6); the {robot} robot has knees: use \"pd\", \"zero\" or \"full\""
                    ),
                ));
            }
            _ => {}
        }
        Ok(())
    }

    /// The robot of the scenario: the built-in one, or the robot file read and checked.
    pub fn robot_model(&self) -> Result<RobotModel, ScenarioError> {
        match &self.robot {
            RobotSpec::Builtin(name) => {
                RobotModel::try_builtin(name).map_err(|e| self.invalid("robot", e.to_string()))
            }
            RobotSpec::File(file) => {
                let path = self.base_dir.join(file);
                let robot_error = |message: String| ScenarioError::Robot {
                    origin: self.origin.clone(),
                    path: path.clone(),
                    message,
                };
                let text =
                    std::fs::read_to_string(&path).map_err(|e| robot_error(e.to_string()))?;
                let model =
                    RobotModel::from_toml_str(&text).map_err(|e| robot_error(e.to_string()))?;
                self.validate_for(&model)?;
                Ok(model)
            }
        }
    }

    /// The robot reference as written into a trace's metadata: the built-in name, or the robot
    /// file's absolute path.
    pub fn robot_reference(&self) -> String {
        match &self.robot {
            RobotSpec::Builtin(name) => name.clone(),
            RobotSpec::File(file) => {
                let path = self.base_dir.join(file);
                std::fs::canonicalize(&path)
                    .unwrap_or(path)
                    .display()
                    .to_string()
            }
        }
    }

    /// The ground slope, degrees (0 in stand mode).
    pub fn slope_deg(&self) -> f64 {
        match self.mode {
            ModeSpec::Ground { slope_deg, .. } => slope_deg,
            ModeSpec::Stand { .. } => 0.0,
        }
    }

    /// The world the scenario asks for: the default world ([`WorldConfig::default`]) with the
    /// scenario's mode, slope and foot clearance.
    pub fn world_config(&self) -> WorldConfig {
        let mut world = WorldConfig::default();
        match self.mode {
            ModeSpec::Ground {
                slope_deg,
                foot_clearance,
            } => {
                world.mode = Mode::Ground;
                world.slope_rad = slope_deg.to_radians();
                world.foot_clearance = match foot_clearance {
                    ClearanceSpec::Off => FootClearance::Off,
                    ClearanceSpec::CompassGait => FootClearance::CompassGait,
                };
            }
            ModeSpec::Stand { hip_x_m, hip_z_m } => {
                world.mode = Mode::Stand { hip_x_m, hip_z_m };
            }
        }
        world
    }

    /// The state at time zero for `model` (checked by [`Scenario::validate_for`]).
    pub fn initial_state(&self, model: &RobotModel) -> Result<State, ScenarioError> {
        self.validate_for(model)?;
        if let Some(ds) = self.initial.double_support {
            return Ok(State::double_support(
                model,
                self.slope_deg().to_radians(),
                ds.inter_leg_angle_rad,
                ds.forward_velocity_m_s,
            ));
        }
        let mut state = match self.mode {
            ModeSpec::Stand { hip_x_m, hip_z_m } => State::hanging(hip_x_m, hip_z_m),
            ModeSpec::Ground { .. } => State::default(),
        };
        let q = self.initial.q.unwrap_or_default();
        let qd = self.initial.qd.unwrap_or_default();
        for (i, name) in model.coordinate_names().iter().enumerate() {
            if let Some(v) = q.get(name) {
                state.q[i] = v;
            }
            if let Some(v) = qd.get(name) {
                state.qd[i] = v;
            }
        }
        Ok(state)
    }
}

/// The end of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    /// Control ticks simulated (= rows written).
    pub ticks: u64,
    /// When a knee or the hip first touched the ground, s; `None` if the robot never fell.
    pub fell_at_s: Option<f64>,
    /// Touchdowns the sinusoid or the full controller counted (0 for the others).
    pub touchdowns: u32,
}

/// What stopped a run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The scenario cannot be run as written.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The simulation refused the configuration, or diverged.
    #[error("simulation: {0}")]
    World(#[from] WorldError),
    /// The simulated robot refused a HAL call.
    #[error("robot: {0}")]
    Robot(#[from] crate::robot::SimError),
    /// The sink of the rows failed.
    #[error("trace: {0}")]
    Trace(#[from] crate::trace::TraceError),
}

// The controller that runs a scenario, one tick at a time.
enum Driver {
    Zero,
    Pd {
        servo: ServoConfig,
        targets_rad: [f32; 4],
    },
    Full(Box<FullDriver>),
}

// Foot placement of the full controller: a fixed knee target, or a learned policy run as is.
enum Placement {
    Fixed(FixedPlacement),
    Policy(PolicyOnly<Box<Policy>>),
}

impl FootPlacement for Placement {
    fn start_trial(&mut self) {
        match self {
            Placement::Fixed(p) => p.start_trial(),
            Placement::Policy(p) => p.start_trial(),
        }
    }
    fn section(&mut self, x: LearnerState, reward: Option<f32>) -> Decision {
        match self {
            Placement::Fixed(p) => p.section(x, reward),
            Placement::Policy(p) => p.section(x, reward),
        }
    }
    fn end_trial(&mut self, end: TrialEnd) {
        match self {
            Placement::Fixed(p) => p.end_trial(end),
            Placement::Policy(p) => p.end_trial(end),
        }
    }
    fn policy_mean(&self, x: LearnerState) -> f32 {
        match self {
            Placement::Fixed(p) => p.policy_mean(x),
            Placement::Policy(p) => p.policy_mean(x),
        }
    }
    fn work(&mut self) {
        match self {
            Placement::Fixed(p) => p.work(),
            Placement::Policy(p) => p.work(),
        }
    }
}

struct FullDriver {
    controller: Controller<Placement>,
    touchdowns: u32,
}

impl FullDriver {
    fn new(
        scenario: &Scenario,
        model: &RobotModel,
        world: &WorldConfig,
        spec: &ControllerSpec,
    ) -> Result<Self, ScenarioError> {
        let ControllerSpec::Full {
            policy,
            profile,
            servo_gain_scale,
            timing_adaptation,
            theta_act_rad,
            initial_phase_rad,
        } = spec
        else {
            unreachable!("FullDriver::new is called for the full controller only")
        };
        let (profile, servo_gain_scale, timing_adaptation, theta_act_rad, initial_phase_rad) = (
            *profile,
            *servo_gain_scale,
            *timing_adaptation,
            *theta_act_rad,
            *initial_phase_rad,
        );
        let policy_file = policy.as_deref();
        let mut profile = match model.topology() {
            Topology::HipsAndKnees => Profile::named(profile.unwrap_or(ProfileName::Learning)),
            // The 3-link robot places no feet: the paper's gains unless a scale is given.
            Topology::HipsOnly => Profile {
                controller: ControllerConfig::three_link(),
                ..Profile::as_printed()
            },
        };
        if let Some(scale) = servo_gain_scale {
            profile = profile.with_servo_gain_scale(scale as f32);
        }
        // The servo saturates where this robot's motors do.
        let profile = profile.with_torque_limits(model.torque_limits_nm());
        let mut config = profile.controller;
        config.geometry = LegGeometry {
            thigh_m: model.legs.thigh.length_m as f32,
            shin_m: model.legs.shin.map_or(0.0, |s| s.length_m) as f32,
        };
        config.control_period_s = world.control_period_s as f32;
        if timing_adaptation {
            config.oscillator.adapt_frequency = true;
            config.oscillator.reset_phase = true;
        }
        // A scenario runs for its duration: no step limit ends the walk.
        config.gait.steps_per_trial = None;
        let learner = profile.learner;
        let profile = Profile {
            controller: config,
            ..profile
        };
        let mut loaded_oscillator = None;
        let placement = match policy_file {
            None => Placement::Fixed(FixedPlacement {
                theta_act_rad: theta_act_rad as f32,
            }),
            Some(file) => {
                let path = scenario.base_dir.join(file);
                let field = "controller.policy";
                let blob = std::fs::read(&path).map_err(|e| {
                    scenario.invalid(field, format!("cannot read {}: {e}", path.display()))
                })?;
                let mut policy: Box<Policy> = bytemuck::zeroed_box();
                let loaded = profile
                    .load_policy(&blob, &mut policy)
                    .map_err(|e| match e {
                        LoadError::Grid(e) => {
                            scenario.invalid(field, format!("the policy grid is invalid: {e:?}"))
                        }
                        e => scenario.invalid(field, format!("{}: {e}", path.display())),
                    })?;
                loaded_oscillator = Some(loaded.oscillator);
                Placement::Policy(PolicyOnly::new(policy, learner.action_range_rad()))
            }
        };
        let mut controller = Controller::new(config, placement);
        if let Some(state) = loaded_oscillator {
            controller.oscillator_mut().set_state(state).map_err(|_| {
                scenario.invalid("controller.policy", "the saved oscillator state is invalid")
            })?;
        }
        controller
            .start_trial(TrialStart {
                phase_rad: initial_phase_rad as f32,
                theta_act_rad: [theta_act_rad as f32; 2],
            })
            .map_err(|e| {
                scenario.invalid(
                    "controller",
                    format!("the controller refused to start: {e:?}"),
                )
            })?;
        Ok(FullDriver {
            controller,
            touchdowns: 0,
        })
    }
}

// A servo with the same gains on every joint and the robot's own torque limits.
fn uniform_servo(model: &RobotModel, k_nm_per_rad: f64, b_nm_s_per_rad: f64) -> ServoConfig {
    let gains = PdGains {
        k_nm_per_rad: k_nm_per_rad as f32,
        b_nm_s_per_rad: b_nm_s_per_rad as f32,
    };
    ServoConfig {
        hip: gains,
        swing_knee: gains,
        stance_knee: gains,
        torque_limit_nm: Joint::ALL.map(|j| model.torque_limit_nm(j) as f32),
    }
}

impl Driver {
    fn new(
        scenario: &Scenario,
        model: &RobotModel,
        world: &WorldConfig,
    ) -> Result<Self, ScenarioError> {
        match &scenario.controller {
            ControllerSpec::Zero => Ok(Driver::Zero),
            ControllerSpec::Pd {
                k_nm_per_rad,
                b_nm_s_per_rad,
                target_rad,
            } => {
                let targets = target_rad.as_coordinates();
                let targets_rad = Joint::ALL
                    .map(|j| targets.get(crate::trace::joint_name(j)).unwrap_or(0.0) as f32);
                Ok(Driver::Pd {
                    servo: uniform_servo(model, *k_nm_per_rad, *b_nm_s_per_rad),
                    targets_rad,
                })
            }
            ControllerSpec::Sinusoid {
                amplitude_rad,
                k_nm_per_rad,
                b_nm_s_per_rad,
                omega_rad_s,
                adaptation,
                initial_phase_rad,
            } => {
                // The 3-link preset supplies the period window; the scenario sets the rest.
                let base = OscillatorConfig::three_link_fixed();
                let window = base.max_half_period_s / base.nominal_half_period_s();
                let nominal_s = std::f32::consts::PI / *omega_rad_s as f32;
                let mut config = OscillatorConfig {
                    omega_init_rad_s: *omega_rad_s as f32,
                    min_half_period_s: nominal_s / window,
                    max_half_period_s: nominal_s * window,
                    ..base
                };
                if let Some(a) = adaptation {
                    config.k_omega = a.k_omega as f32;
                    config.k_phi = a.k_phi as f32;
                    config.phi_bar_init_rad =
                        [a.phi_bar_left_rad as f32, a.phi_bar_right_rad as f32];
                    config.adapt_frequency = true;
                    config.reset_phase = true;
                }
                config.validate().map_err(|e| {
                    scenario.invalid("controller", format!("the oscillator refuses it: {e}"))
                })?;
                // The firmware controller with the 3-link pattern (eqs. 5-6) runs it, as it
                // runs on the robot: gait events, eqs. (1)-(4), the servo.
                let mut controller_config = ControllerConfig::three_link();
                controller_config.oscillator = config;
                controller_config.pattern = Pattern::ThreeLink(ThreeLinkPattern {
                    amplitude_rad: *amplitude_rad as f32,
                });
                controller_config.servo = uniform_servo(model, *k_nm_per_rad, *b_nm_s_per_rad);
                controller_config.geometry = LegGeometry {
                    thigh_m: model.legs.thigh.length_m as f32,
                    shin_m: 0.0,
                };
                controller_config.control_period_s = world.control_period_s as f32;
                controller_config.gait.steps_per_trial = None;
                let mut controller = Controller::new(
                    controller_config,
                    Placement::Fixed(FixedPlacement { theta_act_rad: 0.0 }),
                );
                controller
                    .start_trial(TrialStart {
                        phase_rad: *initial_phase_rad as f32,
                        theta_act_rad: [0.0; 2],
                    })
                    .map_err(|e| {
                        scenario.invalid(
                            "controller",
                            format!("the controller refused to start: {e:?}"),
                        )
                    })?;
                Ok(Driver::Full(Box::new(FullDriver {
                    controller,
                    touchdowns: 0,
                })))
            }
            spec @ ControllerSpec::Full { .. } => Ok(Driver::Full(Box::new(FullDriver::new(
                scenario, model, world, spec,
            )?))),
        }
    }

    fn tick(&mut self, sensors: &Sensors) -> TickOutput {
        let joints = sensors.joints.map(|s| s.value);
        let command = match self {
            Driver::Zero => Command::Torques(JointTorques::ZERO),
            Driver::Pd { servo, targets_rad } => Command::Torques(
                servo
                    .torques(*targets_rad, &joints, Leg::Right, sensors.topology)
                    .torques,
            ),
            Driver::Full(full) => {
                let out = full.controller.tick(sensors.now, sensors);
                full.touchdowns += out
                    .events
                    .iter()
                    .filter(|e| matches!(e, Event::Touchdown { .. }))
                    .count() as u32;
                return out;
            }
        };
        TickOutput {
            command,
            events: Default::default(),
        }
    }

    // The full controller's telemetry and fault; `None` for the open-loop drivers.
    fn controller(&self) -> Option<(&Telemetry, Option<footfall_firmware::safety::Fault>)> {
        match self {
            Driver::Full(full) => Some((full.controller.telemetry(), full.controller.fault())),
            _ => None,
        }
    }

    fn touchdowns(&self) -> u32 {
        match self {
            Driver::Full(full) => full.touchdowns,
            _ => 0,
        }
    }
}

impl Scenario {
    /// Everything the simulated robot needs: model, world, sensors, initial state.
    pub fn sim_config(&self) -> Result<SimConfig, ScenarioError> {
        let model = self.robot_model()?;
        let initial = self.initial_state(&model)?;
        Ok(SimConfig {
            world: self.world_config(),
            sensors: self.sensors.config(),
            initial,
            model,
        })
    }

    /// Runs the scenario in lockstep (read sensors → controller → apply → step), handing one row
    /// per tick to `on_row`: the state and switch readings at the start of the tick and the torque
    /// the motors applied over it. Runs `duration_s` / 1 ms ticks (rounded up).
    pub fn run(
        &self,
        on_row: impl FnMut(&TraceRow) -> Result<(), crate::trace::TraceError>,
    ) -> Result<RunSummary, RunError> {
        self.run_logged(on_row, None)
    }

    /// As [`Scenario::run`], also logging every tick to `recorder` (the flight recorder's
    /// channels, [`crate::flight_log`]): the readings, the controller's estimate, phase, ω̂,
    /// targets and torques (the open-loop drivers log their torques and readings, the rest 0),
    /// its events, and the simulator's true state.
    pub fn run_logged(
        &self,
        mut on_row: impl FnMut(&TraceRow) -> Result<(), crate::trace::TraceError>,
        recorder: Option<&footfall_log::Recorder>,
    ) -> Result<RunSummary, RunError> {
        let config = self.sim_config()?;
        let mut driver = Driver::new(self, &config.model, &config.world)?;
        let dof = config.model.dof();
        let period_s = config.world.control_period_s;
        let ticks = (self.duration_s / period_s - 1e-9).ceil().max(1.0) as u64;
        let mut robot = SimRobot::new(config)?;
        if let Some(recorder) = recorder {
            recorder.record(crate::flight_log::run_record(
                &self.robot_reference(),
                self.slope_deg(),
                period_s,
                0,
            ));
        }
        let mut fell_at_s = None;
        let mut row = TraceRow {
            t_s: 0.0,
            q: vec![0.0; dof],
            qd: vec![0.0; dof],
            torque_nm: [0.0; 4],
            contact: [false; 2],
        };
        let idle = Telemetry::default();
        for cycle in 0..ticks {
            let t_s = robot.time_s();
            let state = robot.world().state();
            let truth = recorder.map(|_| crate::flight_log::truth(&robot));
            let sensors = read_sensors(&mut robot)?;
            let out = driver.tick(&sensors);
            if let Some(recorder) = recorder {
                let t_us = crate::flight_log::t_us(t_s);
                let (telemetry, fault) = driver.controller().unwrap_or((&idle, None));
                let tick = footfall_log::ticks::tick(
                    cycle,
                    t_us,
                    Some(&sensors),
                    telemetry,
                    &out.command,
                    footfall_log::ticks::gate(fault, false),
                    truth,
                );
                recorder.record(footfall_log::Record::Tick(Box::new(tick)));
                footfall_log::ticks::events(t_us, 1, &out.events, |r| recorder.record(r));
            }
            apply(&mut robot, &out.command)?;
            robot.step()?;
            if fell_at_s.is_none() && robot.world().fallen() {
                fell_at_s = Some(robot.time_s());
            }
            row.t_s = t_s;
            row.q.copy_from_slice(&state.q[..dof]);
            row.qd.copy_from_slice(&state.qd[..dof]);
            row.torque_nm = robot.last_applied_torques();
            row.contact = [sensors.contact(Leg::Left), sensors.contact(Leg::Right)];
            on_row(&row)?;
        }
        Ok(RunSummary {
            ticks,
            fell_at_s,
            touchdowns: driver.touchdowns(),
        })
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
mod tests {
    use super::*;

    const STAND: &str = r#"
robot = "five-link"
duration_s = 1.0
[mode]
kind = "stand"
hip_x_m = 0.0
hip_z_m = 0.6
[initial]
q = { hip_l = 0.3, knee_l = 0.0, hip_r = 0.0, knee_r = 0.0 }
qd = { hip_l = 0.0, knee_l = 0.0, hip_r = 0.0, knee_r = 0.0 }
[controller]
kind = "zero"
"#;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::from_toml_str(text, "test.toml", Path::new("."))
    }

    #[test]
    fn a_stand_scenario_parses_with_default_sensors() {
        let s = parse(STAND).unwrap();
        assert_eq!(s.controller, ControllerSpec::Zero);
        assert_eq!(s.sensors.config(), SensorConfig::default());
        let model = s.robot_model().unwrap();
        let state = s.initial_state(&model).unwrap();
        assert!(
            (state.q[1] - 0.6).abs() < 1e-15,
            "the hip is where the mode holds it"
        );
        assert!((state.q[2] - 0.3).abs() < 1e-15);
    }

    #[test]
    fn the_field_at_an_error_is_found_through_tables_and_inline_tables() {
        let text =
            "a = 1\n[controller]\nkind = \"walk\"\n[initial]\nq = { x = 1, hip_l = \"no\" }\n";
        let at = |needle: &str| field_at(text, text.find(needle).unwrap());
        assert_eq!(at("\"walk\"").as_deref(), Some("controller.kind"));
        assert_eq!(at("\"no\"").as_deref(), Some("initial.q.hip_l"));
        assert_eq!(at("1\n").as_deref(), Some("a"));
    }

    #[test]
    fn a_missing_joint_is_named() {
        let text = STAND.replace(", knee_r = 0.0 }\nqd", " }\nqd");
        let err = parse(&text).unwrap_err().to_string();
        assert!(
            err.contains("initial.q.knee_r") && err.contains("missing"),
            "{err}"
        );
    }

    #[test]
    fn the_hip_may_not_be_given_in_stand_mode() {
        let text = STAND.replace("q = { hip_l", "q = { x = 0.1, hip_l");
        let err = parse(&text).unwrap_err().to_string();
        assert!(
            err.contains("initial.q.x") && err.contains("stand mode"),
            "{err}"
        );
    }
}
