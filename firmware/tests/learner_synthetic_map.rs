//! The learner of Section III on a Poincaré map with a known answer.
//!
//! The map is linear and unstable: x' − x* = J (x − x*) + B (u − u*) + n, spectral radius of J
//! ≈ 1.26, so holding θ_act = u* (or any constant) leaves the grid's box — a fall — within a few
//! sections, and only state feedback u − u* = −K (x − x*) with ρ(J − B K) < 1 keeps walking.
//! The reference is that closed form: the learner's policy, differentiated at x*, must be such
//! a K. The paper's rewards (0.1 a section, −1 for a fall), schedule (σ from 1.1 to 0.1 over 100
//! trials) and learning rates are used unchanged; a trial of 100 sections is a success.

use footfall_firmware::learner::{FootPlacement, Learner, LearnerConfig, Models, TrialEnd, state};
use rand_core::SeedableRng;
use rand_distr::{Distribution, Normal};
use std::boxed::Box;

/// The fixed point x* = (d, ḋ) and its action u*, inside the grids of Section III-A.6.
const X_STAR: [f32; 2] = [0.0, -0.4];
const U_STAR: f32 = 0.1;
/// ∂f/∂x at the fixed point: eigenvalues ≈ 1.26 and 0.24.
const J: [[f32; 2]; 2] = [[1.2, 0.05], [0.5, 0.3]];
/// ∂f/∂u, per rad.
const B: [f32; 2] = [0.15, 0.8];
/// Process noise on each component of x', standard deviation.
const NOISE_STD: f32 = 0.003;
const SECTIONS_PER_TRIAL: u32 = 100;
const TRIALS: u32 = 150;

struct Run {
    /// Sections survived per trial.
    sections: Vec<u32>,
    /// The learned feedback K = −∂A/∂x at x*.
    gain: [f32; 2],
}

fn learn(seed: u64, alpha: f32) -> Run {
    let config = LearnerConfig {
        seed,
        alpha,
        ..Default::default()
    };
    let models: Box<Models> = bytemuck::zeroed_box();
    let mut learner = Learner::new(config, models).unwrap();
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed.wrapping_add(1000));
    let noise = Normal::new(0.0f32, NOISE_STD).unwrap();
    let mut sections = Vec::new();
    for _ in 0..TRIALS {
        learner.start_trial();
        let mut x = [X_STAR[0] + 0.01, X_STAR[1] - 0.05];
        let mut reward = None;
        let mut n = 0;
        let fell = loop {
            let u = learner.section(state(x[0], x[1]), reward).theta_act_rad;
            let e = [x[0] - X_STAR[0], x[1] - X_STAR[1]];
            let du = u - U_STAR;
            x = [
                X_STAR[0] + J[0][0] * e[0] + J[0][1] * e[1] + B[0] * du + noise.sample(&mut rng),
                X_STAR[1] + J[1][0] * e[0] + J[1][1] * e[1] + B[1] * du + noise.sample(&mut rng),
            ];
            n += 1;
            if x[0].abs() > 0.2 || x[1].abs() > 1.0 {
                break true;
            }
            if n >= SECTIONS_PER_TRIAL {
                break false;
            }
            reward = Some(0.1);
        };
        learner.end_trial(if fell {
            TrialEnd::Fell { reward: -1.0 }
        } else {
            TrialEnd::Stopped
        });
        sections.push(n);
    }
    let (_, da_dx) = learner
        .models()
        .policy
        .predict_with_jacobian(&state(X_STAR[0], X_STAR[1]));
    Run {
        sections,
        gain: [-da_dx[(0, 0)], -da_dx[(0, 1)]],
    }
}

/// Spectral radius of J − B K (closed form for 2 × 2).
fn closed_loop_radius(k: [f32; 2]) -> f32 {
    let a = [
        [J[0][0] - B[0] * k[0], J[0][1] - B[0] * k[1]],
        [J[1][0] - B[1] * k[0], J[1][1] - B[1] * k[1]],
    ];
    let (tr, det) = (a[0][0] + a[1][1], a[0][0] * a[1][1] - a[0][1] * a[1][0]);
    let disc = tr * tr / 4.0 - det;
    if disc >= 0.0 {
        let s = disc.sqrt();
        (tr / 2.0 + s).abs().max((tr / 2.0 - s).abs())
    } else {
        det.sqrt()
    }
}

/// The first trial (1-based) from which 10 consecutive trials succeed.
fn acquisition(sections: &[u32]) -> Option<usize> {
    sections
        .windows(10)
        .position(|w| w.iter().all(|&n| n == SECTIONS_PER_TRIAL))
        .map(|i| i + 1)
}

#[test]
fn the_map_is_unstable_without_feedback() {
    // Sanity of the reference: K = 0 is unstable, a known K is stable.
    assert!(closed_loop_radius([0.0, 0.0]) > 1.2);
    assert!(closed_loop_radius([2.0, 0.3]) < 1.0);
}

#[test]
fn a_frozen_policy_never_walks_the_unstable_map() {
    // α = 0: the policy stays at its initial A = 0, the value and map still learn.
    let run = learn(1, 0.0);
    let best = run.sections.iter().max().copied().unwrap();
    assert!(
        best < SECTIONS_PER_TRIAL,
        "a constant action survived {best} sections"
    );
}

#[test]
fn the_learner_acquires_a_stabilising_feedback() {
    let runs: Vec<(u64, Run)> = (1..=8).map(|s| (s, learn(s, 0.2))).collect();
    let mut acquired = 0;
    for (seed, run) in &runs {
        let radius = closed_loop_radius(run.gain);
        let acq = acquisition(&run.sections);
        eprintln!(
            "seed {seed}: acquisition {acq:?}, K = ({:+.2}, {:+.2}), ρ(J − BK) = {radius:.2}",
            run.gain[0], run.gain[1]
        );
        acquired += usize::from(acq.is_some());
        // A learner still walking at the end (the last 10 trials of 100 sections) has learned a
        // feedback that stabilises the map: the closed form must agree.
        let last = &run.sections[run.sections.len() - 10..];
        if last.iter().all(|&n| n == SECTIONS_PER_TRIAL) {
            assert!(
                radius < 1.0,
                "seed {seed}: walking, yet ρ(J − BK) = {radius}"
            );
        }
    }
    // Measured: 7 of 8 seeds, at trials 97–137: the σ schedule keeps the noise kick B·σ above
    // what a feedback absorbs until σ ≈ 0.2 (trial 90). One seed loses what it learned.
    assert!(acquired >= 5, "only {acquired} of 8 seeds acquired");
}
