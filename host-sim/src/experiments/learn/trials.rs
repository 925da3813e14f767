//! One seed's learning, trial by trial ([`SeedRun`]): the trial loop, the policy checks (every
//! [`LearnConfig::check_interval_trials`]-th trial and the last), resuming from a checkpoint.

use std::path::{Path, PathBuf};
use std::time::Instant;

use footfall_firmware::controller::Controller;
use footfall_firmware::learner::{Learner, Models};
use footfall_firmware::params::{self, Contents, ParamsError, Target};

use super::*;
use footfall_log::{Backpressure, Limits, Record, Recorder};

use crate::experiments::policy::load_policy;
use crate::experiments::records::{TrialOutcome, encode_models};
use crate::experiments::stability;
use crate::experiments::walk::{self, Testbed, TrialError};
use crate::flight_log;
use crate::robot::SimRobot;
use crate::setup::ground_sim;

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
            recent: std::collections::VecDeque::new(),
            last_kept: None,
            searched: false,
            last_sections: Vec::new(),
            trial_logs: None,
        })
    }

    /// Logs `trials` (numbered from 1) every tick, each to `<dir>/trial-<seed>-<trial>.mcap`.
    pub fn log_trials(&mut self, dir: &Path, trials: &[u32]) {
        self.trial_logs = (!trials.is_empty()).then(|| (dir.to_path_buf(), trials.to_vec()));
    }

    /// Where trial `trial` of this seed is logged, if it is.
    pub fn trial_log_path(&self, trial: u32) -> Option<PathBuf> {
        let (dir, trials) = self.trial_logs.as_ref()?;
        trials
            .contains(&trial)
            .then(|| dir.join(format!("trial-{}-{trial}.mcap", self.seed)))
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
        self.forget_last_check();
        let c = &self.config;
        let fail = |source| LearnError::Trial { trial, source };
        let drawn =
            crate::experiments::policy::robot_for_trial(c, self.seed, trial, &mut self.robot)
                .map_err(fail)?;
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
        let log_path = self.trial_log_path(trial);
        let log = match &log_path {
            Some(path) => Some(
                Recorder::start_with(path, Limits::default(), Backpressure::Wait).map_err(
                    |source| LearnError::Io {
                        path: path.clone(),
                        source,
                    },
                )?,
            ),
            None => None,
        };
        let period_s = self.robot.sim().world().config().control_period_s;
        let t0_s = self.robot.sim().time_s();
        if let Some(log) = &log {
            log.record(flight_log::run_record(
                &c.model.name,
                c.slope_rad.to_degrees(),
                period_s,
                flight_log::t_us(t0_s),
            ));
            log.record(footfall_log::ticks::trial_start(
                flight_log::t_us(t0_s),
                trial,
                format!("seed {}", self.seed),
            ));
        }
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
                if let Some(log) = &log {
                    // The tick's time: the step's start.
                    let t_us = flight_log::t_us(view.robot.time_s() - period_s);
                    log.record(Record::Tick(Box::new(
                        view.log_record(u64::from(tick - 1), t_us),
                    )));
                    footfall_log::ticks::events(t_us, trial, view.events, |r| log.record(r));
                }
            },
        )
        .map_err(fail)?;
        if let (Some(log), Some(path)) = (log, &log_path) {
            log.record(Record::Event(footfall_log::EventRecord {
                t_us: flight_log::t_us(self.robot.sim().time_s()),
                kind: "trial_end".into(),
                detail: format!(
                    "trial {trial}: {:?} after {} steps, reward {}",
                    record.outcome, record.steps, record.total_reward
                ),
            }));
            log.finish().map_err(|source| LearnError::Io {
                path: path.clone(),
                source,
            })?;
        }

        // The policy's blob, once: for the look back from a run's last trial, and kept if its
        // check walks.
        let blob = KeptPolicy {
            trial,
            blob: self.policy_blob(trial)?,
        };
        let policy = if trial.is_multiple_of(c.check_interval_trials) {
            let check = PolicyCheck::of(c, &self.models().policy)?;
            if check.walks {
                if self.kept.len() == KEPT_POLICIES {
                    self.kept.remove(0);
                }
                self.kept.push(blob.clone());
            }
            Some(check)
        } else {
            None
        };
        self.recent.push_back(blob);
        while self.recent.len() > self.config.check_interval_trials as usize {
            self.recent.pop_front();
        }
        let learner = self.controller.placement();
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

    /// Checks the policy of the last trial run if its interval did not
    /// ([`LearnConfig::check_interval_trials`]), and if it falls, those of the trials before it
    /// back to the last check, newest first, until one walks: a run's board policy is its final
    /// one if that walks, else the newest that walked of the trials since the last check and
    /// the checked ones. Call it once the run's trials are done and before its last
    /// checkpoint; [`SeedRun::into_result`] calls it too. A trial run after it, or a resume,
    /// drops those checks again: a run that goes on checks as one that never stopped.
    pub fn check_last_trial(&mut self) -> Result<(), LearnError> {
        let Some(last) = self.trials.last() else {
            return Ok(());
        };
        if self.searched {
            return Ok(());
        }
        let started = Instant::now();
        let interval = self.config.check_interval_trials;
        let last_walks = match last.policy {
            Some(check) => check.walks,
            None => {
                let check = PolicyCheck::of(&self.config, &self.models().policy)?;
                if let Some(last) = self.trials.last_mut() {
                    last.policy = Some(check);
                }
                // The last trial's blob is the newest of `recent`.
                self.last_kept = self.recent.back().filter(|_| check.walks).cloned();
                check.walks
            }
        };
        if !last_walks {
            // Back to the trial checked at the interval: if that one walked, `kept` has it.
            let before = self.recent.iter().rev().skip(1);
            for k in before.take_while(|k| !k.trial.is_multiple_of(interval)) {
                let policy = load_policy(&self.config, &k.blob)?;
                let check = PolicyCheck::of(&self.config, &policy)?;
                if let Some(t) = self.trials.get_mut(k.trial as usize - 1) {
                    t.policy = Some(check);
                }
                if check.walks {
                    self.last_kept = Some(k.clone());
                    break;
                }
            }
        }
        self.searched = true;
        self.wall_s += started.elapsed().as_secs_f64();
        Ok(())
    }

    // Drops [`SeedRun::check_last_trial`]'s checks: those off the interval from the last trial
    // back to the one checked at the interval before it.
    fn forget_last_check(&mut self) {
        forget_search(&mut self.trials, self.config.check_interval_trials);
        self.last_kept = None;
        self.searched = false;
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
            recent: self.recent.clone(),
        };
        // Serialising plain numbers and strings into JSON cannot fail.
        let records = serde_json::to_vec(&records).unwrap_or_default();
        let blob = self.encode().map_err(|source| LearnError::Params {
            path: PathBuf::from(format!("learner-{}.bin", self.seed)),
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
        let blob_path = existing_learner_path(dir, seed);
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
        // Checks off the interval at the end were a run's last: a run that goes on does not
        // have them, and one that stops here does them again.
        forget_search(&mut records.trials, config.check_interval_trials);
        let interval = config.check_interval_trials;
        records
            .kept
            .retain(|k| k.trial.is_multiple_of(interval) && k.trial as usize <= done);
        records.recent.retain(|k| k.trial as usize <= done);
        for k in &records.recent {
            let header = params::decode(&k.blob, config.fingerprint(), Target::None)
                .map_err(|e| bad(format!("the policy of trial {}: {e}", k.trial)))?;
            if header.trials != k.trial || header.contents != Contents::POLICY {
                return Err(bad(format!(
                    "the policy recorded for trial {} is not of that trial",
                    k.trial
                )));
            }
        }
        for k in &records.kept {
            let walked = (k.trial as usize)
                .checked_sub(1)
                .and_then(|i| records.trials.get(i))
                .is_some_and(|t| t.policy.is_some_and(|p| p.walks));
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
        run.recent = records.recent;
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
    pub fn into_result(mut self) -> Result<SeedResult, LearnError> {
        self.check_last_trial()?;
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
        let newest = self.last_kept.as_ref().or(self.kept.last()).and_then(|k| {
            let trial = self.trials.get(k.trial as usize - 1)?;
            Some((
                BoardPolicy {
                    trial: k.trial,
                    check: trial.policy?,
                },
                k.blob.clone(),
            ))
        });
        if let Some(kept) = newest {
            return Ok(kept);
        }
        let check = match self.trials.last().and_then(|t| t.policy) {
            Some(check) => check,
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

// The checks [`SeedRun::check_last_trial`] adds to `trials`: off the `interval`, from the last
// trial back to the one checked at the interval before it.
fn forget_search(trials: &mut [TrialSummary], interval: u32) {
    for (i, t) in trials.iter_mut().rev().enumerate() {
        if t.trial.is_multiple_of(interval) {
            if i == 0 {
                continue;
            }
            break;
        }
        t.policy = None;
    }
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
