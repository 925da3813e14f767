//! A learner whose Poincaré map is sparse (a fixed pool of fields, `SparseModels<P>`) learns as
//! `learn` does with the dense map, bit for bit, while the pool lasts.
//!
//! The reference is `learn`'s own run of a seed (`SeedRun`, `learn`'s defaults: bus sensing, a
//! robot per trial from the default envelope); the sparse learner runs the same seed's trials
//! through `MapRun`. Compared trial by trial: the steps, the outcome, the reward and at every
//! Poincaré section the state x = (d, ḋ) and the action θ_act, as f32 bits; at the end every
//! field of the three models. A small pool shows the other side: trials are `learn`'s until the
//! trial in which the pool ran out, and the updates it skipped are counted.

mod learn_reference;

use footfall_firmware::learner::{Learner, SparseMapFields, SparseModels};
use footfall_sim::experiments::learn::{LearnConfig, SeedRun, TrialOutcome};
use footfall_sim::experiments::map_storage::{MapRun, MapTrial};
use learn_reference::models_bits;

/// Seeds compared: `learn`'s first two.
const SEEDS: [u64; 2] = [1, 2];
/// Trials per seed: enough for the learner to have learned from many falls and a few walks,
/// few enough for seconds of test.
const TRIALS: u32 = 20;

/// A trial as bits: outcome, steps, reward, sections (x and θ_act).
#[derive(Debug, Clone, PartialEq, Eq)]
struct Trial {
    outcome: String,
    steps: u32,
    reward_bits: u32,
    sections: Vec<[u32; 3]>,
}

fn sections(s: &[([f32; 2], f32)]) -> Vec<[u32; 3]> {
    s.iter()
        .map(|(x, u)| [x[0].to_bits(), x[1].to_bits(), u.to_bits()])
        .collect()
}

fn of_map_trial(t: &MapTrial) -> Trial {
    use footfall_firmware::controller::Outcome;
    Trial {
        outcome: match t.outcome {
            Some(Outcome::Success) => "Success".into(),
            Some(Outcome::Fell) => "Fell".into(),
            Some(Outcome::Fault(code)) => format!("{code:?}"),
            Some(Outcome::Stopped) | None => "TimeLimit".into(),
        },
        steps: t.steps,
        reward_bits: t.total_reward.to_bits(),
        sections: sections(&t.sections),
    }
}

/// `learn`'s run of `seed`: its trials and its learned models as bits, and the map's fields
/// trained after each trial.
fn learn_run(config: &LearnConfig, seed: u64) -> (Vec<Trial>, Vec<Option<Vec<u32>>>, Vec<usize>) {
    let mut run = SeedRun::new(config, seed).unwrap();
    let mut trials = Vec::new();
    let mut trained = Vec::new();
    for _ in 0..TRIALS {
        let t = run.run_trial().unwrap().clone();
        trials.push(Trial {
            outcome: match t.outcome {
                TrialOutcome::Success => "Success".into(),
                TrialOutcome::Fell => "Fell".into(),
                TrialOutcome::Fault(name) => name,
                TrialOutcome::TimeLimit => "TimeLimit".into(),
            },
            steps: t.steps,
            reward_bits: t.reward.to_bits(),
            sections: sections(run.last_sections()),
        });
        trained.push(run.models().map.trained_count());
    }
    (trials, models_bits(run.models()), trained)
}

#[test]
fn a_sparse_map_learns_as_learn_does_bit_for_bit_while_its_pool_lasts() {
    let config = LearnConfig::section_iv_a();
    for seed in SEEDS {
        let (want, want_models, trained) = learn_run(&config, seed);
        let models = SparseModels::<3000>::boxed(&config.learner_for(seed)).unwrap();
        let mut run = MapRun::new(&config, seed, models).unwrap();
        for (i, want) in want.iter().enumerate() {
            let t = run.run_trial().unwrap();
            assert_eq!(&of_map_trial(t), want, "seed {seed}, trial {}", i + 1);
            assert_eq!(
                t.map_usage.stored,
                trained[i],
                "seed {seed}, trial {}",
                i + 1
            );
            assert_eq!(t.map_usage.unstored_updates, 0);
        }
        assert!(models_bits(run.models()) == want_models, "seed {seed}");
        let usage = run.trials().last().unwrap().map_usage;
        assert!(usage.stored > 300, "seed {seed}: {usage:?}");
        assert!(
            want.iter().any(|t| t.steps > 5),
            "seed {seed}: nothing learned"
        );

        // A pool too small for the run: the trials are learn's until the pool runs out, and the
        // skipped updates are counted from then on.
        let small = SparseModels::<200>::boxed(&config.learner_for(seed)).unwrap();
        let mut run = MapRun::new(&config, seed, small).unwrap();
        let mut full_at = None;
        for (i, want) in want.iter().enumerate() {
            let t = run.run_trial().unwrap();
            if t.map_usage.unstored_updates == 0 {
                assert_eq!(&of_map_trial(t), want, "seed {seed}, trial {}", i + 1);
            } else {
                full_at.get_or_insert(i + 1);
                assert_eq!(t.map_usage.stored, 200);
            }
        }
        let full_at = full_at.unwrap_or_else(|| panic!("seed {seed}: a pool of 200 lasted"));
        assert!(
            full_at > 1 || trained[0] > 200,
            "seed {seed}: full at {full_at}"
        );
    }
}

#[test]
fn the_learner_of_a_default_run_fits_400_kb() {
    // The pool at which every default seed learns as the dense map does (docs/measurements.md,
    // "A sparse map"): the learner's models and its own state, as `probe_sparse_pool` counts.
    const POOL: usize = 3_524;
    let bytes = SparseModels::<POOL>::BYTES
        + std::mem::size_of::<Learner<&mut SparseModels<POOL>, SparseMapFields<POOL>>>();
    assert!(bytes <= 400_000, "{bytes} B");
    println!(
        "learner state, P = {POOL}: {bytes} B (models {})",
        SparseModels::<POOL>::BYTES
    );
}
