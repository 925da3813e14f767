//! A scenario run: the controller or the scripted driver against the simulator, a trace row
//! per tick ([`RunSummary`], [`RunError`]).

use footfall_firmware::controller::{
    Controller, ControllerConfig, Event, FixedPlacement, LegGeometry, Pattern, Telemetry,
    TickOutput, TrialStart,
};
use footfall_firmware::learner::{
    Decision, FootPlacement, Policy, PolicyOnly, State as LearnerState, TrialEnd,
};
use footfall_firmware::oscillator::OscillatorConfig;
use footfall_firmware::profile::{LoadError, Profile, ProfileName};
use footfall_firmware::servo::{PdGains, ServoConfig};
use footfall_firmware::trajectory::ThreeLinkPattern;
use footfall_hal::robot::{apply, read_sensors};
use footfall_hal::types::{Command, Joint, JointTorques, Leg, Sensors, Topology};

use crate::model::RobotModel;
use crate::robot::{SimConfig, SimRobot};
use crate::trace::TraceRow;
use crate::world::{WorldConfig, WorldError};

use super::*;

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
    pub(super) fn new(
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
                crate::experiments::files::warn_if_old_learner_name(&path);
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
    pub(super) fn new(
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

    pub(super) fn tick(&mut self, sensors: &Sensors) -> TickOutput {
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

    pub(super) fn touchdowns(&self) -> u32 {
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
