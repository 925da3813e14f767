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
//!                  │ PolicyCheck (every 10th trial): A(x) walked without noise; kept if it walks
//!                  │   (BoardPolicy; after the last trial also: check_last_trial)
//!                  └ save_checkpoint: trials-<seed>.json, then learner-<seed>.bin (atomic)
//! ```
//!
//! One run per seed; [`run`] runs the seeds in parallel and writes to the output directory:
//! `summary.json` ([`Summary`]), `learner-<seed>.bin` (the learner's whole state: the parameter
//! blob with every model, so learning can go on), `policy-<seed>.fflp` (the policy alone, for a
//! board: the newest checked one that walked without noise, [`BoardPolicy`]), `trials-<seed>.json` (the
//! checkpoint's trial records, with the newest kept policies) and the figures of
//! [`super::plots`]. Run again with the same directory, a run goes on from the last finished
//! trial of each seed; because the exploration noise of trial N is seeded from (seed, N), a
//! resumed run is bit-identical to one that was never interrupted.
//!
//! Where each part lives: what learning is configured with and records,
//! [`super::records`]; a policy loaded and walked, [`super::policy`]; the files' names and
//! the atomic writer, [`super::files`]; here, in `learn/`, the trial loop (`trials.rs`), the
//! checkpoint (`checkpoint.rs`), the summary and its table (`summary.rs`), the command line
//! (`args.rs`), the run (`run.rs`), `footfall-sim merge` of a sweep's parts (`merge.rs`) and its progress bars (`progress.rs`). Every public name of
//! those is named here too.

mod args;
mod checkpoint;
mod merge;
mod progress;
mod run;
mod summary;
mod trials;

use serde::{Deserialize, Serialize};

use crate::experiments::walk::Testbed;
use footfall_firmware::controller::Controller;
use footfall_firmware::learner::{Learner, Models};

#[allow(deprecated)]
pub use super::files::policy_path;
pub use super::files::{
    board_policy_path, existing_learner_path, is_old_learner_name, learner_path, old_learner_path,
    records_path, warn_if_old_learner_name, write_atomic,
};
pub use super::policy::{
    PolicyWalk, load_policy, varied_sim, walk_policy, walk_policy_observed, walk_policy_on,
    walk_saved_policy,
};
pub use super::records::{
    ACQUISITION_RUN, Aggregate, BoardPolicy, CHECK_INTERVAL_TRIALS, CHECK_NOISE_SEED,
    CHECKPOINT_FORMAT, EXPLORATION, FIGURE_TRIALS, FIGURE_WINDOW_S, FRAME_INTERVAL_TICKS,
    FrameSample, LearnConfig, LearnError, POLICY_WALK_S, PolicyCheck, SERVO_GAIN_SCALE,
    SUMMARY_FORMAT, SeedResult, SeedSummary, SeedWall, Settings, Shard, Summary, TrialFrames,
    TrialOutcome, TrialSummary, VALUE_POLICY_P_INIT, WallTime, acquisition_trial, first_success,
};
pub use super::shards::ShardArg;
pub use args::{EstimatorArg, LearnArgs};
pub use checkpoint::{CheckpointData, CheckpointWriter};
pub use merge::{MergeArgs, merge, merge_summaries};
pub use run::run;
pub use summary::{aggregate, summarize, table};
pub use trials::learn_seed;

/// One seed's learning, trial by trial.
pub struct SeedRun {
    config: LearnConfig,
    seed: u64,
    robot: Testbed,
    controller: Controller<Learner<Box<Models>>>,
    trials: Vec<TrialSummary>,
    frames: Vec<TrialFrames>,
    wall_s: f64,
    // The newest policies that walked their check at the interval, oldest first
    // ([`KEPT_POLICIES`]).
    kept: Vec<KeptPolicy>,
    // The policies of the last [`LearnConfig::check_interval_trials`] trials, oldest first:
    // where [`SeedRun::check_last_trial`] looks back when the last one falls.
    recent: std::collections::VecDeque<KeptPolicy>,
    // The newest of those that walked [`SeedRun::check_last_trial`]'s checks; never in a
    // checkpoint, which drops those checks.
    last_kept: Option<KeptPolicy>,
    // [`SeedRun::check_last_trial`] has run since the last trial.
    searched: bool,
    // The last trial's sections: x = (d, ḋ) and θ_act.
    last_sections: Vec<([f32; 2], f32)>,
    // Which trials to log, and where ([`SeedRun::log_trials`]).
    trial_logs: Option<(std::path::PathBuf, Vec<u32>)>,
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
    // The policies of the last trials ([`SeedRun`]'s `recent`).
    #[serde(default)]
    recent: std::collections::VecDeque<KeptPolicy>,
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
            policy: Some(PolicyCheck {
                steps: 3,
                walks: false,
                distance_m: 0.3,
            }),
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
