//! The reference that learning elsewhere is held to: `footfall-sim learn`'s own run of a seed
//! (`SeedRun`) through the bus's sensing on the one robot (`learn --sensing bus --envelope
//! none`), trial by trial as bits, and a learner's models as bits. The runner's learning
//! (runner_learns_as_learn.rs) and the board's (board_learns_as_learn.rs) are compared with it;
//! sparse_map.rs compares models so.
#![allow(dead_code)]

use footfall_firmware::learner::Models;
use footfall_firmware::rfwr::{Field, FieldStorage};
use footfall_sim::experiments::learn::{self, LearnConfig, SeedRun};
use footfall_sim::experiments::walk::Sensing;

/// A trial as both sides report it: the steps, how it ended (`Success`, `Fell`, `TimeLimit` or
/// a fault code's name), the reward and the length in control periods; at every Poincaré
/// section x = (d, ḋ) and θ_act, as f32 bits.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Trial {
    pub steps: u32,
    pub outcome: String,
    pub reward_bits: u32,
    pub periods: u64,
    pub sections: Vec<([u32; 2], u32)>,
}

/// Sections (x, θ_act) as bits.
pub fn bits(sections: impl Iterator<Item = ([f32; 2], f32)>) -> Vec<([u32; 2], u32)> {
    sections
        .map(|(x, theta)| (x.map(f32::to_bits), theta.to_bits()))
        .collect()
}

/// Asserts that `reference` (`learn`'s trials of `seed`) is not a comparison of nothing:
/// trials with sections, two a trial on average, explored actions, and trials that differ from
/// each other (the learner learned between them); prints their steps.
pub fn assert_learned_something(reference: &[Trial], seed: u64) {
    let trials = reference.len();
    let sections: usize = reference.iter().map(|t| t.sections.len()).sum();
    assert!(sections >= 2 * trials, "only {sections} sections");
    assert!(
        reference
            .iter()
            .flat_map(|t| &t.sections)
            .any(|s| f32::from_bits(s.1).abs() > 1e-3),
        "no action was explored"
    );
    assert!(reference.windows(2).any(|w| w[0] != w[1]));
    println!(
        "{trials} trials of seed {seed}, {sections} sections: steps {:?}",
        reference.iter().map(|t| t.steps).collect::<Vec<_>>()
    );
}

/// A trained field's weights and RLS matrix as bits; `None` untrained.
pub fn field_bits<const NA: usize, const M: usize>(f: Option<Field<NA, M>>) -> Option<Vec<u32>> {
    f.map(|f| f.w.iter().chain(f.p.iter()).map(|v| v.to_bits()).collect())
}

/// Every field of the three models as bits: the map's 8,000, then the value's and the
/// policy's 400, interleaved.
pub fn models_bits<F: FieldStorage<4, 2>>(m: &Models<F>) -> Vec<Option<Vec<u32>>> {
    let map = (0..8000).map(|k| field_bits(m.map.trained_field(k)));
    let state = (0..400).flat_map(|k| {
        [
            field_bits(m.value.trained_field(k)),
            field_bits(m.policy.trained_field(k)),
        ]
    });
    map.chain(state).collect()
}

/// `learn`'s run of `seed` through the bus's sensing on the one robot: `trials` trials of at
/// most `time_limit_s` (`None`: `learn`'s default), and its learner's models after them.
pub fn learn_trials(
    seed: u64,
    trials: u32,
    time_limit_s: Option<f64>,
) -> (Vec<Trial>, Vec<Option<Vec<u32>>>) {
    let mut config = LearnConfig {
        sensing: Sensing::Bus,
        // A robot learns on the robot it has: the one robot, as `learn --envelope none`.
        envelope: footfall_sim::envelope::Envelope::none(),
        ..LearnConfig::default()
    };
    if let Some(s) = time_limit_s {
        config.max_trial_duration_s = s;
    }
    let mut run = SeedRun::new(&config, seed).unwrap();
    let trials = (1..=trials)
        .map(|_| {
            let t = run.run_trial().unwrap().clone();
            Trial {
                steps: t.steps,
                outcome: match t.outcome {
                    learn::TrialOutcome::Success => "Success".into(),
                    learn::TrialOutcome::Fell => "Fell".into(),
                    learn::TrialOutcome::Fault(name) => name,
                    learn::TrialOutcome::TimeLimit => "TimeLimit".into(),
                },
                reward_bits: t.reward.to_bits(),
                // Whole milliseconds of simulated time: control periods after the first tick.
                periods: (t.duration_s * 1000.0).round() as u64,
                sections: bits(run.last_sections().iter().copied()),
            }
        })
        .collect();
    (trials, models_bits(run.models()))
}
