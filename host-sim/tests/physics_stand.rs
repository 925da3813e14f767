//! Stand mode (hip held by the boom, no ground) against closed forms and an independent model.
//!
//! Measured figures are printed; `cargo test -p footfall-sim --release --test physics_stand --
//! --nocapture` shows them.

use footfall_sim::model::RobotModel;
use footfall_sim::world::{Mode, State, World, WorldConfig};

const HIP_Z_M: f64 = 1.0;

fn stand_config() -> WorldConfig {
    WorldConfig {
        mode: Mode::Stand {
            hip_x_m: 0.0,
            hip_z_m: HIP_Z_M,
        },
        ..WorldConfig::default()
    }
}

fn swinging(model: &RobotModel, q: &[f64], qd: &[f64]) -> World {
    let mut s = State::hanging(0.0, HIP_Z_M);
    s.q[2..2 + q.len()].copy_from_slice(q);
    s.qd[2..2 + qd.len()].copy_from_slice(qd);
    World::new(model.clone(), stand_config(), s).unwrap()
}

/// Energy above the hanging rest state.
fn swing_energy(world: &World) -> f64 {
    let rest = World::new(
        world.model().clone(),
        *world.config(),
        State::hanging(0.0, HIP_Z_M),
    )
    .unwrap();
    world.total_energy() - rest.total_energy()
}

#[test]
fn energy_is_conserved_without_torque_or_damping() {
    // Large swings of both legs, knees included: the coupled, non-linear case.
    let cases = [
        (
            RobotModel::five_link(),
            vec![0.6, 0.4, -0.5, 1.0],
            vec![1.0, -2.0, 0.5, 0.0],
        ),
        (RobotModel::three_link(), vec![0.6, -0.4], vec![1.0, 0.0]),
    ];
    for (model, q, qd) in cases {
        let mut world = swinging(&model, &q, &qd);
        let e0 = world.total_energy();
        let scale = swing_energy(&world);
        let mut worst = 0.0f64;
        for _ in 0..10_000 {
            world.step_tick(&[0.0; 4]).unwrap();
            worst = worst.max((world.total_energy() - e0).abs());
        }
        let drift = (world.total_energy() - e0).abs() / scale;
        let excursion = worst / scale;
        eprintln!(
            "{}: swing energy {scale:.4} J; after 10 s relative drift {drift:.2e}, largest excursion {excursion:.2e}",
            model.name
        );
        // Second order: at the default 1 ms step the error stays below 1e-4 of the swing energy.
        assert!(drift < 2e-4, "{}: drift {drift:e}", model.name);
        assert!(excursion < 2e-4, "{}: excursion {excursion:e}", model.name);
    }
}

#[test]
fn a_leg_swings_with_the_period_of_a_physical_pendulum() {
    // Table I leg about the hip: T = 2π √(I_pivot / (m g l_c)), I_pivot = I_c + m l_c².
    let model = RobotModel::three_link();
    let leg = model.legs.thigh;
    let g = stand_config().gravity_m_s2;
    let l_c = leg.com_distance_m();
    let i_pivot = leg.inertia_kg_m2 + leg.mass_kg * l_c * l_c;
    let closed_form_s = core::f64::consts::TAU * (i_pivot / (leg.mass_kg * g * l_c)).sqrt();
    // 1° amplitude: the finite-amplitude correction θ₀²/16 is 1.9e-5, far below the tolerance.
    let amplitude = 1f64.to_radians();
    let mut world = swinging(&model, &[amplitude, 0.0], &[0.0, 0.0]);
    // Times of downward zero crossings of the left hip angle, linearly interpolated.
    let mut crossings = Vec::new();
    let mut previous = (world.time_s(), world.state().q[2]);
    while crossings.len() < 6 {
        world.step_tick(&[0.0; 4]).unwrap();
        let now = (world.time_s(), world.state().q[2]);
        if previous.1 > 0.0 && now.1 <= 0.0 {
            crossings.push(previous.0 + (now.0 - previous.0) * previous.1 / (previous.1 - now.1));
        }
        previous = now;
    }
    let period_s = (crossings[5] - crossings[0]) / 5.0;
    let error = (period_s - closed_form_s) / closed_form_s;
    eprintln!(
        "physical pendulum: simulated {period_s:.6} s, closed form {closed_form_s:.6} s, relative error {error:.2e}"
    );
    assert!(error.abs() < 1e-4, "relative period error {error:e}");
    // The other leg, untouched, stays at rest: the legs couple only through the held hip.
    assert!(world.state().q[3].abs() < 1e-12);
}

/// The 5-link leg hanging from a fixed hip, derived by hand (Lagrange, relative coordinates
/// θ₁ = hip, θ₂ = knee, Table III signs), independent of the simulator's tree algorithm.
///
/// With `a₁ = l₁/2`, `a₂ = l₂/2`, the thigh's centre at `−a₁ (sin θ₁, cos θ₁)` from the hip and the
/// shin's at `−l₁ (sin θ₁, cos θ₁) − a₂ (sin(θ₁+θ₂), cos(θ₁+θ₂))`:
///
/// ```text
/// T = ½ (I₁ + m₁a₁²) θ̇₁² + ½ I₂ (θ̇₁+θ̇₂)² + ½ m₂ [l₁² θ̇₁² + a₂² (θ̇₁+θ̇₂)² + 2 l₁ a₂ cos θ₂ θ̇₁ (θ̇₁+θ̇₂)]
/// V = −g [(m₁ a₁ + m₂ l₁) cos θ₁ + m₂ a₂ cos(θ₁+θ₂)]
/// ```
///
/// giving `M θ̈ + c + G = 0` with
/// `M₁₁ = I₁ + m₁a₁² + m₂l₁² + I₂ + m₂a₂² + 2 m₂ l₁ a₂ cos θ₂`, `M₁₂ = I₂ + m₂a₂² + m₂ l₁ a₂ cos θ₂`,
/// `M₂₂ = I₂ + m₂a₂²`, `c = m₂ l₁ a₂ sin θ₂ · (−2θ̇₁θ̇₂ − θ̇₂², θ̇₁²)`,
/// `G = g ((m₁a₁ + m₂l₁) sin θ₁ + m₂a₂ sin(θ₁+θ₂), m₂a₂ sin(θ₁+θ₂))`.
fn double_pendulum_rate(model: &RobotModel, g: f64, x: [f64; 4]) -> [f64; 4] {
    let thigh = model.legs.thigh;
    let shin = model.legs.shin.unwrap();
    let (m1, l1, i1, a1) = (
        thigh.mass_kg,
        thigh.length_m,
        thigh.inertia_kg_m2,
        thigh.length_m / 2.0,
    );
    let (m2, i2, a2) = (shin.mass_kg, shin.inertia_kg_m2, shin.length_m / 2.0);
    let [t1, t2, w1, w2] = x;
    let h = m2 * l1 * a2;
    let m11 = i1 + m1 * a1 * a1 + m2 * l1 * l1 + i2 + m2 * a2 * a2 + 2.0 * h * t2.cos();
    let m12 = i2 + m2 * a2 * a2 + h * t2.cos();
    let m22 = i2 + m2 * a2 * a2;
    let c1 = -h * t2.sin() * (2.0 * w1 * w2 + w2 * w2);
    let c2 = h * t2.sin() * w1 * w1;
    let g1 = g * ((m1 * a1 + m2 * l1) * t1.sin() + m2 * a2 * (t1 + t2).sin());
    let g2 = g * m2 * a2 * (t1 + t2).sin();
    let (r1, r2) = (-c1 - g1, -c2 - g2);
    let det = m11 * m22 - m12 * m12;
    [
        w1,
        w2,
        (m22 * r1 - m12 * r2) / det,
        (m11 * r2 - m12 * r1) / det,
    ]
}

fn rk4(model: &RobotModel, g: f64, x: [f64; 4], dt: f64) -> [f64; 4] {
    let add = |a: [f64; 4], b: [f64; 4], s: f64| core::array::from_fn(|i| a[i] + s * b[i]);
    let k1 = double_pendulum_rate(model, g, x);
    let k2 = double_pendulum_rate(model, g, add(x, k1, dt / 2.0));
    let k3 = double_pendulum_rate(model, g, add(x, k2, dt / 2.0));
    let k4 = double_pendulum_rate(model, g, add(x, k3, dt));
    core::array::from_fn(|i| x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

/// Largest angle difference over 2 s between the simulator at `substeps` and the reference.
fn double_pendulum_error_rad(substeps: u32) -> f64 {
    let model = RobotModel::five_link();
    let config = WorldConfig {
        substeps,
        ..stand_config()
    };
    let g = config.gravity_m_s2;
    // A large swing (hip 40°, knee 30°) with the right leg also moving.
    let (t1, t2, w1, w2) = (0.7, 0.5, -1.0, 2.0);
    let mut s = State::hanging(0.0, HIP_Z_M);
    s.q[2..6].copy_from_slice(&[t1, t2, -0.3, 0.2]);
    s.qd[2..6].copy_from_slice(&[w1, w2, 0.0, 0.0]);
    let mut world = World::new(model.clone(), config, s).unwrap();
    let mut x = [t1, t2, w1, w2];
    let reference_steps = 100; // RK4 at 10 µs per 1 ms tick.
    let dt = config.control_period_s / f64::from(reference_steps);
    let mut worst = 0.0f64;
    for _ in 0..2000 {
        world.step_tick(&[0.0; 4]).unwrap();
        for _ in 0..reference_steps {
            x = rk4(&model, g, x, dt);
        }
        let q = world.state().q;
        worst = worst.max((q[2] - x[0]).abs()).max((q[3] - x[1]).abs());
    }
    worst
}

#[test]
fn the_five_link_leg_follows_the_hand_derived_double_pendulum() {
    let default = double_pendulum_error_rad(footfall_sim::world::DEFAULT_SUBSTEPS);
    let fine = double_pendulum_error_rad(10 * footfall_sim::world::DEFAULT_SUBSTEPS);
    eprintln!(
        "double pendulum over 2 s: largest angle error {default:.2e} rad at the default step, {fine:.2e} rad at a tenth of it"
    );
    assert!(default < 5e-3, "error {default} rad at the default step");
    // First-order convergence: a tenth of the step, about a tenth of the error.
    assert!(
        fine < default / 5.0,
        "error {fine} rad at a tenth of the step"
    );
}

#[test]
fn the_work_of_the_torques_is_the_change_in_energy() {
    // Torque held over each tick: its work is exactly τ·Δθ, whatever the motion inside the tick.
    for model in [RobotModel::five_link(), RobotModel::three_link()] {
        let mut world = swinging(&model, &[0.2, 0.3, -0.1, 0.5], &[0.0; 4]);
        let e0 = world.total_energy();
        let mut work = 0.0;
        let mut moved = 0.0;
        for tick in 0..3000 {
            let t = tick as f64 * 1e-3;
            // Gait-like: the legs swing in anti-phase at the paper's ω = 10 rad/s, within what
            // gravity can hold (the shin's m g l_c is 0.15 N·m).
            let (s, c) = (10.0 * t).sin_cos();
            let tau = [0.4 * s, 0.1 * c, -0.4 * s, -0.1 * c];
            let before = world.state().q;
            world.step_tick(&tau).unwrap();
            let after = world.state().q;
            for joint in footfall_hal::types::Joint::ALL {
                if let Some(i) = model.coordinate_index(joint) {
                    work += tau[joint.index()] * (after[i] - before[i]);
                    moved += (tau[joint.index()] * (after[i] - before[i])).abs();
                }
            }
        }
        let gained = world.total_energy() - e0;
        let error = (gained - work).abs() / moved;
        eprintln!(
            "{}: work {work:.5} J, energy gained {gained:.5} J, error {error:.2e} of the work done",
            model.name
        );
        assert!(error < 3e-4, "{}: {error:e}", model.name);
    }
}
