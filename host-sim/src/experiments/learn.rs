//! Learning to walk (Section IV-A): `footfall-sim learn`.
//!
//! The 5-link robot starts every trial from the manual initial step ([`InitialStep`]) and walks
//! with the firmware controller and its learner in lockstep with the simulator. A trial ends
//! after 50 steps (a success) or a fall; between trials the robot is put back and a latched fault
//! cleared, as an operator would. The learner keeps its models across trials: the Poincaré map
//! (eq. 7), the value function (eqs. 9–12) and the policy (eqs. 13–15), exploring with
//! σ = (100 − N)/100 + 0.1 (eq. 14).
//!
//! ```text
//! SeedRun::new ─► run_trial ─► run_trial ─► … ─► SeedResult
//!                  │ reset robot, clear fault, reseed exploration for trial N
//!                  │ walk::run_trial (≤ 50 steps or a fall)
//!                  │ TrialSummary: reward, steps, outcome, |λ(J)| of eq. (21)
//!                  │ PolicyCheck: A(x) walked without noise; kept if it walks (BoardPolicy)
//!                  └ save_checkpoint: trials-<seed>.json, then policy-<seed>.bin (atomic)
//! ```
//!
//! One run per seed; [`run`] runs the seeds in parallel and writes to the output directory:
//! `summary.json` ([`Summary`]), `policy-<seed>.bin` (the parameter blob with every model, so
//! learning can go on), `policy-<seed>.fflp` (the policy alone, for a board: the newest that
//! walked without noise, [`BoardPolicy`]), `trials-<seed>.json` (the checkpoint's trial
//! records, with the newest kept policies) and the figures of [`super::plots`]. Run again with the same directory, a run goes on from the last finished
//! trial of each seed; because the exploration noise of trial N is seeded from (seed, N), a
//! resumed run is bit-identical to one that was never interrupted.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex};
use std::time::Instant;

use anyhow::Context as _;
use footfall_firmware::controller::{Controller, ControllerConfig, Outcome};
use footfall_firmware::estimator::{Estimation, EstimatorConfig};
use footfall_firmware::learner::{Learner, LearnerConfig, Models, Policy, PolicyOnly};
use footfall_firmware::oscillator::OscillatorState;
use footfall_firmware::params::{self, Contents, ParamsError, Snapshot, Target};
use footfall_firmware::profile::{
    FingerprintMismatch, LoadError, Profile, ProfileName, TRIAL_TIME_LIMIT_S,
};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use super::plots;
use super::stability::{self, StabilityEstimate};
use super::walk::{self, InitialStep, Sensing, Testbed, TrialError, ground_sim};
use crate::envelope::{Envelope, Resample, Variation};
use crate::model::RobotModel;
use crate::robot::{SensorConfig, SimRobot};

/// Consecutive successful trials that make walking "acquired": 10 (docs/choices.md, "Learning on this plant").
pub const ACQUISITION_RUN: u32 = 10;
/// Trials whose stick figures are kept for Fig. 8: before learning, and after 30 trials.
pub const FIGURE_TRIALS: [u32; 2] = [1, 31];
/// The part of a trial kept for stick figures, s: a few steps, as the paper's Fig. 8 shows.
pub const FIGURE_WINDOW_S: f64 = 4.0;
/// Ticks (1 ms) between kept frames: 10 ms, fine enough for figures every 0.1 s.
pub const FRAME_INTERVAL_TICKS: u32 = 10;
/// How long the learned policy walks without exploration for Figs. 8 (bottom) and 9, s.
pub const POLICY_WALK_S: f64 = 6.0;
/// The version of `trials-<seed>.json` this code reads and writes.
pub const CHECKPOINT_FORMAT: u32 = 2;
/// The version of `summary.json`.
pub const SUMMARY_FORMAT: u32 = 2;
/// The noise seed of a policy's checks and walks under [`Sensing::Noisy`] (a learning run's
/// trials draw theirs from the run's seed).
pub const CHECK_NOISE_SEED: u64 = 0;

/// Why learning could not run or be saved.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A setting is out of range.
    #[error("{0}")]
    Config(String),
    /// A trial could not run (the simulation refused a state or diverged).
    #[error("trial {trial}: {source}")]
    Trial {
        /// The trial, from 1.
        trial: u32,
        /// What went wrong.
        source: TrialError,
    },
    /// The learner's grids are invalid.
    #[error("learner grids: {0}")]
    Grids(String),
    /// A parameter blob could not be written or read.
    #[error("{path}: {source}")]
    Params {
        /// The blob.
        path: PathBuf,
        /// Why.
        source: ParamsError,
    },
    /// A parameter blob is sound but was learned with another configuration.
    #[error("{path}: blob learned for another configuration: {source}")]
    Profile {
        /// The blob.
        path: PathBuf,
        /// Which configuration it was learned with, and what differs.
        source: FingerprintMismatch,
    },
    /// A file could not be written or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A checkpoint does not fit this run.
    #[error("{path}: {reason}")]
    Checkpoint {
        /// The checkpoint file.
        path: PathBuf,
        /// Why it cannot be resumed.
        reason: String,
    },
}

impl LearnError {
    /// The error of a blob at `path` that [`Profile::decode`] refused.
    pub fn of_load(path: PathBuf, e: LoadError) -> LearnError {
        match e {
            LoadError::Params(source) => LearnError::Params { path, source },
            LoadError::Profile(source) => LearnError::Profile { path, source },
            LoadError::Grid(e) => LearnError::Grids(format!("{e:?}")),
        }
    }
}

/// The servo gain scale, exploration and value/policy prior of the learning experiment: the
/// `learning` profile's ([`footfall_firmware::profile`], where they live once for every program).
pub use footfall_firmware::profile::{
    LEARNING_EXPLORATION as EXPLORATION, LEARNING_GAIN_SCALE as SERVO_GAIN_SCALE,
    LEARNING_VALUE_POLICY_P_INIT as VALUE_POLICY_P_INIT,
};

/// Everything a learning run depends on. [`LearnConfig::section_iv_a`] (the default) is
/// Section IV-A as this project runs it; [`LearnConfig::as_printed`] with the paper's printed
/// gains and exploration.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnConfig {
    /// The profile the controller and learner come from (for blob messages and `--profile`).
    pub profile: ProfileName,
    /// The servo gain scale over the paper's gains.
    pub servo_gain_scale: f32,
    /// The robot (it must have knees).
    pub model: RobotModel,
    /// Ground slope, rad, positive downhill in +x.
    pub slope_rad: f64,
    /// The controller: oscillator (ω = 8 rad/s fixed), Table III, servo, gait (50 steps a trial).
    pub controller: ControllerConfig,
    /// The learner; its `seed` is replaced by each run's seed.
    pub learner: LearnerConfig,
    /// The manual initial step of every trial.
    pub initial_step: InitialStep,
    /// How the controller reads the robot: through the bus, as on the robot (the default), from
    /// worse drives, or ideally.
    pub sensing: Sensing,
    /// A trial that neither falls nor reaches the step limit stops after this much simulated
    /// time, s, in whole control periods ([`TRIAL_TIME_LIMIT_S`], 60 s: three times the 20 s
    /// that 50 steps take at T = 0.79 s).
    pub max_trial_duration_s: f64,
    /// The robots learned across: each trial (or each seed) on a robot drawn from these ranges
    /// of sensing and body ([`Envelope::default_envelope`] by default; [`Envelope::none`]: the
    /// one robot of `model`, `slope_rad` and `sensing`).
    pub envelope: Envelope,
}

impl LearnConfig {
    /// Section IV-A: the 5-link robot of Table II on flat ground, ω = 8 rad/s, the `learning`
    /// profile (the paper's learner with [`SERVO_GAIN_SCALE`], [`EXPLORATION`] and
    /// [`VALUE_POLICY_P_INIT`]).
    pub fn section_iv_a() -> Self {
        Self::of_profile(Profile::learning())
    }

    /// Section IV-A with the paper's printed servo gains (k = 2, stance knee 8, b = 0.05) and
    /// exploration (σ = (100 − N)/100 + 0.1), and the firmware's defaults for what the paper
    /// leaves open: the `as-printed` profile. No seed learns to walk with it here
    /// (docs/choices.md).
    pub fn as_printed() -> Self {
        Self::of_profile(Profile::as_printed())
    }

    /// Section IV-A with `profile`'s controller and learner.
    pub fn of_profile(profile: Profile) -> Self {
        LearnConfig {
            profile: profile.name,
            servo_gain_scale: profile.servo_gain_scale,
            model: RobotModel::five_link(),
            slope_rad: 0.0,
            controller: profile.controller,
            learner: profile.learner,
            initial_step: InitialStep::default(),
            sensing: Sensing::default(),
            max_trial_duration_s: f64::from(TRIAL_TIME_LIMIT_S),
            envelope: Envelope::default_envelope(),
        }
    }

    /// The profile this configuration runs: what a blob it writes must be run with.
    pub fn as_profile(&self) -> Profile {
        Profile {
            name: self.profile,
            servo_gain_scale: self.servo_gain_scale,
            controller: self.controller,
            learner: self.learner,
        }
    }

    /// This configuration with the paper's servo gains × `scale` (`--servo-gain-scale`), or why
    /// `scale` will not do.
    pub fn with_servo_gain_scale(self, scale: f32) -> Result<Self, LearnError> {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(LearnError::Config(format!(
                "--servo-gain-scale {scale}: must be a number > 0"
            )));
        }
        let profile = self.as_profile().with_servo_gain_scale(scale);
        Ok(LearnConfig {
            servo_gain_scale: scale,
            controller: profile.controller,
            ..self
        })
    }

    /// This configuration on another robot and slope: the controller takes the robot's link
    /// lengths and torque limits.
    pub fn on(self, model: RobotModel, slope_rad: f64) -> Result<Self, LearnError> {
        let geometry = stability::five_link_controller(&model)
            .map_err(|e| LearnError::Config(e.to_string()))?
            .geometry;
        let limits = model.torque_limits_nm();
        let mut config = LearnConfig {
            model,
            slope_rad,
            ..self
        };
        config.controller.geometry = geometry;
        // The servo saturates where this robot's motors do.
        config.controller.servo.torque_limit_nm = limits;
        config.validate()?;
        Ok(config)
    }

    /// Checks the settings that the firmware and the simulator do not check themselves.
    pub fn validate(&self) -> Result<(), LearnError> {
        // Steeper than 20° the boom's robot cannot stand on its initial step at all.
        if !(self.slope_rad.is_finite() && self.slope_rad.abs() <= 20f64.to_radians()) {
            return Err(LearnError::Config(format!(
                "slope {:.2}°: must be a number of degrees in [-20, 20]",
                self.slope_rad.to_degrees()
            )));
        }
        if !(self.max_trial_duration_s.is_finite() && self.max_trial_duration_s > 0.0) {
            return Err(LearnError::Config(format!(
                "trial time limit {} s: must be > 0",
                self.max_trial_duration_s
            )));
        }
        if self.model.legs.shin.is_none() {
            return Err(LearnError::Config(format!(
                "robot `{}` has no knees: foot placement is learned on a robot with knees",
                self.model.name
            )));
        }
        Ok(())
    }

    /// The learner of the run with `seed`: [`LearnerConfig::with_run_seed`], as
    /// `footfall-controller --learn --seed` has it (the seed mixed by SplitMix64, so that small
    /// seeds do not collide under the learner's per-trial `seed ^ trial`).
    pub fn learner_for(&self, seed: u64) -> LearnerConfig {
        self.learner.with_run_seed(seed)
    }

    /// A hash of every setting (seed aside), to tell whether a checkpoint belongs to this run.
    pub fn identity(&self) -> String {
        let learner = LearnerConfig {
            seed: 0,
            ..self.learner
        };
        let mut text = format!(
            "{:?}|{:?}|{:?}|{:?}|{:?}|{:?}",
            self.model,
            self.slope_rad.to_bits(),
            self.controller,
            learner,
            self.initial_step,
            self.max_trial_duration_s.to_bits()
        );
        // Ideal sensing adds nothing, so checkpoints from before the option still resume; the
        // others add their drive model, so a change of it starts afresh.
        if self.sensing != Sensing::Ideal {
            text.push_str(&format!(
                "|{:?}|{:?}",
                self.sensing,
                self.sensing.sensors(0)
            ));
        }
        // The one robot adds nothing, so checkpoints learned on it still resume.
        if !self.envelope.is_none() {
            text.push_str(&format!("|{:?}", self.envelope));
        }
        format!("{:016x}", IDENTITY_CRC.checksum(text.as_bytes()))
    }

    /// The blob fingerprint of this configuration.
    pub fn fingerprint(&self) -> u32 {
        params::fingerprint(&self.controller, &self.learner)
    }
}

impl Default for LearnConfig {
    fn default() -> Self {
        Self::section_iv_a()
    }
}

/// The checksum behind [`LearnConfig::identity`].
const IDENTITY_CRC: crc::Crc<u64> = crc::Crc::<u64>::new(&crc::CRC_64_XZ);

/// How a trial ended.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrialOutcome {
    /// 50 steps: a successful trial.
    Success,
    /// The hip went below 0.35 m.
    Fell,
    /// The safety gate latched a fault, named as `FaultCode` names it (`JointLimit`, …); the
    /// learner took it as a fall.
    Fault(String),
    /// Neither within the trial's time limit.
    TimeLimit,
}

impl TrialOutcome {
    fn from_record(outcome: Option<Outcome>) -> Self {
        match outcome {
            Some(Outcome::Success) => TrialOutcome::Success,
            Some(Outcome::Fell) => TrialOutcome::Fell,
            Some(Outcome::Fault(code)) => TrialOutcome::Fault(format!("{code:?}")),
            Some(Outcome::Stopped) | None => TrialOutcome::TimeLimit,
        }
    }
}

/// One trial of a learning run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialSummary {
    /// The trial number N, from 1.
    pub trial: u32,
    /// Accumulated reward (0.1 per half cycle, −1 for a fall).
    pub reward: f32,
    /// Steps (touchdowns).
    pub steps: u32,
    /// How it ended.
    pub outcome: TrialOutcome,
    /// Simulated duration, s (whole milliseconds).
    pub duration_s: f64,
    /// How far the hip moved forward, m (whole millimetres): tells walking from marching on
    /// the spot.
    #[serde(default)]
    pub distance_m: f64,
    /// Poincaré sections crossed.
    pub sections: u32,
    /// The exploration σ of eq. (14) in this trial, rad.
    pub exploration_std_rad: f32,
    /// |λ| of eq. (21) after the trial ([`stability::estimate_near`]); `None` where the learned
    /// models could not be evaluated near the trial's states.
    pub stability: Option<StabilityEstimate>,
    /// The policy A(x) as the trial left it, walked once without exploration or learning: what
    /// a board flashed with it after this trial would do.
    pub policy: PolicyCheck,
    /// The robot of this trial, drawn from the envelope (`None`: the one robot).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<Variation>,
}

impl TrialSummary {
    /// Whether the trial reached the step limit.
    pub fn succeeded(&self) -> bool {
        self.outcome == TrialOutcome::Success
    }
}

/// The robot's coordinates at one moment, for stick figures and joint plots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameSample {
    /// Time since the trial started, ms.
    pub t_ms: u32,
    /// Coordinates in state order (x, z, joint angles), m and rad.
    pub q: Vec<f32>,
}

impl FrameSample {
    /// The robot's true coordinates at `t_ms` into the trial.
    pub fn of(robot: &SimRobot, t_ms: u32) -> FrameSample {
        let dof = robot.world().model().dof();
        FrameSample {
            t_ms,
            q: robot.world().state().q[..dof]
                .iter()
                .map(|v| *v as f32)
                .collect(),
        }
    }
}

/// The kept frames of one trial ([`FIGURE_TRIALS`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialFrames {
    /// The trial.
    pub trial: u32,
    /// Its first [`FIGURE_WINDOW_S`], every [`FRAME_INTERVAL_TICKS`] ms.
    pub frames: Vec<FrameSample>,
}

/// The first trial that succeeded.
pub fn first_success(trials: &[TrialSummary]) -> Option<u32> {
    trials.iter().find(|t| t.succeeded()).map(|t| t.trial)
}

/// The acquisition trial: the first trial from which `run` consecutive trials succeed.
pub fn acquisition_trial(trials: &[TrialSummary], run: u32) -> Option<u32> {
    let run = run.max(1) as usize;
    trials
        .windows(run)
        .find(|w| w.iter().all(TrialSummary::succeeded))
        .map(|w| w[0].trial)
}

/// One seed's learning, trial by trial.
pub struct SeedRun {
    config: LearnConfig,
    seed: u64,
    robot: Testbed,
    controller: Controller<Learner<Box<Models>>>,
    trials: Vec<TrialSummary>,
    frames: Vec<TrialFrames>,
    wall_s: f64,
    // The newest policies that walked their check, oldest first ([`KEPT_POLICIES`]).
    kept: Vec<KeptPolicy>,
    // The last trial's sections: x = (d, ḋ) and θ_act.
    last_sections: Vec<([f32; 2], f32)>,
}

/// How many of the newest walking policies a checkpoint holds: two, because its records may be
/// one trial ahead of its blob, and the newest kept policy may be of that trial.
const KEPT_POLICIES: usize = 2;

/// A policy that walked its check, as `policy-<seed>.fflp` holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct KeptPolicy {
    // The trial it was learned in.
    trial: u32,
    // The blob of the policy alone.
    #[serde(with = "hex")]
    blob: Vec<u8>,
}

/// What one seed learned.
pub struct SeedResult {
    /// The seed.
    pub seed: u64,
    /// Every trial.
    pub trials: Vec<TrialSummary>,
    /// The first successful trial.
    pub first_success: Option<u32>,
    /// The first trial of [`ACQUISITION_RUN`] consecutive successes.
    pub acquisition: Option<u32>,
    /// The learned models.
    pub models: Box<Models>,
    /// The oscillator's state at the end.
    pub oscillator: OscillatorState,
    /// Frames of the [`FIGURE_TRIALS`].
    pub frames: Vec<TrialFrames>,
    /// Wall time spent learning, s (over all resumed runs).
    pub wall_s: f64,
    /// The policy for a board, `policy-<seed>.fflp` ([`BoardPolicy`]).
    pub board_policy: BoardPolicy,
    /// Its blob: the policy alone.
    pub board_blob: Vec<u8>,
}

/// The policy `learn` writes for a board: the newest that walked its [`PolicyCheck`], which is
/// the final one unless learning has since lost the walk (the policy keeps moving with every
/// transition, α constant); the final one if none walked.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BoardPolicy {
    /// The trial after which it was learned.
    pub trial: u32,
    /// Its walk without exploration.
    pub check: PolicyCheck,
}

/// A policy A(x) walked without exploration or learning from the initial step, up to the
/// trial's step limit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PolicyCheck {
    /// Steps taken.
    pub steps: u32,
    /// It reached the step limit without a fall.
    pub walks: bool,
    /// How far the hip moved forward, m.
    pub distance_m: f64,
}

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

impl SeedResult {
    /// The blob of what was learned with `config`, holding `contents`.
    pub fn encode(&self, config: &LearnConfig, contents: Contents) -> Result<Vec<u8>, ParamsError> {
        encode_models(
            config,
            &self.models,
            self.oscillator,
            self.trials.len() as u32,
            contents,
        )
    }
}

// The blob of `models` after `trials` trials with `config`.
fn encode_models(
    config: &LearnConfig,
    models: &Models,
    oscillator: OscillatorState,
    trials: u32,
    contents: Contents,
) -> Result<Vec<u8>, ParamsError> {
    let mut blob = vec![0u8; params::max_encoded_len(contents)];
    let len = params::encode(
        &Snapshot {
            models,
            contents,
            oscillator,
            trials,
            fingerprint: config.fingerprint(),
        },
        &mut blob,
    )?;
    blob.truncate(len);
    Ok(blob)
}

impl SeedRun {
    /// A run with fresh models.
    pub fn new(config: &LearnConfig, seed: u64) -> Result<Self, LearnError> {
        config.validate()?;
        let learner = config.learner_for(seed);
        let models =
            Models::new_boxed(&learner).map_err(|e| LearnError::Grids(format!("{e:?}")))?;
        let learner =
            Learner::new(learner, models).map_err(|e| LearnError::Grids(format!("{e:?}")))?;
        Self::with_learner(
            config,
            seed,
            learner,
            Vec::new(),
            Vec::new(),
            0.0,
            Vec::new(),
        )
    }

    fn with_learner(
        config: &LearnConfig,
        seed: u64,
        learner: Learner<Box<Models>>,
        trials: Vec<TrialSummary>,
        frames: Vec<TrialFrames>,
        wall_s: f64,
        kept: Vec<KeptPolicy>,
    ) -> Result<Self, LearnError> {
        let initial = config.initial_step.state(&config.model, config.slope_rad);
        let fail = |source| LearnError::Trial {
            trial: trials.len() as u32 + 1,
            source,
        };
        let sim = SimRobot::new(ground_sim(config.model.clone(), config.slope_rad, initial))
            .map_err(|e| fail(TrialError::World(e)))?;
        let robot = Testbed::new(sim, config.sensing, seed).map_err(fail)?;
        Ok(SeedRun {
            config: config.clone(),
            seed,
            robot,
            controller: Controller::new(config.controller, learner),
            trials,
            frames,
            wall_s,
            kept,
            last_sections: Vec::new(),
        })
    }

    /// The seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Trials finished.
    pub fn trials_done(&self) -> u32 {
        self.trials.len() as u32
    }

    /// The trials so far.
    pub fn trials(&self) -> &[TrialSummary] {
        &self.trials
    }

    /// The learned models so far.
    pub fn models(&self) -> &Models {
        self.controller.placement().models()
    }

    /// The Poincaré sections of the last trial run (none before the first, or after a resume):
    /// x = (d, ḋ) in m and m/s, and the θ_act chosen there, rad.
    pub fn last_sections(&self) -> &[([f32; 2], f32)] {
        &self.last_sections
    }

    /// Runs the next trial and learns from it.
    pub fn run_trial(&mut self) -> Result<&TrialSummary, LearnError> {
        let started = Instant::now();
        let trial = self.trials_done() + 1;
        let c = &self.config;
        let fail = |source| LearnError::Trial { trial, source };
        let mut drawn = None;
        if c.envelope.is_none() {
            self.robot
                .reset(c.initial_step.state(&c.model, c.slope_rad))
                .map_err(fail)?;
        } else {
            // A robot drawn from the envelope, standing on its initial step: per trial, or the
            // seed's one robot.
            let index = match c.envelope.resample {
                Resample::Trial => u64::from(trial - 1),
                Resample::Seed => 0,
            };
            let variation = c.envelope.sample(self.seed, index);
            let (sim, sensors) = varied_sim(c, &variation, c.sensing.sensors(self.seed ^ index))
                .map_err(|e| fail(TrialError::World(e)))?;
            self.robot =
                Testbed::with_sensors(sim, c.sensing.over_the_bus(), sensors).map_err(fail)?;
            drawn = Some(variation);
        }
        self.controller.reset_fault();
        // The learner's trial count is the run's (it draws trial N's noise from (seed, N − 1)).
        self.controller.placement_mut().set_trials(trial - 1);

        let keep = FIGURE_TRIALS.contains(&trial);
        let sample = FrameSample::of;
        let mut frames = Vec::new();
        if keep {
            frames.push(sample(self.robot.sim(), 0));
        }
        let window_ticks = (FIGURE_WINDOW_S * 1000.0) as u32;
        let mut tick = 0u32;
        let record = walk::run_trial(
            self.robot.plant(),
            &mut self.controller,
            c.initial_step.trial_start(),
            c.max_trial_duration_s,
            |view| {
                tick += 1;
                if keep && tick <= window_ticks && tick.is_multiple_of(FRAME_INTERVAL_TICKS) {
                    frames.push(sample(view.robot, tick));
                }
            },
        )
        .map_err(fail)?;

        let learner = self.controller.placement();
        let policy = PolicyCheck::of(c, &learner.models().policy)?;
        if policy.walks {
            let blob = self.policy_blob(trial)?;
            if self.kept.len() == KEPT_POLICIES {
                self.kept.remove(0);
            }
            self.kept.push(KeptPolicy { trial, blob });
        }
        let states: Vec<[f32; 2]> = record.sections.iter().map(|(x, _)| *x).collect();
        let summary = TrialSummary {
            trial,
            reward: record.total_reward,
            steps: record.steps,
            outcome: TrialOutcome::from_record(record.outcome),
            // Whole ticks: the JSON round trip of a short decimal is exact.
            duration_s: (record.duration_s * 1000.0).round() / 1000.0,
            distance_m: (record.distance_m * 1000.0).round() / 1000.0,
            sections: record.sections.len() as u32,
            exploration_std_rad: learner.config().exploration.std_rad(trial),
            stability: stability::estimate_near(learner.models(), learner.config(), &states),
            policy,
            robot: drawn,
        };
        if keep {
            self.frames.push(TrialFrames { trial, frames });
        }
        self.last_sections = record.sections;
        self.trials.push(summary);
        self.wall_s += started.elapsed().as_secs_f64();
        Ok(self.trials.last().expect("a trial was just pushed"))
    }

    /// The blob of everything learned so far: every model, so that learning can go on.
    pub fn encode(&self) -> Result<Vec<u8>, ParamsError> {
        encode_models(
            &self.config,
            self.models(),
            self.controller.oscillator().state(),
            self.trials_done(),
            Contents::ALL,
        )
    }

    /// The checkpoint of the run so far, ready to write.
    pub fn checkpoint(&self) -> Result<CheckpointData, LearnError> {
        let records = Checkpoint {
            format: CHECKPOINT_FORMAT,
            seed: self.seed,
            config: self.config.identity(),
            trials: self.trials.clone(),
            frames: self.frames.clone(),
            wall_s: self.wall_s,
            kept: self.kept.clone(),
        };
        // Serialising plain numbers and strings into JSON cannot fail.
        let records = serde_json::to_vec(&records).unwrap_or_default();
        let blob = self.encode().map_err(|source| LearnError::Params {
            path: PathBuf::from(format!("policy-{}.bin", self.seed)),
            source,
        })?;
        Ok(CheckpointData {
            seed: self.seed,
            trials: self.trials_done(),
            records,
            blob,
        })
    }

    /// Writes the checkpoint to `dir` now ([`CheckpointData::write`]).
    pub fn save_checkpoint(&self, dir: &Path) -> Result<(), LearnError> {
        self.checkpoint()?.write(dir)
    }

    /// The run of `seed` checkpointed in `dir`, or `None` if `dir` holds none. A checkpoint of
    /// another configuration, a corrupt file or records that fall short of the blob are errors
    /// that name the file; nothing is changed.
    pub fn resume(config: &LearnConfig, seed: u64, dir: &Path) -> Result<Option<Self>, LearnError> {
        let records_path = records_path(dir, seed);
        let blob_path = policy_path(dir, seed);
        // A write a kill interrupted was never renamed into place, so is never read here.
        let records = match std::fs::read(&records_path) {
            Ok(bytes) => bytes,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                if blob_path.exists() {
                    return Err(LearnError::Checkpoint {
                        path: blob_path,
                        reason: format!(
                            "a policy without its trial records ({}): not a checkpoint of `learn`; use another --out",
                            records_path.display()
                        ),
                    });
                }
                return Ok(None);
            }
            Err(source) => {
                return Err(LearnError::Io {
                    path: records_path,
                    source,
                });
            }
        };
        let bad = |reason: String| LearnError::Checkpoint {
            path: records_path.clone(),
            reason,
        };
        let mut records: Checkpoint = serde_json::from_slice(&records)
            .map_err(|e| {
                bad(format!(
                    "not a trial record file of this version ({e}); an older version's run cannot go on: use another --out or delete the directory"
                ))
            })?;
        if records.format != CHECKPOINT_FORMAT || records.seed != seed {
            return Err(bad(format!(
                "format {} of seed {}, expected format {CHECKPOINT_FORMAT} of seed {seed}; use another --out or delete the directory",
                records.format, records.seed
            )));
        }
        if records.config != config.identity() {
            return Err(bad(
                "learned with other settings (robot, slope or controller/learner defaults differ); use another --out or delete the directory"
                    .into(),
            ));
        }
        let blob = match std::fs::read(&blob_path) {
            Ok(blob) => blob,
            // Killed after the first records but before the first blob.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => {
                return Err(LearnError::Io {
                    path: blob_path,
                    source,
                });
            }
        };
        let learner = config.learner_for(seed);
        let mut models =
            Models::new_boxed(&learner).map_err(|e| LearnError::Grids(format!("{e:?}")))?;
        let loaded = config
            .as_profile()
            .decode(&blob, Target::Models(&mut models))
            .map_err(|e| LearnError::of_load(blob_path.clone(), e))?;
        let done = loaded.trials as usize;
        if records.trials.len() < done {
            return Err(bad(format!(
                "{} trial records for a policy of {done} trials",
                records.trials.len()
            )));
        }
        records.trials.truncate(done);
        records.frames.retain(|f| f.trial as usize <= done);
        if records
            .trials
            .iter()
            .enumerate()
            .any(|(i, t)| t.trial as usize != i + 1)
        {
            return Err(bad("trial records out of order".into()));
        }
        // A kept policy of the trial the blob does not hold yet is dropped with it.
        records.kept.retain(|k| k.trial as usize <= done);
        for k in &records.kept {
            let walked = (k.trial as usize)
                .checked_sub(1)
                .and_then(|i| records.trials.get(i))
                .is_some_and(|t| t.policy.walks);
            let header = params::decode(&k.blob, config.fingerprint(), Target::None)
                .map_err(|e| bad(format!("the kept policy of trial {}: {e}", k.trial)))?;
            if !walked || header.trials != k.trial || header.contents != Contents::POLICY {
                return Err(bad(format!(
                    "the kept policy of trial {} is not one that walked in that trial",
                    k.trial
                )));
            }
        }
        let mut learner = Learner::resume(learner, models, loaded.trials);
        learner.set_trials(loaded.trials);
        let mut run = Self::with_learner(
            config,
            seed,
            learner,
            records.trials,
            records.frames,
            records.wall_s,
            records.kept,
        )?;
        run.controller
            .oscillator_mut()
            .set_state(loaded.oscillator)
            .map_err(|_| LearnError::Params {
                path: blob_path,
                source: ParamsError::InvalidValue,
            })?;
        Ok(Some(run))
    }

    /// What was learned.
    pub fn into_result(self) -> Result<SeedResult, LearnError> {
        let (board_policy, board_blob) = self.board_policy()?;
        let oscillator = self.controller.oscillator().state();
        let first_success = first_success(&self.trials);
        let acquisition = acquisition_trial(&self.trials, ACQUISITION_RUN);
        // The models leave the learner by cloning its 800 KB once: the learner owns its box.
        let models = Box::new(self.controller.placement().models().clone());
        Ok(SeedResult {
            seed: self.seed,
            trials: self.trials,
            first_success,
            acquisition,
            models,
            oscillator,
            frames: self.frames,
            wall_s: self.wall_s,
            board_policy,
            board_blob,
        })
    }

    // The blob of the policy alone as it is now, after `trials` trials.
    fn policy_blob(&self, trials: u32) -> Result<Vec<u8>, LearnError> {
        encode_models(
            &self.config,
            self.models(),
            self.controller.oscillator().state(),
            trials,
            Contents::POLICY,
        )
        .map_err(|source| LearnError::Params {
            path: board_policy_path(Path::new(""), self.seed),
            source,
        })
    }

    /// The policy for a board so far ([`BoardPolicy`]) and its blob.
    pub fn board_policy(&self) -> Result<(BoardPolicy, Vec<u8>), LearnError> {
        let newest = self.kept.last().and_then(|k| {
            let trial = self.trials.get(k.trial as usize - 1)?;
            Some((
                BoardPolicy {
                    trial: k.trial,
                    check: trial.policy,
                },
                k.blob.clone(),
            ))
        });
        if let Some(kept) = newest {
            return Ok(kept);
        }
        let check = match self.trials.last() {
            Some(t) => t.policy,
            None => PolicyCheck::of(&self.config, &self.models().policy)?,
        };
        let blob = self.policy_blob(self.trials_done())?;
        Ok((
            BoardPolicy {
                trial: self.trials_done(),
                check,
            },
            blob,
        ))
    }
}

/// One seed's checkpoint after some trials: its records and its blob, serialised.
#[derive(Debug, Clone)]
pub struct CheckpointData {
    /// The seed.
    pub seed: u64,
    /// Trials it holds.
    pub trials: u32,
    /// `trials-<seed>.json`.
    pub records: Vec<u8>,
    /// `policy-<seed>.bin`.
    pub blob: Vec<u8>,
}

impl CheckpointData {
    /// Writes the trial records (`trials-<seed>.json`), then the blob (`policy-<seed>.bin`),
    /// each to a temporary file renamed into place. A run killed between the two leaves records
    /// one trial ahead of the blob, which [`SeedRun::resume`] drops.
    pub fn write(&self, dir: &Path) -> Result<(), LearnError> {
        write_atomic(&records_path(dir, self.seed), &self.records)?;
        write_atomic(&policy_path(dir, self.seed), &self.blob)
    }
}

/// Writes checkpoints off the learning threads. Measured on this machine: a checkpoint takes
/// ~6 ms of CPU to encode (mostly the blob's CRC over 790 KB) and 10–20 ms of disk (two
/// renames), longer than a falling trial (~2 ms). So a seed hands over a checkpoint after a
/// trial only while none of its own is being written or waiting; on disk it trails the last
/// finished trial by at most one write.
pub struct CheckpointWriter {
    dir: PathBuf,
    state: Mutex<WriterState>,
    changed: Condvar,
}

#[derive(Default)]
struct WriterState {
    // The newest checkpoint per seed not yet taken by the writer.
    pending: BTreeMap<u64, CheckpointData>,
    // The seed being written.
    writing: Option<u64>,
    // Trials on disk per seed.
    written: BTreeMap<u64, u32>,
    error: Option<String>,
    closed: bool,
}

impl CheckpointWriter {
    /// A writer into `dir`; run [`CheckpointWriter::run`] on a thread of its own.
    pub fn new(dir: &Path) -> Self {
        CheckpointWriter {
            dir: dir.to_path_buf(),
            state: Mutex::new(WriterState::default()),
            changed: Condvar::new(),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, WriterState> {
        // A panic elsewhere while holding the lock leaves plain data behind: go on with it.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Whether a checkpoint of `seed` is being written or waiting: a newer one can wait too.
    pub fn is_busy(&self, seed: u64) -> bool {
        let state = self.lock();
        state.writing == Some(seed) || state.pending.contains_key(&seed)
    }

    /// Queues `data`, replacing a waiting checkpoint of its seed. Fails if an earlier write did.
    pub fn submit(&self, data: CheckpointData) -> Result<(), LearnError> {
        let mut state = self.lock();
        if let Some(e) = &state.error {
            return Err(LearnError::Checkpoint {
                path: self.dir.clone(),
                reason: e.clone(),
            });
        }
        state.pending.insert(data.seed, data);
        self.changed.notify_all();
        Ok(())
    }

    /// Waits until `trials` trials of `seed` are on disk (or a write failed).
    pub fn flush(&self, seed: u64, trials: u32) -> Result<(), LearnError> {
        let mut state = self.lock();
        loop {
            if let Some(e) = &state.error {
                return Err(LearnError::Checkpoint {
                    path: self.dir.clone(),
                    reason: e.clone(),
                });
            }
            if state.written.get(&seed).is_some_and(|&n| n >= trials) {
                return Ok(());
            }
            state = self.changed.wait(state).unwrap_or_else(|e| e.into_inner());
        }
    }

    /// Lets [`CheckpointWriter::run`] return once nothing is waiting.
    pub fn close(&self) {
        self.lock().closed = true;
        self.changed.notify_all();
    }

    /// Writes what is submitted until closed.
    pub fn run(&self) {
        let mut state = self.lock();
        loop {
            let next = state.pending.keys().next().copied();
            match next {
                Some(seed) => {
                    let Some(data) = state.pending.remove(&seed) else {
                        continue;
                    };
                    state.writing = Some(seed);
                    drop(state);
                    let result = data.write(&self.dir);
                    state = self.lock();
                    state.writing = None;
                    match result {
                        Ok(()) => {
                            state.written.insert(data.seed, data.trials);
                        }
                        Err(e) => {
                            state.error.get_or_insert(e.to_string());
                        }
                    }
                    self.changed.notify_all();
                }
                None if state.closed => return,
                None => state = self.changed.wait(state).unwrap_or_else(|e| e.into_inner()),
            }
        }
    }
}

/// `trials-<seed>.json`: the checkpoint's trial records.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Checkpoint {
    format: u32,
    seed: u64,
    config: String,
    trials: Vec<TrialSummary>,
    frames: Vec<TrialFrames>,
    wall_s: f64,
    // The newest policies that walked, as blobs ([`KEPT_POLICIES`]).
    kept: Vec<KeptPolicy>,
}

/// `policy-<seed>.bin` in `dir`.
pub fn policy_path(dir: &Path, seed: u64) -> PathBuf {
    dir.join(format!("policy-{seed}.bin"))
}

/// `policy-<seed>.fflp` in `dir`: the learned policy alone, for a board
/// (`FOOTFALL_POLICY=… cargo run` in `firmware/boards/nucleo-f446re/`).
pub fn board_policy_path(dir: &Path, seed: u64) -> PathBuf {
    dir.join(format!("policy-{seed}.fflp"))
}

/// `trials-<seed>.json` in `dir`.
pub fn records_path(dir: &Path, seed: u64) -> PathBuf {
    dir.join(format!("trials-{seed}.json"))
}

/// Writes `bytes` to `path` whole or not at all ([`atomic_write_file`]: a temporary file in the
/// same folder, synced, renamed over `path`, the folder synced): a reader, a killed writer or a
/// power cut never leaves a half-written `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    use std::io::Write as _;
    let write = || -> std::io::Result<()> {
        let mut file = atomic_write_file::AtomicWriteFile::open(path)?;
        file.write_all(bytes)?;
        file.commit()
    };
    write().map_err(|source| LearnError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Runs `trials` trials of `seed` from fresh models, calling `on_trial` after each.
pub fn learn_seed(
    config: &LearnConfig,
    seed: u64,
    trials: u32,
    mut on_trial: impl FnMut(&TrialSummary),
) -> Result<SeedResult, LearnError> {
    let mut run = SeedRun::new(config, seed)?;
    for _ in 0..trials {
        on_trial(run.run_trial()?);
    }
    run.into_result()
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
fn walk_policy_trial(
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

// ---------------------------------------------------------------------------------------------
// summary.json

/// `summary.json`. Everything but [`Summary::wall_time`] is a function of the settings and the
/// seeds: the same run gives the same bytes. Keys are in declaration order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// [`SUMMARY_FORMAT`].
    pub format: u32,
    /// "learn".
    pub experiment: String,
    /// What was run.
    pub settings: Settings,
    /// Per seed.
    pub seeds: Vec<SeedSummary>,
    /// Over the seeds.
    pub aggregate: Aggregate,
    /// Wall times: the only field that differs between identical runs.
    pub wall_time: WallTime,
}

/// The settings of a learning run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    /// The robot's name.
    pub robot: String,
    /// Ground slope, degrees, positive downhill.
    pub slope_deg: f64,
    /// The oscillator's (fixed) frequency, rad/s.
    pub omega_rad_s: f32,
    /// The servo's stiffness at the hips, the swing knee and the stance knee, N·m/rad (the
    /// paper: 2, 2, 8).
    #[serde(default)]
    pub servo_k_nm_per_rad: [f32; 3],
    /// The exploration schedule: σ falls by `sigma_decay_rad` over the first
    /// `sigma_decay_trials` trials to `sigma_min_rad` (the paper: 1, 100, 0.1).
    #[serde(default)]
    pub sigma_decay_rad: f32,
    /// See `sigma_decay_rad`.
    #[serde(default)]
    pub sigma_decay_trials: u32,
    /// See `sigma_decay_rad`.
    #[serde(default)]
    pub sigma_min_rad: f32,
    /// The policy's learning rate α (the paper: 0.2).
    #[serde(default)]
    pub alpha: f32,
    /// The discount factor γ per half cycle.
    #[serde(default)]
    pub gamma: f32,
    /// The forward speed of the initial step, m/s.
    #[serde(default)]
    pub start_speed_m_s: f64,
    /// P₀ = p_init·I of the value function's and the policy's fields.
    #[serde(default)]
    pub value_policy_p_init: f32,
    /// How the controller read the robot (`ideal`, `bus` or `noisy`).
    #[serde(default)]
    pub sensing: Sensing,
    /// The simulated sensors of `sensing`: the drives' encoder resolution and velocity
    /// estimate, noise and extra delay (a run's trials seed the noise with the run's seed).
    #[serde(default)]
    pub sensors: Option<SensorConfig>,
    /// The robots learned across ([`LearnConfig::envelope`]; absent: the one robot).
    #[serde(default)]
    pub envelope: Envelope,
    /// The controller's state estimator (`learn --estimator`).
    #[serde(default = "kalman")]
    pub estimation: Estimation,
    /// Steps that make a successful trial.
    pub steps_per_trial: Option<u32>,
    /// Trials per seed.
    pub trials: u32,
    /// Consecutive successes that make the acquisition trial.
    pub acquisition_run: u32,
    /// [`LearnConfig::identity`].
    pub config: String,
    /// How `stability` in each trial was evaluated.
    pub stability_method: String,
}

/// One seed in `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedSummary {
    /// The seed.
    pub seed: u64,
    /// The first successful trial.
    pub first_success: Option<u32>,
    /// The first trial of [`ACQUISITION_RUN`] consecutive successes.
    pub acquisition: Option<u32>,
    /// Successful trials.
    pub successes: u32,
    /// |λ| after the last trial.
    pub final_stability: Option<StabilityEstimate>,
    /// The policy in `policy-<seed>.fflp`.
    pub board_policy: BoardPolicy,
    /// Every trial.
    pub trials: Vec<TrialSummary>,
}

/// Statistics over the seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Aggregate {
    /// Seeds that acquired walking.
    pub acquired: u32,
    /// Seeds that did not.
    pub not_acquired: Vec<u64>,
    /// Mean acquisition trial over the seeds that acquired.
    pub mean_acquisition: Option<f64>,
    /// Median acquisition trial over the seeds that acquired (mean of the middle two for an
    /// even count).
    pub median_acquisition: Option<f64>,
    /// Latest acquisition trial over the seeds that acquired.
    pub worst_acquisition: Option<u32>,
    /// Seeds whose last trial has max |λ| < 1 at a fixed point.
    pub stable_after_learning: u32,
    /// Seeds whose board policy ([`BoardPolicy`]) walks the trial's steps without exploration.
    pub board_policies_walking: u32,
    /// Seeds whose final policy, after the last trial, walks them.
    pub final_policies_walking: u32,
}

/// Wall times, s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WallTime {
    /// This invocation, from start to the summary.
    pub total_s: f64,
    /// Learning per seed, summed over resumed runs.
    pub seeds: Vec<SeedWall>,
}

/// One seed's learning wall time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedWall {
    /// The seed.
    pub seed: u64,
    /// s.
    pub learning_s: f64,
}

/// The summary of `results`, learned with `config` for `trials` trials each.
pub fn summarize(
    config: &LearnConfig,
    trials: u32,
    results: &[SeedResult],
    total_s: f64,
) -> Summary {
    let seeds: Vec<SeedSummary> = results
        .iter()
        .map(|r| SeedSummary {
            seed: r.seed,
            first_success: r.first_success,
            acquisition: r.acquisition,
            successes: r.trials.iter().filter(|t| t.succeeded()).count() as u32,
            final_stability: r.trials.last().and_then(|t| t.stability),
            board_policy: r.board_policy,
            trials: r.trials.clone(),
        })
        .collect();
    let mut acquired: Vec<u32> = seeds.iter().filter_map(|s| s.acquisition).collect();
    acquired.sort_unstable();
    let mean = (!acquired.is_empty())
        .then(|| acquired.iter().map(|&a| f64::from(a)).sum::<f64>() / acquired.len() as f64);
    let median = (!acquired.is_empty()).then(|| {
        let n = acquired.len();
        if n % 2 == 1 {
            f64::from(acquired[n / 2])
        } else {
            0.5 * (f64::from(acquired[n / 2 - 1]) + f64::from(acquired[n / 2]))
        }
    });
    Summary {
        format: SUMMARY_FORMAT,
        experiment: "learn".into(),
        settings: Settings {
            robot: config.model.name.clone(),
            slope_deg: config.slope_rad.to_degrees(),
            omega_rad_s: config.controller.oscillator.omega_init_rad_s,
            servo_k_nm_per_rad: {
                let servo = &config.controller.servo;
                [
                    servo.hip.k_nm_per_rad,
                    servo.swing_knee.k_nm_per_rad,
                    servo.stance_knee.k_nm_per_rad,
                ]
            },
            sigma_decay_rad: config.learner.exploration.decay_std_rad,
            sigma_decay_trials: config.learner.exploration.decay_trials,
            sigma_min_rad: config.learner.exploration.min_std_rad,
            alpha: config.learner.alpha,
            gamma: config.learner.gamma,
            start_speed_m_s: config.initial_step.forward_velocity_m_s,
            value_policy_p_init: config.learner.state_grid.p_init,
            sensing: config.sensing,
            sensors: Some(config.sensing.sensors(0)),
            envelope: config.envelope,
            estimation: config.controller.estimator.estimation,
            steps_per_trial: config.controller.gait.steps_per_trial,
            trials,
            acquisition_run: ACQUISITION_RUN,
            config: config.identity(),
            stability_method: "eq. (21) with the executed (clamped) action, at the fixed point of the learned map under the learned policy found by Newton from the mean section state of the trial, or else from up to 16 of its section states, if it lies within two grid steps of the trial's section states (at = fixed_point), else at that mean (at = mean_section_state); null where less than half of the map's or the policy's activation comes from trained fields".into(),
        },
        aggregate: Aggregate {
            acquired: acquired.len() as u32,
            not_acquired: seeds
                .iter()
                .filter(|s| s.acquisition.is_none())
                .map(|s| s.seed)
                .collect(),
            mean_acquisition: mean,
            median_acquisition: median,
            worst_acquisition: acquired.last().copied(),
            stable_after_learning: seeds
                .iter()
                .filter(|s| {
                    s.final_stability.is_some_and(|e| {
                        e.at == stability::EvaluatedAt::FixedPoint && e.spectral_radius() < 1.0
                    })
                })
                .count() as u32,
            board_policies_walking: seeds
                .iter()
                .filter(|s| s.board_policy.check.walks)
                .count() as u32,
            final_policies_walking: seeds
                .iter()
                .filter(|s| s.trials.last().is_some_and(|t| t.policy.walks))
                .count() as u32,
        },
        wall_time: WallTime {
            total_s,
            seeds: results
                .iter()
                .map(|r| SeedWall {
                    seed: r.seed,
                    learning_s: r.wall_s,
                })
                .collect(),
        },
        seeds,
    }
}

/// The table `learn` prints at the end.
pub fn table(summary: &Summary) -> String {
    let mut out = String::new();
    let cell = |v: Option<u32>| v.map_or("—".to_string(), |v| v.to_string());
    let _ = writeln!(
        out,
        "{:>6}  {:>13}  {:>11}  {:>9}  {:>14}  {:>17}  {:>9}",
        "seed",
        "first success",
        "acquisition",
        "successes",
        "final max |λ|",
        "board policy",
        "wall s"
    );
    for (s, w) in summary.seeds.iter().zip(&summary.wall_time.seeds) {
        let lambda = s.final_stability.map_or("—".to_string(), |e| {
            let at = match e.at {
                stability::EvaluatedAt::FixedPoint => "x*",
                stability::EvaluatedAt::MeanSectionState => "x̄",
            };
            format!("{:.3} at {at}", e.spectral_radius())
        });
        let board = &s.board_policy;
        let walks = if board.check.walks {
            format!("trial {}, {:.1} m", board.trial, board.check.distance_m)
        } else {
            format!("none; {} steps", board.check.steps)
        };
        let _ = writeln!(
            out,
            "{:>6}  {:>13}  {:>11}  {:>9}  {:>14}  {:>17}  {:>9.1}",
            s.seed,
            cell(s.first_success),
            cell(s.acquisition),
            format!("{}/{}", s.successes, s.trials.len()),
            lambda,
            walks,
            w.learning_s
        );
    }
    let a = &summary.aggregate;
    let _ = writeln!(
        out,
        "acquired: {}/{} seeds; acquisition trial mean {}, median {}, worst {}; stable (max |λ| < 1 at x*) after learning: {}; policy walks without noise: {} final, {} for a board",
        a.acquired,
        summary.seeds.len(),
        a.mean_acquisition.map_or("—".into(), |m| format!("{m:.1}")),
        a.median_acquisition
            .map_or("—".into(), |m| format!("{m:.1}")),
        cell(a.worst_acquisition),
        a.stable_after_learning,
        a.final_policies_walking,
        a.board_policies_walking
    );
    out
}

// ---------------------------------------------------------------------------------------------
// The subcommand

/// `footfall-sim learn`: Section IV-A, several seeds in parallel.
#[derive(Debug, clap::Args)]
pub struct LearnArgs {
    /// Independent learning runs (seeds seed-base, seed-base + 1, …).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    pub seeds: u32,
    /// Trials per seed.
    #[arg(long, default_value_t = 150, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    pub trials: u32,
    /// Ground slope, degrees, positive downhill.
    #[arg(
        long,
        value_name = "DEG",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub slope: f64,
    /// The robot: "five-link" or a robot file (TOML) of a robot with knees.
    #[arg(long, value_name = "FILE", default_value = "five-link")]
    pub robot: String,
    /// Output directory; a run in a directory that holds checkpoints goes on from them.
    #[arg(long, value_name = "DIR", default_value = "out/learn")]
    pub out: PathBuf,
    /// The first seed.
    #[arg(long, default_value_t = 1)]
    pub seed_base: u64,
    /// Seeds run at once [default: every seed, each on its own thread, up to 64]. Seeds differ in length
    /// (a policy that walks makes long trials), so a queue of seeds on as many threads as cores
    /// leaves the last seed alone on one core; a thread per seed lets the OS share the cores to
    /// the end (5 seeds here: 26.5 s wall against 34.0 s with 2 threads).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub threads: Option<u32>,
    /// Write summary.json and the policies but no figures.
    #[arg(long)]
    pub no_plots: bool,
    /// Skip the short robustness grid printed at the end (the board policies walked under
    /// worse sensing, heavier and lighter links and a slope; `footfall-sim robustness` walks
    /// the full grid).
    #[arg(long)]
    pub no_robustness: bool,
    /// How the controller reads the robot: `bus`, as `footfall-controller` reads `can-node`
    /// (Footfall's drives: 14-bit encoders and the velocity from their counts; the codec's
    /// resolution, the drives' readings one period old and predicted to now, the boom at
    /// 500 Hz), `noisy` (worse drives: 12-bit, 0.1 rad/s velocity noise, a period more delay),
    /// or `ideal` (the simulator's exact state, no delay; docs/choices.md, "Sensing").
    #[arg(long, value_enum, default_value_t = Sensing::Bus)]
    pub sensing: Sensing,
    /// The robots to learn across: `default` (12–14-bit encoders, 0–0.2 rad/s of velocity
    /// noise, 0–1 extra period of delay, a velocity loop of 500–2000 rad/s, each link's mass
    /// ±20 %, the ground's stiffness, damping and friction ±50 %, slopes 0–3°, a robot drawn per
    /// trial), `none` (the one robot of --robot, --slope and --sensing), or a TOML file of
    /// ranges (the `envelope.toml` `learn` writes beside summary.json is one; docs/choices.md,
    /// "Learning across an envelope").
    #[arg(long, value_name = "default|none|FILE", default_value = "default")]
    pub envelope: String,
    /// How the controller turns its readings into the state it uses: `kalman` (a filter per
    /// joint that also estimates the readings' age) or `extrapolate` (the last reading carried
    /// forward by its stamp's age).
    #[arg(long, value_enum, default_value_t = EstimatorArg::Kalman)]
    pub estimator: EstimatorArg,
    /// Start from the paper's printed servo gains and exploration schedule instead of this
    /// project's (docs/choices.md, "Learning on this plant"); the options below still apply.
    #[arg(long)]
    pub as_printed: bool,
    /// Multiply every servo stiffness of the paper's eq. (8) by this and every damping by its
    /// square root [default: 5.25; 1 with --as-printed, which cannot swing this model's legs].
    #[arg(long, value_name = "SCALE", allow_negative_numbers = true)]
    pub servo_gain_scale: Option<f32>,
    /// How much the exploration noise σ falls over the first SIGMA_DECAY_TRIALS trials, rad:
    /// σ = SIGMA_DECAY · (SIGMA_DECAY_TRIALS − N)/SIGMA_DECAY_TRIALS + SIGMA_MIN for trial N
    /// (eqs. 13–14) [default: 0.2; the paper's 1 with --as-printed].
    #[arg(long, value_name = "RAD", allow_negative_numbers = true)]
    pub sigma_decay: Option<f32>,
    /// The trials over which σ falls [default: 50; the paper's 100 with --as-printed].
    #[arg(long, value_name = "TRIALS")]
    pub sigma_decay_trials: Option<u32>,
    /// The exploration noise σ after the decay, rad [default: 0.01; the paper's 0.1 with
    /// --as-printed].
    #[arg(long, value_name = "RAD", allow_negative_numbers = true)]
    pub sigma_min: Option<f32>,
    /// The discount factor γ per half cycle (eq. 11; the paper leaves it open) [default: 0.9].
    #[arg(long, allow_negative_numbers = true)]
    pub gamma: Option<f32>,
    /// The policy's learning rate α of eq. (15) [default: the paper's 0.2]; 0 freezes the
    /// policy at its initial A(x) = 0, the baseline that shows what learning adds.
    #[arg(long, allow_negative_numbers = true)]
    pub alpha: Option<f32>,
    /// The forward speed of the manual initial step that starts every trial, m/s [default: 0.3].
    #[arg(long, value_name = "M_S")]
    pub start_speed: Option<f64>,
    /// P₀ = p_init·I of the value function's and the policy's fields [default: 10; 1e4 with
    /// --as-printed].
    #[arg(long, allow_negative_numbers = true)]
    pub p_init: Option<f32>,
}

impl LearnArgs {
    /// The configuration these arguments ask for, or what is wrong with them.
    pub fn config(&self) -> anyhow::Result<LearnConfig> {
        let model = stability::load_robot(&self.robot)?;
        let base = if self.as_printed {
            LearnConfig::as_printed()
        } else {
            LearnConfig::section_iv_a()
        };
        let mut config = base
            .on(model, self.slope.to_radians())
            .context("--slope/--robot")?;
        config.sensing = self.sensing;
        config.envelope = Envelope::from_arg(&self.envelope).context("--envelope")?;
        config.controller.estimator = match self.estimator {
            EstimatorArg::Kalman => EstimatorConfig::kalman(),
            EstimatorArg::Extrapolate => EstimatorConfig::extrapolate(),
        };
        let check = |name: &str, value: f32, ok: bool, range: &str| {
            if value.is_finite() && ok {
                Ok(value)
            } else {
                Err(anyhow::anyhow!("{name} {value}: must be a number {range}"))
            }
        };
        if let Some(scale) = self.servo_gain_scale {
            config = config.with_servo_gain_scale(scale)?;
        }
        let exploration = &mut config.learner.exploration;
        if let Some(v) = self.sigma_decay {
            exploration.decay_std_rad =
                check("--sigma-decay", v, (0.0..=10.0).contains(&v), "in [0, 10]")?;
        }
        if let Some(n) = self.sigma_decay_trials {
            exploration.decay_trials = n;
        }
        if let Some(v) = self.sigma_min {
            exploration.min_std_rad =
                check("--sigma-min", v, (0.0..=10.0).contains(&v), "in [0, 10]")?;
        }
        if let Some(v) = self.gamma {
            config.learner.gamma = check("--gamma", v, (0.0..1.0).contains(&v), "in [0, 1)")?;
        }
        if let Some(v) = self.alpha {
            config.learner.alpha = check("--alpha", v, (0.0..=10.0).contains(&v), "in [0, 10]")?;
        }
        if let Some(v) = self.start_speed {
            if !(v.is_finite() && (0.0..=2.0).contains(&v)) {
                anyhow::bail!("--start-speed {v}: must be a number of m/s in [0, 2]");
            }
            config.initial_step.forward_velocity_m_s = v;
        }
        if let Some(v) = self.p_init {
            config.learner.state_grid.p_init = check("--p-init", v, v > 0.0, "> 0")?;
        }
        config.validate()?;
        Ok(config)
    }
}

// `Settings::estimation` of a summary that does not say.
fn kalman() -> Estimation {
    Estimation::Kalman
}

impl LearnConfig {
    /// The configuration a `summary.json` of the default `learn` was learned with: the
    /// defaults with its sensing, envelope and estimator (check it with [`Self::identity`]).
    pub fn of_settings(settings: &Settings) -> Self {
        let mut config = LearnConfig {
            sensing: settings.sensing,
            envelope: settings.envelope,
            ..LearnConfig::default()
        };
        config.controller.estimator = match settings.estimation {
            Estimation::Kalman => EstimatorConfig::kalman(),
            Estimation::Extrapolate => EstimatorConfig::extrapolate(),
        };
        config
    }
}

/// `learn --estimator`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EstimatorArg {
    /// [`EstimatorConfig::kalman`].
    Kalman,
    /// [`EstimatorConfig::extrapolate`].
    Extrapolate,
}

/// The most seeds `learn` runs at once without `--threads` (each thread holds its seed's models
/// and robot, a few MB).
const DEFAULT_MAX_THREADS: usize = 64;

/// Runs `footfall-sim learn`.
pub fn run(args: &LearnArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let config = args.config()?;
    let seeds: Vec<u64> = (0..u64::from(args.seeds))
        .map(|i| args.seed_base.checked_add(i))
        .collect::<Option<_>>()
        .context("--seed-base + --seeds overflows a u64")?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let threads = args
        .threads
        .map_or(DEFAULT_MAX_THREADS, |t| t as usize)
        .min(seeds.len());

    let progress = MultiProgress::new();
    let style = ProgressStyle::with_template(
        "{prefix:>8} [{bar:30.cyan/blue}] {pos:>4}/{len} {elapsed:>4} {msg}",
    )
    .expect("the template is valid")
    .progress_chars("=> ");
    let bars: Vec<ProgressBar> = seeds
        .iter()
        .map(|seed| {
            let bar = progress.add(ProgressBar::new(u64::from(args.trials)));
            bar.set_style(style.clone());
            bar.set_prefix(format!("seed {seed}"));
            bar.set_message("waiting");
            bar
        })
        .collect();

    let next = AtomicUsize::new(0);
    type Outcome = anyhow::Result<(SeedResult, Vec<PathBuf>)>;
    let results: Mutex<Vec<Option<Outcome>>> = Mutex::new((0..seeds.len()).map(|_| None).collect());
    let writer = CheckpointWriter::new(&args.out);
    std::thread::scope(|scope| {
        scope.spawn(|| writer.run());
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= seeds.len() {
                            break;
                        }
                        let outcome = learn_one(&config, seeds[i], args, &bars[i], &writer);
                        if let Err(e) = &outcome {
                            bars[i].abandon_with_message(format!("error: {e:#}"));
                        }
                        results.lock().expect("no worker panics holding the lock")[i] =
                            Some(outcome);
                    }
                })
            })
            .collect();
        let joined: Vec<_> = workers.into_iter().map(|w| w.join()).collect();
        writer.close();
        if let Some(panic) = joined.into_iter().find_map(Result::err) {
            std::panic::resume_unwind(panic);
        }
    });
    let mut done = Vec::new();
    let mut written = Vec::new();
    let mut first_error = None;
    for outcome in results
        .into_inner()
        .expect("workers joined")
        .into_iter()
        .flatten()
    {
        match outcome {
            Ok((result, files)) => {
                done.push(result);
                written.extend(files);
            }
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
    }
    if let Some(e) = first_error {
        // A checkpoint that cannot be resumed says itself what to do; nothing was learned.
        if matches!(
            e.downcast_ref::<LearnError>(),
            Some(LearnError::Checkpoint { .. })
        ) {
            return Err(e);
        }
        return Err(e.context(format!(
            "learning stopped; finished trials are kept in {} and a new run there goes on from them",
            args.out.display()
        )));
    }

    if !args.no_plots {
        written.extend(plots::run_figures(&args.out, &done)?);
    }
    let summary = summarize(&config, args.trials, &done, started.elapsed().as_secs_f64());
    let json = serde_json::to_vec_pretty(&summary).context("summary.json")?;
    write_atomic(&args.out.join("summary.json"), &json)?;
    write_atomic(
        &args.out.join("envelope.toml"),
        config.envelope.to_toml().as_bytes(),
    )?;
    print!("{}", table(&summary));
    for s in &summary.seeds {
        let path = board_policy_path(&args.out, s.seed);
        let board = &s.board_policy;
        let final_check = s.trials.last().map(|t| t.policy);
        if !board.check.walks {
            eprintln!(
                "footfall-sim: warning: no policy of seed {} walked without exploration; {} is its final one, which falls after {} steps: not one to flash",
                s.seed,
                path.display(),
                board.check.steps
            );
        } else if let Some(check) = final_check.filter(|c| !c.walks) {
            eprintln!(
                "footfall-sim: seed {}'s final policy falls after {} steps without exploration; {} holds the policy of trial {}, the newest that walked",
                s.seed,
                check.steps,
                path.display(),
                board.trial
            );
        }
    }
    if !args.no_robustness {
        // The short robustness grid over the board policies: how they walk on robots that
        // are not the one of the table above (`footfall-sim robustness` walks the full grid).
        let mut policies = Vec::new();
        for s in &summary.seeds {
            let path = board_policy_path(&args.out, s.seed);
            let blob =
                std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
            policies.push((s.seed, load_policy(&config, &blob)?));
        }
        let threads = args.threads.map(|t| t as usize);
        print!(
            "{}",
            super::robustness::short_form_of(&config, &policies, threads)?
        );
    }
    eprintln!(
        "footfall-sim: {} seeds × {} trials in {:.1} s; wrote summary.json, envelope.toml, policy-<seed>.bin, policy-<seed>.fflp (policy only, for a board), trials-<seed>.json and {} figure files to {}",
        seeds.len(),
        args.trials,
        summary.wall_time.total_s,
        written.len(),
        args.out.display(),
    );
    Ok(())
}

// One seed: resume or start, trials with a checkpoint after each, per-seed figures.
fn learn_one(
    config: &LearnConfig,
    seed: u64,
    args: &LearnArgs,
    bar: &ProgressBar,
    writer: &CheckpointWriter,
) -> anyhow::Result<(SeedResult, Vec<PathBuf>)> {
    let mut run = match SeedRun::resume(config, seed, &args.out)? {
        Some(run) => run,
        None => SeedRun::new(config, seed)?,
    };
    if run.trials_done() > args.trials {
        anyhow::bail!(
            "{} holds {} trials of seed {seed}, more than --trials {}; ask for at least that many or use another --out",
            args.out.display(),
            run.trials_done(),
            args.trials
        );
    }
    bar.set_position(u64::from(run.trials_done()));
    bar.reset_elapsed();
    bar.set_message(progress_message(run.trials()));
    while run.trials_done() < args.trials {
        run.run_trial()?;
        // While the disk is busy with this seed, the next trial's checkpoint will do.
        if !writer.is_busy(seed) {
            writer.submit(run.checkpoint()?)?;
        }
        bar.inc(1);
        bar.set_message(progress_message(run.trials()));
    }
    // The last trial on disk before the figures and the summary are made of it.
    writer.submit(run.checkpoint()?)?;
    writer.flush(seed, run.trials_done())?;
    let result = run.into_result()?;
    // The policy alone, small enough for a board (≈ 20 kB, `firmware/boards/`).
    write_atomic(&board_policy_path(&args.out, seed), &result.board_blob)?;
    let verdict = match result.acquisition {
        Some(a) => format!("acquired at trial {a}"),
        None => "not acquired".to_string(),
    };
    let files = if args.no_plots {
        Vec::new()
    } else {
        bar.set_message(format!("{verdict}; drawing figures"));
        plots::seed_figures(&args.out, config, &result)?
    };
    bar.finish_with_message(verdict);
    Ok((result, files))
}

fn progress_message(trials: &[TrialSummary]) -> String {
    let Some(last) = trials.last() else {
        return "starting".into();
    };
    let acquisition = acquisition_trial(trials, ACQUISITION_RUN)
        .map_or(String::new(), |a| format!(", acquired at {a}"));
    let walks = if last.policy.walks {
        ", policy walks without noise"
    } else {
        ""
    };
    format!(
        "last trial {} steps, reward {:+.1}{acquisition}{walks}",
        last.steps, last.reward
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use footfall_firmware::learner::mix_seed;

    fn trial(n: u32, success: bool) -> TrialSummary {
        TrialSummary {
            trial: n,
            reward: 0.0,
            steps: if success { 50 } else { 3 },
            outcome: if success {
                TrialOutcome::Success
            } else {
                TrialOutcome::Fell
            },
            duration_s: 1.0,
            distance_m: 0.3,
            sections: 2,
            exploration_std_rad: 0.1,
            stability: None,
            policy: PolicyCheck {
                steps: 3,
                walks: false,
                distance_m: 0.3,
            },
            robot: None,
        }
    }

    #[test]
    fn acquisition_is_the_first_of_ten_consecutive_successes() {
        // Successes at 3, 5–13 (nine), 15–24 (ten): acquired at 15.
        let ok = |n: u32| n == 3 || (5..=13).contains(&n) || (15..=24).contains(&n);
        let trials: Vec<_> = (1..=30).map(|n| trial(n, ok(n))).collect();
        assert_eq!(first_success(&trials), Some(3));
        assert_eq!(acquisition_trial(&trials, 10), Some(15));
        // Nine at the end of the run are not ten.
        assert_eq!(acquisition_trial(&trials[..23], 10), None);
        assert_eq!(acquisition_trial(&[], 10), None);
    }

    #[test]
    fn mixed_seeds_do_not_collide_under_the_learners_per_trial_xor() {
        // The learner seeds trial N with seed ^ N: raw seeds 1..=20 collide within 150 trials.
        let raw: std::collections::HashSet<u64> = (1..=20u64)
            .flat_map(|s| (0..150u64).map(move |n| s ^ n))
            .collect();
        assert!(raw.len() < 20 * 150);
        let mixed: std::collections::HashSet<u64> = (1..=20u64)
            .flat_map(|s| (0..150u64).map(move |n| mix_seed(s) ^ n))
            .collect();
        assert_eq!(mixed.len(), 20 * 150);
    }
}
