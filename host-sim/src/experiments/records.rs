//! What learning is configured with and what it records: [`LearnConfig`] and [`LearnError`], the
//! records of a trial ([`TrialSummary`], [`FrameSample`]) and of a seed ([`SeedResult`],
//! [`BoardPolicy`], [`PolicyCheck`]), the |λ| estimates in them ([`StabilityEstimate`]) and
//! `summary.json` ([`Summary`]).
//!
//! The leaf that `learn`, its figures ([`super::plots`]), [`super::stability`],
//! [`super::robustness`], [`super::timing`] and [`super::estimation`] read; it reads none of
//! them. `footfall_sim::experiments::learn` names all of it too.

use std::path::PathBuf;

use footfall_firmware::controller::{ControllerConfig, Outcome};
use footfall_firmware::estimator::{Estimation, EstimatorConfig};
use footfall_firmware::learner::{LearnerConfig, Models};
use footfall_firmware::oscillator::OscillatorState;
use footfall_firmware::params::{self, Contents, ParamsError, Snapshot};
use footfall_firmware::profile::{
    FingerprintMismatch, LoadError, Profile, ProfileName, TRIAL_TIME_LIMIT_S,
};
use serde::{Deserialize, Serialize};

use crate::envelope::{Envelope, Variation};
use crate::experiments::walk::TrialError;
use crate::model::RobotModel;
use crate::robot::{SensorConfig, SimRobot};
use crate::setup::{InitialStep, Sensing};

/// Consecutive successful trials that make walking "acquired": 10 (docs/choices.md, "Learning on this plant").
pub const ACQUISITION_RUN: u32 = 10;
/// Trials whose stick figures are kept for Fig. 8: before learning, and after 30 trials.
pub const FIGURE_TRIALS: [u32; 2] = [1, 31];
/// The part of a trial kept for stick figures, s: a few steps, as the paper's Fig. 8 shows.
pub const FIGURE_WINDOW_S: f64 = 4.0;
/// Ticks (1 ms) between kept frames: 10 ms, fine enough for figures every 0.1 s.
pub const FRAME_INTERVAL_TICKS: u32 = 10;
/// Trials between two policy checks by default ([`LearnConfig::check_interval_trials`]): a
/// check walks the nominal robot up to 50 steps, longer than the average trial, so checking
/// after every trial more than doubles `learn`'s work (docs/choices.md, "The speed of
/// learning").
pub const CHECK_INTERVAL_TRIALS: u32 = 10;
/// How long the learned policy walks without exploration for Figs. 8 (bottom) and 9, s.
pub const POLICY_WALK_S: f64 = 6.0;
/// The version of `trials-<seed>.json` this code reads and writes.
pub const CHECKPOINT_FORMAT: u32 = 3;
/// The version of `summary.json`.
pub const SUMMARY_FORMAT: u32 = 2;
/// The noise seed of a policy's checks and walks under [`Sensing::Noisy`] (a learning run's
/// trials draw theirs from the run's seed).
pub const CHECK_NOISE_SEED: u64 = 0;

/// Where J was evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EvaluatedAt {
    /// At the fixed point x* of the learned closed-loop map.
    FixedPoint,
    /// No fixed point near the walking states: at the mean of the trial's section states.
    MeanSectionState,
}

/// |λ| of eq. (21) at one state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StabilityEstimate {
    /// Where J was taken.
    pub at: EvaluatedAt,
    /// The state (d in m, ḋ in m/s).
    pub state: [f32; 2],
    /// The executed action clamp(A(x)) there, rad.
    pub action_rad: f32,
    /// |λ₁| ≥ |λ₂|.
    pub moduli: [f32; 2],
    /// λ₁, λ₂ as (re, im), in the order of `moduli`.
    pub eigenvalues: [[f32; 2]; 2],
    /// The share of the map's activation at (x, u) that comes from trained fields, in (0, 1]:
    /// untrained fields predict 0 and pull f̂ and J towards 0.
    pub map_support: f32,
}

impl StabilityEstimate {
    /// max |λ_i|.
    pub fn spectral_radius(&self) -> f32 {
        self.moduli[0].max(self.moduli[1])
    }
}

/// The 5-link learning controller for `model`: [`ControllerConfig::five_link`] with the link
/// lengths of the model (they enter d and ḋ, and the blob's fingerprint).
pub fn five_link_controller(model: &RobotModel) -> anyhow::Result<ControllerConfig> {
    let Some(shin) = model.legs.shin else {
        anyhow::bail!(
            "robot `{}` has no knees: foot placement is learned on a robot with knees (5-link)",
            model.name
        );
    };
    let mut config = ControllerConfig::five_link();
    config.geometry.thigh_m = model.legs.thigh.length_m as f32;
    config.geometry.shin_m = shin.length_m as f32;
    Ok(config)
}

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
    /// The policy is checked (walked without exploration, [`PolicyCheck`]) after every this
    /// many trials and after a run's last ([`CHECK_INTERVAL_TRIALS`] by default; 1: after every
    /// trial). The board's policy is the final one if it walks, else the newest that walks of
    /// the trials back to the check before it and of the checked ones.
    pub check_interval_trials: u32,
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
            check_interval_trials: CHECK_INTERVAL_TRIALS,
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
        let geometry = five_link_controller(&model)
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
        if self.check_interval_trials == 0 {
            return Err(LearnError::Config(
                "policy check interval 0 trials: must be at least 1 (1 checks after every trial)"
                    .into(),
            ));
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
    pub(super) fn from_record(outcome: Option<Outcome>) -> Self {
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
    /// |λ| of eq. (21) after the trial ([`estimate_near`](crate::experiments::stability::estimate_near)); `None` where the learned
    /// models could not be evaluated near the trial's states.
    pub stability: Option<StabilityEstimate>,
    /// The policy A(x) as the trial left it, walked once without exploration or learning: what
    /// a board flashed with it after this trial would do. Checked after every
    /// [`LearnConfig::check_interval_trials`]-th trial and after a run's last (if that falls,
    /// also the trials back to the check before it, until one walks); `None` between.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy: Option<PolicyCheck>,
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
    let succeeded: Vec<bool> = trials.iter().map(TrialSummary::succeeded).collect();
    first_run_of_successes(&succeeded, run).map(|i| trials[i].trial)
}

/// The acquisition rule on any record of trials, `succeeded[i]` for the i-th trial run: the
/// index of the first trial from which `run` consecutive trials succeed (what
/// [`acquisition_trial`] reads of `learn`'s trials, and a rehearsal over the bus of the
/// runner's).
pub fn first_run_of_successes(succeeded: &[bool], run: u32) -> Option<usize> {
    let run = run.max(1) as usize;
    succeeded.windows(run).position(|w| w.iter().all(|&s| s))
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
pub(super) fn encode_models(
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
    /// The part of a sweep this run learned (`learn --shard K/N`); absent for a whole sweep,
    /// and so for one joined by `footfall-sim merge`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<Shard>,
}

/// Which part of a sweep of seeds a `learn --shard K/N` run learned: the seeds
/// `sweep_seed_base + i` for `0 <= i < sweep_seeds` with `i % count == index - 1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// K, from 1.
    pub index: u32,
    /// N, the number of parts.
    pub count: u32,
    /// The sweep's first seed (`--seed-base`).
    pub sweep_seed_base: u64,
    /// The sweep's seeds (`--seeds`), over every part.
    pub sweep_seeds: u32,
}

impl Shard {
    /// The seeds of this part, in increasing order.
    pub fn seeds(&self) -> Vec<u64> {
        (0..self.sweep_seeds)
            .filter(|i| i % self.count == self.index - 1)
            .map(|i| self.sweep_seed_base + u64::from(i))
            .collect()
    }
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
    /// Trials between two policy checks ([`LearnConfig::check_interval_trials`]; absent:
    /// after every trial).
    #[serde(default = "every_trial")]
    pub check_interval_trials: u32,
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

// Summaries without `check_interval_trials` checked after every trial.
fn every_trial() -> u32 {
    1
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
