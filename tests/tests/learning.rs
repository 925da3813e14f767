//! Learning to walk (Section IV-A) in closed loop: the firmware learner on the simulated 5-link
//! robot, trial after trial, as `footfall-sim learn` runs it.
//!
//! One learning run of seed 1 (150 trials, the paper's count) is shared by the tests of this
//! file. The paper acquires stable walking after 80 trials on average over 5 runs.

use std::sync::OnceLock;

use footfall_firmware::controller::Outcome;
use footfall_firmware::params::{self, Contents, ParamsError, Target};
use footfall_sim::experiments::learn::{
    ACQUISITION_RUN, LearnConfig, LearnError, SeedResult, learn_seed, walk_saved_policy,
};
use footfall_sim::experiments::stability::{EvaluatedAt, walking_fixed_point};

const SEED: u64 = 1;
const TRIALS: u32 = 150;

fn learned() -> &'static (LearnConfig, SeedResult) {
    static RUN: OnceLock<(LearnConfig, SeedResult)> = OnceLock::new();
    RUN.get_or_init(|| {
        let config = LearnConfig {
            // The one robot: what these tests hold learning to is acquisition on it.
            envelope: footfall_sim::envelope::Envelope::none(),
            ..LearnConfig::section_iv_a()
        };
        let result = learn_seed(&config, SEED, TRIALS, |_| {}).expect("the trials run");
        (config, result)
    })
}

fn outline(result: &SeedResult) -> String {
    let steps: Vec<String> = result.trials.iter().map(|t| t.steps.to_string()).collect();
    format!("steps per trial: {}", steps.join(" "))
}

#[test]
fn one_seed_acquires_stable_walking_within_150_trials() {
    let (_, result) = learned();
    let acquisition = result.acquisition.unwrap_or_else(|| {
        panic!(
            "no {ACQUISITION_RUN} consecutive 50-step trials in {TRIALS}; {}",
            outline(result)
        )
    });
    assert!(acquisition + ACQUISITION_RUN - 1 <= TRIALS);
    // The acquisition trial starts the run of successes: the ten from it all reached 50 steps.
    for t in &result.trials[acquisition as usize - 1..][..ACQUISITION_RUN as usize] {
        assert!(t.succeeded() && t.steps >= 50, "trial {}: {:?}", t.trial, t);
    }
}

#[test]
fn after_learning_the_walking_cycle_is_a_stable_fixed_point_of_the_learned_map() {
    let (config, result) = learned();
    // Section IV-C: |λ_i(J)| < 1 at the fixed point of x ↦ f̂(x, A(x)).
    let last = result.trials.last().unwrap();
    let estimate = last.stability.expect("J can be evaluated after learning");
    assert_eq!(estimate.at, EvaluatedAt::FixedPoint, "{estimate:?}");
    assert!(estimate.spectral_radius() < 1.0, "{estimate:?}");
    // The same cycle found from the value function's best states (the `stability` command).
    let found = walking_fixed_point(&result.models, &config.learner).expect("a fixed point");
    assert!(found.jacobian.is_stable(), "{found:?}");
}

#[test]
fn a_saved_policy_loads_and_walks_50_steps_without_exploration() {
    let (config, result) = learned();
    // The policy alone, as `learn` writes it for a board (policy-<seed>.fflp), through a file.
    let blob = result.board_blob.clone();
    let path = std::env::temp_dir().join(format!(
        "footfall-learning-{}-policy-{SEED}.bin",
        std::process::id()
    ));
    std::fs::write(&path, &blob).unwrap();
    let read = std::fs::read(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    assert_eq!(read, blob);
    let loaded = params::decode(&read, config.fingerprint(), Target::None).unwrap();
    let board = result.board_policy;
    assert_eq!(
        (loaded.trials, loaded.contents),
        (board.trial, Contents::POLICY)
    );

    // A(x) with no noise and no learning, from the initial step, until 50 steps or a fall.
    let record = walk_saved_policy(config, &read, config.max_trial_duration_s).unwrap();
    assert_eq!(
        record.outcome,
        Some(Outcome::Success),
        "{} steps; {}",
        record.steps,
        outline(result)
    );
    assert!(record.steps >= 50);
    // What summary.json reports of the same policy, walked from the models in memory after
    // its trial, is what the blob walks.
    assert_eq!((board.check.steps, board.check.walks), (record.steps, true));
    // It is the newest policy that walked: the final one if that walks, as the final blob's own
    // walk decides.
    let last = result.trials.last().unwrap();
    let final_blob = result.encode(config, Contents::POLICY).unwrap();
    let final_walk = walk_saved_policy(config, &final_blob, config.max_trial_duration_s).unwrap();
    let last_check = last.policy.expect("a run's last trial is checked");
    assert_eq!(final_walk.steps, last_check.steps);
    if final_walk.outcome == Some(Outcome::Success) {
        assert_eq!((board.trial, &blob), (TRIALS, &final_blob));
    } else {
        let newest = result
            .trials
            .iter()
            .rev()
            .find(|t| t.policy.is_some_and(|p| p.walks));
        assert_eq!(newest.map(|t| t.trial), Some(board.trial));
    }
    // Checked are the trials of the interval and the last, no others.
    let checked: Vec<u32> = result
        .trials
        .iter()
        .filter(|t| t.policy.is_some())
        .map(|t| t.trial)
        .collect();
    let interval = config.check_interval_trials;
    let expected: Vec<u32> = (1..=TRIALS)
        .filter(|n| n % interval == 0 || *n == TRIALS)
        .collect();
    assert_eq!(checked, expected);
}

#[test]
fn a_damaged_policy_file_is_refused_before_anything_runs() {
    // Independent of the learning result: any blob of the right configuration will do.
    let config = LearnConfig {
        // The one robot: what these tests hold learning to is acquisition on it.
        envelope: footfall_sim::envelope::Envelope::none(),
        ..LearnConfig::section_iv_a()
    };
    let result = learn_seed(&config, SEED, 1, |_| {}).unwrap();
    let mut blob = result.encode(&config, Contents::POLICY).unwrap();
    let mid = blob.len() / 2;
    blob[mid] ^= 0x01;
    let err = walk_saved_policy(&config, &blob, 1.0).err().unwrap();
    assert!(
        matches!(
            err,
            LearnError::Params {
                source: ParamsError::ChecksumMismatch { .. },
                ..
            }
        ),
        "{err}"
    );
    // A blob of another robot geometry: the fingerprint differs.
    let mut other = config.clone();
    other.controller.geometry.shin_m = 0.25;
    let blob = result.encode(&other, Contents::POLICY).unwrap();
    let err = walk_saved_policy(&config, &blob, 1.0).err().unwrap();
    assert!(err.to_string().contains("another configuration"), "{err}");
}

#[test]
fn the_boards_default_policy_walks_50_steps_at_the_boards_gains() {
    // What `firmware/boards/nucleo-f446re/` embeds unless FOOTFALL_POLICY names another: a
    // policy `learn` wrote (policy-1.fflp of the default run). The board runs the `learning`
    // profile, as `learn` does, so the blob's fingerprint must match the learning
    // configuration's and the policy must walk.
    let blob = include_bytes!("../../firmware/boards/nucleo-f446re/policy/default.fflp");
    let config = LearnConfig {
        // The one robot: what these tests hold learning to is acquisition on it.
        envelope: footfall_sim::envelope::Envelope::none(),
        ..LearnConfig::section_iv_a()
    };
    let board = footfall_firmware::profile::Profile::learning();
    assert_eq!(board.fingerprint(), config.fingerprint());
    let loaded = params::decode(blob, config.fingerprint(), Target::None).unwrap();
    assert_eq!(loaded.contents, Contents::POLICY);
    let record = walk_saved_policy(&config, blob, config.max_trial_duration_s).unwrap();
    assert_eq!(
        record.outcome,
        Some(Outcome::Success),
        "{} steps",
        record.steps
    );
    assert!(
        record.distance_m > 2.0,
        "walks forward, not on the spot: {} m",
        record.distance_m
    );
}
