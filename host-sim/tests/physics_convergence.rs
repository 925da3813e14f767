//! The integration step against a 100× finer one, in a contact-rich motion: the 5-link robot
//! dropped from 2 cm with its legs spread, moving forward at 0.3 m/s: both feet land, slip,
//! stick and settle, while the knees are driven.
//!
//! `cargo test -p footfall-sim --release --test physics_convergence -- --nocapture` prints the
//! error table.

use footfall_sim::model::RobotModel;
use footfall_sim::world::{DEFAULT_SUBSTEPS, State, World, WorldConfig};

const TICKS: usize = 600;

fn run(substeps: u32) -> Vec<State> {
    let model = RobotModel::five_link();
    let config = WorldConfig {
        substeps,
        ..WorldConfig::default()
    };
    let mut initial = State::double_support(&model, 0.0, 0.5, 0.0);
    initial.q[1] += 0.02;
    initial.qd[0] = 0.3;
    let mut world = World::new(model, config, initial).unwrap();
    let mut out = Vec::with_capacity(TICKS);
    for tick in 0..TICKS {
        let s = world.state();
        let t = tick as f64 * 1e-3;
        // Hips held apart (PD), knees bending and straightening at 2 Hz.
        let knee = 0.3 * (1.0 - (12.0 * t).cos());
        let target = [0.25, knee, -0.25, knee];
        let tau: [f64; 4] = core::array::from_fn(|j| {
            let (k, b) = if j % 2 == 1 { (8.0, 0.05) } else { (20.0, 0.2) };
            k * (target[j] - s.q[2 + j]) - b * s.qd[2 + j]
        });
        world.step_tick(&tau).unwrap();
        out.push(world.state());
    }
    out
}

/// Largest hip position error (m) and joint angle error (rad) against `reference`.
fn error(run: &[State], reference: &[State]) -> (f64, f64) {
    let mut hip = 0.0f64;
    let mut joint = 0.0f64;
    for (a, b) in run.iter().zip(reference) {
        hip = hip
            .max((a.q[0] - b.q[0]).abs())
            .max((a.q[1] - b.q[1]).abs());
        for i in 2..6 {
            joint = joint.max((a.q[i] - b.q[i]).abs());
        }
    }
    (hip, joint)
}

#[test]
fn the_default_step_is_converged_in_a_landing() {
    let reference = run(100 * DEFAULT_SUBSTEPS);
    let mut table = Vec::new();
    for substeps in [1, 2, 5, 10, 20].map(|k| k * DEFAULT_SUBSTEPS) {
        let (hip, joint) = error(&run(substeps), &reference);
        eprintln!(
            "{substeps:4} sub-steps ({:.3} ms): largest hip error {:.2e} m, joint error {:.2e} rad",
            1.0 / f64::from(substeps),
            hip,
            joint
        );
        table.push((hip, joint));
    }
    let (hip, joint) = table[0];
    // At the default step the landing is within 0.2 mm and 3 mrad of the fine solution.
    assert!(
        hip < 2e-4 && joint < 3e-3,
        "default step: {hip} m, {joint} rad"
    );
    // Contact makes the scheme first order: halving the step about halves the error.
    assert!(table[1].0 < 0.7 * table[0].0, "{table:?}");
}
