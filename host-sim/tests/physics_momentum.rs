//! Without ground forces and gravity, internal joint torques cannot change the robot's linear
//! momentum. The momentum is summed over the bodies' centres of mass, independent of the mass
//! matrix the integrator uses.
//!
//! `cargo test -p footfall-sim --release --test physics_momentum -- --nocapture` prints the
//! figures.

use footfall_sim::model::RobotModel;
use footfall_sim::world::{DEFAULT_SUBSTEPS, State, World, WorldConfig};

/// Largest change of `(p_x, p_z)` over 3 s of legs driven by gait-like torques, relative to the
/// initial momentum's size.
fn momentum_drift(model: &RobotModel, substeps: u32) -> [f64; 2] {
    let config = WorldConfig {
        gravity_m_s2: 0.0,
        substeps,
        ..WorldConfig::default()
    };
    // Far above the ground, drifting, the legs driven in anti-phase at the gait frequency (the
    // paper's ω = 10 rad/s) with the torques of a swing; without gravity they wind up to
    // ~20 rad/s.
    let mut s = State::hanging(0.0, 5.0);
    s.qd[0] = 0.3;
    s.qd[1] = -0.1;
    s.qd[2] = 2.0;
    let mut world = World::new(model.clone(), config, s).unwrap();
    let p0 = world.linear_momentum();
    let scale = (p0[0] * p0[0] + p0[1] * p0[1]).sqrt();
    let mut worst = [0.0f64; 2];
    for tick in 0..3000 {
        let t = tick as f64 * 1e-3;
        let (s, c) = (10.0 * t).sin_cos();
        world
            .step_tick(&[0.2 * s, 0.05 * c, -0.2 * s, -0.05 * c])
            .unwrap();
        let p = world.linear_momentum();
        for i in 0..2 {
            worst[i] = worst[i].max((p[i] - p0[i]).abs() / scale);
        }
    }
    assert!(world.state().q[2].abs() > 1.0, "the legs moved");
    worst
}

#[test]
fn momentum_is_conserved_in_the_air_without_gravity() {
    for model in [RobotModel::five_link(), RobotModel::three_link()] {
        let default = momentum_drift(&model, DEFAULT_SUBSTEPS);
        let fine = momentum_drift(&model, 5 * DEFAULT_SUBSTEPS);
        eprintln!(
            "{}: largest relative change of (p_x, p_z) over 3 s: ({:.2e}, {:.2e}) at the default step, ({:.2e}, {:.2e}) at a fifth of it",
            model.name, default[0], default[1], fine[0], fine[1]
        );
        // The velocity-form integrator conserves momentum to its O(h²) error, not exactly.
        for i in 0..2 {
            assert!(default[i] < 5e-4, "{}: {default:?}", model.name);
            assert!(
                fine[i] < default[i] / 10.0,
                "{}: second order, {fine:?} vs {default:?}",
                model.name
            );
        }
    }
}
