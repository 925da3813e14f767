//! Timing adaptation (Section II-B) in closed loop: the 3-link robot with the sinusoidal hip
//! pattern on the simulator, as `footfall-sim timing` runs it.

use std::f64::consts::PI;

use footfall_firmware::learner::Policy;
use footfall_sim::experiments::learn::{LearnConfig, load_policy};
use footfall_sim::experiments::timing::{
    MIN_ADVANCE_PER_STEP_M, TimingResult, TimingRun, walk_learned, walk_three_link,
};

#[test]
// At the paper's gains, k = 5, b = 0.1, from `timing`'s start (docs/choices.md, "The 3-link
// start").
fn the_three_link_robot_with_timing_adaptation_walks_50_steps_on_4_degrees() {
    let run = walk_three_link(4f64.to_radians(), true, 1.0, 60.0).unwrap();
    let r = &run.result;
    assert!(
        r.steps >= 50,
        "{} steps, {} at {:?} s",
        r.steps,
        r.outcome,
        r.fell_at_s
    );
    assert!(r.distance_m > 0.0, "walks downhill: {} m", r.distance_m);
    assert_frequency_settled(&run);
}

#[test]
// Fig. 3 top and Fig. 4 (1°): at the paper's gains the 3-link robot walks on 1° downhill with a
// fixed ω̂ = 10 rad/s and with the adaptation, which settles ω̂ to the steps it takes. (Fig. 3
// bottom, the fixed robot falling on 4°, does not reproduce: docs/choices.md.)
fn the_three_link_robot_walks_on_1_degree_with_a_fixed_and_an_adapted_frequency() {
    let fixed = walk_three_link(1f64.to_radians(), false, 1.0, 60.0).unwrap();
    assert_walks(&fixed.result);
    assert!(
        (fixed.result.final_omega_rad_s - 10.0).abs() < 1e-6,
        "fixed stays fixed"
    );
    let adapted = walk_three_link(1f64.to_radians(), true, 1.0, 60.0).unwrap();
    assert_walks(&adapted.result);
    assert_frequency_settled(&adapted);
}

#[test]
// Section IV-B: a learned 5-link policy (the board's default, policy-1.fflp of the default
// `learn` run) under the adaptation on 1° downhill. It walks, rather than marching on the spot,
// only with φ̄ started later than the nominal touchdown (FIVE_LINK_PHI_BAR_OFFSET_RAD).
fn the_learned_five_link_robot_with_timing_adaptation_walks_on_1_degree() {
    let (learn, policy) = board_policy();
    let run = walk_learned(&learn, &policy, 1f64.to_radians(), true, 60.0).unwrap();
    assert_walks(&run.result);
    assert_frequency_settled(&run);
}

#[test]
// Section IV-B on the 3-link robot's steeper slope, 4°: the board's default policy walks there
// with the adaptation, its ω̂ settled. (Learned across the envelope, slopes up to 3° among it,
// it walks 4° at the fixed ω̂ = 8 rad/s too, where the paper's robot falls: docs/choices.md,
// "Experiments".)
fn on_4_degrees_the_learned_robot_walks_with_the_adaptation() {
    let (learn, policy) = board_policy();
    let adapted = walk_learned(&learn, &policy, 4f64.to_radians(), true, 60.0).unwrap();
    assert_walks(&adapted.result);
    assert_frequency_settled(&adapted);
}

// The board's default policy (policy-1.fflp of the default `learn` run) and its configuration.
fn board_policy() -> (LearnConfig, Box<Policy>) {
    let blob = include_bytes!("../../firmware/boards/nucleo-f446re/policy/default.fflp");
    let learn = LearnConfig::section_iv_a();
    let policy = load_policy(&learn, blob).unwrap();
    (learn, policy)
}

// Up for the whole walk, at least 50 steps, each of at least 5 cm on average (not on the spot).
fn assert_walks(r: &TimingResult) {
    assert!(
        r.fell_at_s.is_none() && r.steps >= 50,
        "{} steps, {} at {:?} s",
        r.steps,
        r.outcome,
        r.fell_at_s
    );
    assert!(
        r.distance_m >= MIN_ADVANCE_PER_STEP_M * f64::from(r.steps),
        "walks, not on the spot: {} m in {} steps",
        r.distance_m,
        r.steps
    );
}

// Eqs. (1)-(2) settle at ω̂ = π/T for the step (half) period T the robot walks with: T over the
// last ten steps (a gait may quicken over the walk, so the whole walk's mean is not the reference).
fn assert_frequency_settled(run: &TimingRun) {
    let touchdowns = &run.touchdowns;
    assert!(touchdowns.len() > 10, "{} touchdowns", touchdowns.len());
    let last = &touchdowns[touchdowns.len() - 11..];
    let period_s = (last[10].time_s - last[0].time_s) / 10.0;
    let settled = PI / period_s;
    assert!(
        (f64::from(run.result.final_omega_rad_s) - settled).abs() < 0.05 * settled,
        "ω̂ {} rad/s against π/T = {settled} rad/s (T = {period_s} s over the last 10 steps)",
        run.result.final_omega_rad_s
    );
}
