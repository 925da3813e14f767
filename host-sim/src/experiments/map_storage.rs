//! Learning runs over a learner whose Poincaré map keeps its fields in any storage
//! ([`footfall_firmware::rfwr::FieldStorage`]): the dense map of `learn`, or a sparse map of a
//! fixed pool, as a board with less memory runs it.
//!
//! [`MapRun`] runs the trials of a seed as [`super::learn::SeedRun`] learns them: the same robot
//! per trial (the envelope's draw, or the one robot put back on its initial step), the fault
//! cleared, the learner's trial count set to the run's, and [`walk::run_trial`]. It leaves out
//! what does not touch the learner (the policy checks, the stability estimate,
//! checkpoints, figures), so a seed's trials and learned models are `learn`'s bit for bit while
//! the map holds what `learn`'s does.

use footfall_firmware::controller::{Controller, Outcome};
use footfall_firmware::learner::{Learner, Models};
use footfall_firmware::rfwr::{FieldStorage, PoolUsage};

use super::learn::{LearnConfig, LearnError};
use super::walk::{self, Testbed, TrialError, ground_sim};
use crate::robot::SimRobot;

/// One trial of a [`MapRun`], as it reached the learner.
#[derive(Debug, Clone, PartialEq)]
pub struct MapTrial {
    /// The trial, from 1.
    pub trial: u32,
    /// Why it ended; `None`: the time limit.
    pub outcome: Option<Outcome>,
    /// Steps (touchdowns).
    pub steps: u32,
    /// Accumulated reward.
    pub total_reward: f32,
    /// Section states x = (d, ḋ) in m and m/s, and the action chosen there, rad.
    pub sections: Vec<([f32; 2], f32)>,
    /// The map's storage after the trial.
    pub map_usage: PoolUsage,
}

impl MapTrial {
    /// Whether the trial reached the step limit (`learn`'s success).
    pub fn succeeded(&self) -> bool {
        self.outcome == Some(Outcome::Success)
    }
}

/// A seed's learning with the map's fields in `F`.
pub struct MapRun<F: FieldStorage<4, 2>> {
    config: LearnConfig,
    seed: u64,
    robot: Testbed,
    controller: Controller<Learner<Box<Models<F>>, F>>,
    trials: Vec<MapTrial>,
}

impl<F: FieldStorage<4, 2>> MapRun<F> {
    /// A run of `seed` with `config` over `models` (reset to the run's grids).
    pub fn new(
        config: &LearnConfig,
        seed: u64,
        models: Box<Models<F>>,
    ) -> Result<Self, LearnError> {
        config.validate()?;
        let learner = Learner::new(config.learner_for(seed), models)
            .map_err(|e| LearnError::Grids(format!("{e:?}")))?;
        let initial = config.initial_step.state(&config.model, config.slope_rad);
        let fail = |source| LearnError::Trial { trial: 1, source };
        let sim = SimRobot::new(ground_sim(config.model.clone(), config.slope_rad, initial))
            .map_err(|e| fail(TrialError::World(e)))?;
        let robot = Testbed::new(sim, config.sensing, seed).map_err(fail)?;
        Ok(MapRun {
            config: config.clone(),
            seed,
            robot,
            controller: Controller::new(config.controller, learner),
            trials: Vec::new(),
        })
    }

    /// The trials so far.
    pub fn trials(&self) -> &[MapTrial] {
        &self.trials
    }

    /// The learned models so far.
    pub fn models(&self) -> &Models<F> {
        self.controller.placement().models()
    }

    /// Runs the next trial and learns from it (as [`super::learn::SeedRun::run_trial`]).
    pub fn run_trial(&mut self) -> Result<&MapTrial, LearnError> {
        let trial = self.trials.len() as u32 + 1;
        let c = &self.config;
        let fail = |source| LearnError::Trial { trial, source };
        crate::experiments::policy::robot_for_trial(c, self.seed, trial, &mut self.robot)
            .map_err(fail)?;
        self.controller.reset_fault();
        self.controller.placement_mut().set_trials(trial - 1);
        let record = walk::run_trial(
            self.robot.plant(),
            &mut self.controller,
            c.initial_step.trial_start(),
            c.max_trial_duration_s,
            |_| {},
        )
        .map_err(fail)?;
        self.trials.push(MapTrial {
            trial,
            outcome: record.outcome,
            steps: record.steps,
            total_reward: record.total_reward,
            sections: record.sections,
            map_usage: self.controller.placement().map_usage(),
        });
        Ok(self.trials.last().expect("a trial was just pushed"))
    }

    /// The acquisition trial: the first of `run` consecutive successes
    /// ([`super::learn::acquisition_trial`]'s rule).
    pub fn acquisition(&self, run: u32) -> Option<u32> {
        let run = run.max(1) as usize;
        self.trials
            .windows(run)
            .find(|w| w.iter().all(MapTrial::succeeded))
            .map(|w| w[0].trial)
    }
}
