//! A scenario parsed, checked and built: [`Scenario::parse`] and what the simulator and the
//! controller are made of.

use std::path::Path;

use footfall_hal::types::Topology;

use crate::model::RobotModel;
use crate::world::{FootClearance, Mode, State, WorldConfig};

use super::*;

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

    pub(super) fn invalid(
        &self,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> ScenarioError {
        ScenarioError::Invalid {
            origin: self.origin.clone(),
            field: field.into(),
            message: message.into(),
        }
    }

    pub(super) fn check(
        &self,
        field: &str,
        value: f64,
        ok: bool,
        allowed: &str,
    ) -> Result<(), ScenarioError> {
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

    pub(super) fn validate_initial_form(&self) -> Result<(), ScenarioError> {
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

    pub(super) fn validate_controller(&self) -> Result<(), ScenarioError> {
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
