//! A learned policy loaded from its blob ([`load_policy`]) and walked without exploration or
//! learning: for a figure ([`walk_policy`]), for a check ([`PolicyCheck::of`]), on a robot of the
//! envelope ([`walk_policy_on`]).

use std::path::PathBuf;

use footfall_firmware::controller::{Controller, ControllerConfig, Outcome};
use footfall_firmware::learner::{Policy, PolicyOnly};

use super::records::*;
use crate::envelope::Variation;
use crate::experiments::walk::{self, Testbed, TrialError};
use crate::robot::{SensorConfig, SimRobot};
use crate::setup::ground_sim;

impl PolicyCheck {
    /// Walks `policy` as [`PolicyCheck`] says.
    pub fn of(config: &LearnConfig, policy: &Policy) -> Result<Self, LearnError> {
        Self::read_with(config, policy, config.sensing.sensors(CHECK_NOISE_SEED))
    }

    /// Walks `policy` as [`PolicyCheck`] says, the robot read with `sensors` (over the bus if
    /// `config.sensing` is): a policy under other sensing than it learned with.
    pub fn read_with(
        config: &LearnConfig,
        policy: &Policy,
        sensors: SensorConfig,
    ) -> Result<Self, LearnError> {
        let record = walk_policy_read(config, policy, config.max_trial_duration_s, sensors)?;
        Ok(PolicyCheck {
            steps: record.steps,
            walks: record.outcome == Some(Outcome::Success),
            // Whole millimetres: the JSON round trip of a short decimal is exact.
            distance_m: (record.distance_m * 1000.0).round() / 1000.0,
        })
    }
}

impl PolicyCheck {
    /// Walks `policy` as [`PolicyCheck`] says on the robot `variation` makes of `config`'s
    /// ([`walk_policy_on`]).
    pub fn on(
        config: &LearnConfig,
        policy: &Policy,
        variation: &Variation,
    ) -> Result<Self, LearnError> {
        let record = walk_policy_on(config, policy, config.max_trial_duration_s, variation)?;
        Ok(PolicyCheck {
            steps: record.steps,
            walks: record.outcome == Some(Outcome::Success),
            distance_m: (record.distance_m * 1000.0).round() / 1000.0,
        })
    }
}

/// The learned policy walking without exploration or learning: the joint angles of Fig. 9 and
/// the stick figures of Fig. 8 (bottom).
pub struct PolicyWalk {
    /// The trial.
    pub record: walk::TrialRecord,
    /// Every [`FRAME_INTERVAL_TICKS`] ms.
    pub frames: Vec<FrameSample>,
}

/// Walks `policy` (A(x), no noise, [`PolicyOnly`]) from the initial step for up to
/// `duration_s`, with no step limit.
pub fn walk_policy(
    config: &LearnConfig,
    policy: &Policy,
    duration_s: f64,
) -> Result<PolicyWalk, LearnError> {
    let fail = |source| LearnError::Trial { trial: 0, source };
    let initial = config.initial_step.state(&config.model, config.slope_rad);
    let sim = SimRobot::new(ground_sim(config.model.clone(), config.slope_rad, initial))
        .map_err(|e| fail(TrialError::World(e)))?;
    let mut robot = Testbed::new(sim, config.sensing, CHECK_NOISE_SEED).map_err(fail)?;
    let mut controller_config = config.controller;
    controller_config.gait.steps_per_trial = None;
    let policy = PolicyOnly::new(policy, config.learner.action_range_rad());
    let mut controller = Controller::new(controller_config, policy);
    let sample = FrameSample::of;
    let mut frames = vec![sample(robot.sim(), 0)];
    let mut tick = 0u32;
    let record = walk::run_trial(
        robot.plant(),
        &mut controller,
        config.initial_step.trial_start(),
        duration_s,
        |view| {
            tick += 1;
            if tick.is_multiple_of(FRAME_INTERVAL_TICKS) {
                frames.push(sample(view.robot, tick));
            }
        },
    )
    .map_err(fail)?;
    Ok(PolicyWalk { record, frames })
}

/// Whether a saved policy walks: loads `blob`'s policy and runs it as [`walk_policy`] with the
/// trial's step limit; returns the trial.
pub fn walk_saved_policy(
    config: &LearnConfig,
    blob: &[u8],
    max_duration_s: f64,
) -> Result<walk::TrialRecord, LearnError> {
    let policy = load_policy(config, blob)?;
    walk_policy_trial(config, &policy, max_duration_s)
}

/// The policy in `blob`, a blob of `config`'s learner ([`Profile::load_policy`]).
pub fn load_policy(config: &LearnConfig, blob: &[u8]) -> Result<Box<Policy>, LearnError> {
    let mut policy: Box<Policy> = bytemuck::zeroed_box();
    config
        .as_profile()
        .load_policy(blob, &mut policy)
        .map_err(|e| LearnError::of_load(PathBuf::from("<blob>"), e))?;
    Ok(policy)
}

// One trial of `policy` alone (no noise, no learning) from the initial step, with the trial's
// step limit, read as `config.sensing` reads the robot (the policy check of a run learned
// through the bus goes through the bus too).
pub(super) fn walk_policy_trial(
    config: &LearnConfig,
    policy: &footfall_firmware::learner::Policy,
    max_duration_s: f64,
) -> Result<walk::TrialRecord, LearnError> {
    walk_policy_read(
        config,
        policy,
        max_duration_s,
        config.sensing.sensors(CHECK_NOISE_SEED),
    )
}

/// One trial of `policy` alone, as [`PolicyCheck`] walks it, on the robot `variation` makes of
/// `config`'s (its body, ground and slope; its sensors from `config.sensing`'s, the noise
/// seeded with [`CHECK_NOISE_SEED`]).
pub fn walk_policy_on(
    config: &LearnConfig,
    policy: &footfall_firmware::learner::Policy,
    max_duration_s: f64,
    variation: &Variation,
) -> Result<walk::TrialRecord, LearnError> {
    walk_policy_observed(
        config,
        config.controller,
        policy,
        max_duration_s,
        variation,
        |_| {},
    )
    .map(|(record, _)| record)
}

/// [`walk_policy_on`] with the controller `controller` (another estimator, say), each tick
/// shown to `observe`; returns the trial and the controller after it.
pub fn walk_policy_observed<'p>(
    config: &LearnConfig,
    controller: ControllerConfig,
    policy: &'p Policy,
    max_duration_s: f64,
    variation: &Variation,
    observe: impl FnMut(walk::TickView<'_>),
) -> Result<(walk::TrialRecord, Controller<PolicyOnly<&'p Policy>>), LearnError> {
    let fail = |source| LearnError::Trial { trial: 0, source };
    let sim = varied_sim(config, variation, config.sensing.sensors(CHECK_NOISE_SEED))
        .map_err(|e| fail(TrialError::World(e)))?;
    let mut robot =
        Testbed::with_sensors(sim.0, config.sensing.over_the_bus(), sim.1).map_err(fail)?;
    let placement = PolicyOnly::new(policy, config.learner.action_range_rad());
    let mut controller = Controller::new(controller, placement);
    let record = walk::run_trial(
        robot.plant(),
        &mut controller,
        config.initial_step.trial_start(),
        max_duration_s,
        observe,
    )
    .map_err(fail)?;
    Ok((record, controller))
}

/// The simulated robot `variation` makes of `config`'s, standing on its initial step, and the
/// sensors it is read with (`base` varied).
pub fn varied_sim(
    config: &LearnConfig,
    variation: &Variation,
    base: SensorConfig,
) -> Result<(SimRobot, SensorConfig), crate::world::WorldError> {
    let slope_rad = config.slope_rad + variation.slope_deg.to_radians();
    let model = variation.model(&config.model);
    let initial = config.initial_step.state(&model, slope_rad);
    let mut sim_config = ground_sim(config.model.clone(), config.slope_rad, initial);
    sim_config.sensors = base;
    let sim_config = variation.sim_config(sim_config);
    let sensors = sim_config.sensors;
    Ok((SimRobot::new(sim_config)?, sensors))
}

/// Puts trial `trial` (from 1) of `seed` on its robot, standing on its initial step: `robot`
/// itself put back without an envelope, else a robot drawn from `config.envelope` (per trial,
/// or the seed's one robot), which replaces `robot`. Returns the variation drawn.
pub fn robot_for_trial(
    config: &LearnConfig,
    seed: u64,
    trial: u32,
    robot: &mut Testbed,
) -> Result<Option<Variation>, TrialError> {
    if config.envelope.is_none() {
        robot.reset(config.initial_step.state(&config.model, config.slope_rad))?;
        return Ok(None);
    }
    let index = match config.envelope.resample {
        crate::envelope::Resample::Trial => u64::from(trial - 1),
        crate::envelope::Resample::Seed => 0,
    };
    let variation = config.envelope.sample(seed, index);
    let (sim, sensors) = varied_sim(config, &variation, config.sensing.sensors(seed ^ index))
        .map_err(TrialError::World)?;
    *robot = Testbed::with_sensors(sim, config.sensing.over_the_bus(), sensors)?;
    Ok(Some(variation))
}

// `walk_policy_trial` with the robot read with `sensors`.
fn walk_policy_read(
    config: &LearnConfig,
    policy: &footfall_firmware::learner::Policy,
    max_duration_s: f64,
    sensors: SensorConfig,
) -> Result<walk::TrialRecord, LearnError> {
    let fail = |source| LearnError::Trial { trial: 0, source };
    let initial = config.initial_step.state(&config.model, config.slope_rad);
    let sim = SimRobot::new(ground_sim(config.model.clone(), config.slope_rad, initial))
        .map_err(|e| fail(TrialError::World(e)))?;
    let mut robot =
        Testbed::with_sensors(sim, config.sensing.over_the_bus(), sensors).map_err(fail)?;
    let placement = PolicyOnly::new(policy, config.learner.action_range_rad());
    let mut controller = Controller::new(config.controller, placement);
    walk::run_trial(
        robot.plant(),
        &mut controller,
        config.initial_step.trial_start(),
        max_duration_s,
        |_| {},
    )
    .map_err(fail)
}
