//! Tests of the oscillator.

use super::*;
use proptest::prelude::*;
use std::vec::Vec;

const TAU64: f64 = core::f64::consts::TAU;

/// Independent reference for the wrapped error: the angle of e^{i·x}, in (−π, π].
fn wrap_pi_ref(x: f64) -> f64 {
    let r = libm::atan2(libm::sin(x), libm::cos(x));
    if r <= -core::f64::consts::PI + 1e-12 {
        core::f64::consts::PI
    } else {
        r
    }
}

/// Bit equality: for values that are copies, not results of arithmetic.
#[track_caller]
fn same(a: f32, b: f32) {
    assert_eq!(a.to_bits(), b.to_bits(), "{a} is not exactly {b}");
}

fn alternate(n: usize) -> Leg {
    if n.is_multiple_of(2) {
        Leg::Right
    } else {
        Leg::Left
    }
}

#[test]
fn an_angle_already_inside_is_returned_as_the_floor_formula_returns_it() {
    // The formula without the shortcut for [0, 2π).
    let by_floor = |a: f32| {
        let r = a - TAU * libm::floorf(a / TAU);
        if r >= TAU {
            r - TAU
        } else if r < 0.0 {
            0.0
        } else {
            r
        }
    };
    let tau_bits = TAU.to_bits();
    // Every f32 in [0, 2π) by bit pattern (they are ordered so): all of the last 2^20
    // below 2π, where a/2π is nearest 1, all of the first 2^20 (zero and the subnormals),
    // and every 997th of the rest.
    let near_tau = tau_bits - (1 << 20)..tau_bits;
    let near_zero = 0..1u32 << 20;
    let between = (1u32 << 20..tau_bits - (1 << 20)).step_by(997);
    let mut checked = 0u32;
    for bits in near_tau.chain(near_zero).chain(between) {
        let a = f32::from_bits(bits);
        assert!((0.0..TAU).contains(&a));
        assert_eq!(wrap_two_pi(a).to_bits(), by_floor(a).to_bits(), "{a:e}");
        checked += 1;
    }
    assert!(checked > 3_000_000);
    // And outside, where the formula runs.
    for a in [-1e-30, -0.5, TAU, 7.0, -7.0, 2.0 * TAU, 13.0, 1e6, -1e6] {
        assert_eq!(wrap_two_pi(a).to_bits(), by_floor(a).to_bits(), "{a:e}");
    }
}

#[test]
fn built_in_configs_are_valid_and_match_the_paper() {
    let five = OscillatorConfig::five_link_fixed();
    assert_eq!(five, OscillatorConfig::default());
    // The paper's literals, copied exactly.
    same(five.omega_init_rad_s, 8.0);
    assert!(!five.adapt_frequency && !five.reset_phase);
    same(five.phi_bar_init_rad[Leg::Left.index()], PI);
    same(five.phi_bar_init_rad[Leg::Right.index()], 0.0);
    let three = OscillatorConfig::three_link_adaptive();
    same(three.omega_init_rad_s, 10.0);
    assert!(three.adapt_frequency && three.reset_phase);
    same(three.phi_bar_init_rad[Leg::Right.index()], 1.0);
    same(three.phi_bar_init_rad[Leg::Left.index()], PI + 1.0);
    for c in [
        OscillatorConfig::five_link_fixed(),
        OscillatorConfig::five_link_adaptive(),
        OscillatorConfig::three_link_fixed(),
        OscillatorConfig::three_link_adaptive(),
    ] {
        assert_eq!(c.validate(), Ok(()));
        same(c.k_omega, 0.3);
        same(c.k_phi, 0.3);
        // The nominal half period sits inside the window with room both ways.
        let t = c.nominal_half_period_s();
        assert!(c.min_half_period_s < 0.5 * t && c.max_half_period_s > 2.0 * t);
    }
}

#[test]
fn invalid_configs_are_refused() {
    let good = OscillatorConfig::five_link_adaptive();
    let cases = [
        (
            OscillatorConfig {
                omega_init_rad_s: f32::NAN,
                ..good
            },
            OscillatorConfigError::Frequency,
        ),
        (
            OscillatorConfig {
                omega_init_rad_s: -1.0,
                ..good
            },
            OscillatorConfigError::Frequency,
        ),
        (
            OscillatorConfig {
                k_omega: 1.5,
                ..good
            },
            OscillatorConfigError::Gain,
        ),
        (
            OscillatorConfig {
                k_phi: f32::NAN,
                ..good
            },
            OscillatorConfigError::Gain,
        ),
        (
            OscillatorConfig {
                phi_bar_init_rad: [0.0, f32::INFINITY],
                ..good
            },
            OscillatorConfigError::AveragePhase,
        ),
        (
            OscillatorConfig {
                min_half_period_s: 0.5,
                max_half_period_s: 0.4,
                ..good
            },
            OscillatorConfigError::PeriodWindow,
        ),
        (
            OscillatorConfig {
                min_half_period_s: 0.5,
                max_half_period_s: 0.9,
                ..good
            },
            OscillatorConfigError::FrequencyOutsideWindow,
        ),
    ];
    for (config, err) in cases {
        assert_eq!(Oscillator::try_new(config), Err(err), "{config:?}");
    }
}

#[test]
fn frequency_error_shrinks_by_one_minus_k_omega_per_touchdown() {
    let config = OscillatorConfig::five_link_adaptive();
    let mut osc = Oscillator::new(config);
    let period_s = 0.3_f32;
    let target = core::f64::consts::PI / f64::from(period_s);
    let e0 = f64::from(config.omega_init_rad_s) - target;
    let k = f64::from(config.k_omega);
    osc.on_touchdown(Leg::Right, None);
    for n in 1..=40 {
        let update = osc.on_touchdown(alternate(n), Some(period_s));
        assert!(matches!(update.frequency, FrequencyUpdate::Adapted { .. }));
        // Closed form of eq. (2) with constant ω*: e_n = (1 − K_ω)ⁿ e_0.
        let expected = target + (1.0 - k).powi(n as i32) * e0;
        let got = f64::from(osc.omega_hat_rad_s());
        assert!(
            (got - expected).abs() < 5e-5,
            "n = {n}: ω̂ = {got}, closed form {expected}"
        );
    }
    assert!((f64::from(osc.omega_hat_rad_s()) - target).abs() < 1e-4);
}

#[test]
fn average_phase_moves_by_k_phi_of_the_wrapped_error() {
    let config = OscillatorConfig::five_link_adaptive();
    // (phase at touchdown, φ̄ of the leg): errors of both signs, and ones that wrap.
    let cases = [
        (0.3_f32, 0.0_f32),
        (6.0, 0.0),
        (0.2, 6.1),
        (PI + 0.5, PI),
        (PI - 0.7, PI),
        (0.1, PI + 0.3),
        (3.0, 0.0),
    ];
    for (phase, phi_bar) in cases {
        for leg in Leg::BOTH {
            let mut osc = Oscillator::new(config);
            let mut state = osc.state();
            state.phase_rad = phase;
            state.phi_bar_rad[leg.index()] = phi_bar;
            osc.set_state(state).unwrap();
            let other_before = osc.phi_bar_rad(leg.other());
            let update = osc.on_touchdown(leg, None);
            let e = wrap_pi_ref(f64::from(phase) - f64::from(phi_bar));
            let expected = (f64::from(phi_bar) + 0.3 * e).rem_euclid(TAU64);
            let got = f64::from(osc.phi_bar_rad(leg));
            let diff = wrap_pi_ref(got - expected).abs();
            assert!(
                diff < 1e-5,
                "φ={phase} φ̄={phi_bar}: φ̄ → {got}, expected {expected}"
            );
            // Eq. (4): the phase is the new average phase; the other leg is untouched.
            same(osc.phase_rad(), osc.phi_bar_rad(leg));
            same(osc.phi_bar_rad(leg.other()), other_before);
            let PhaseUpdate::Reset {
                error_rad,
                jump_rad,
                ..
            } = update.phase
            else {
                panic!("phase resetting is on");
            };
            assert!((f64::from(error_rad) - e).abs() < 1e-5);
            assert!((f64::from(jump_rad) + 0.7 * e).abs() < 1e-5);
        }
    }
}

#[test]
fn fixed_frequency_mode_never_changes_omega_nor_resets_phase() {
    let mut osc = Oscillator::new(OscillatorConfig::five_link_fixed());
    let omega_bits = osc.omega_hat_rad_s().to_bits();
    let mut expected_phase = 0.0_f64;
    for n in 0..200 {
        for _ in 0..7 {
            osc.advance(0.001);
            expected_phase += 8.0 * f64::from(0.001_f32);
        }
        let period = [0.2, 0.39, 0.5, 0.8, 0.01, 5.0][n % 6];
        let update = osc.on_touchdown(alternate(n), Some(period));
        assert_eq!(update.frequency, FrequencyUpdate::Fixed);
        assert_eq!(update.phase, PhaseUpdate::Fixed);
        assert_eq!(osc.omega_hat_rad_s().to_bits(), omega_bits);
    }
    let got = f64::from(osc.phase_rad());
    assert!(wrap_pi_ref(got - expected_phase).abs() < 1e-4);
}

#[test]
fn spurious_periods_are_rejected_and_leave_omega_unchanged() {
    let config = OscillatorConfig::five_link_adaptive();
    let mut osc = Oscillator::new(config);
    assert_eq!(
        osc.on_touchdown(Leg::Right, None).frequency,
        FrequencyUpdate::NoPeriod
    );
    let omega = osc.omega_hat_rad_s();
    let bad = [
        (f32::NAN, PeriodRejection::NotFinite),
        (f32::INFINITY, PeriodRejection::NotFinite),
        (-0.3, PeriodRejection::TooShort),
        (0.0, PeriodRejection::TooShort),
        (0.005, PeriodRejection::TooShort),
        (config.min_half_period_s * 0.99, PeriodRejection::TooShort),
        (config.max_half_period_s * 1.01, PeriodRejection::TooLong),
        (10.0, PeriodRejection::TooLong),
    ];
    let mut leg = Leg::Left;
    for (period, why) in bad {
        let update = osc.on_touchdown(leg, Some(period));
        assert_eq!(
            update.frequency,
            FrequencyUpdate::Rejected(why),
            "T = {period}"
        );
        same(osc.omega_hat_rad_s(), omega);
        leg = leg.other();
    }
    // A plausible period from the same leg twice in a row is no half cycle.
    osc.on_touchdown(leg, Some(0.35));
    let update = osc.on_touchdown(leg, Some(0.35));
    assert_eq!(
        update.frequency,
        FrequencyUpdate::Rejected(PeriodRejection::SameLeg)
    );
    // The window edges themselves are accepted.
    for period in [config.min_half_period_s, config.max_half_period_s] {
        leg = leg.other();
        let update = osc.on_touchdown(leg, Some(period));
        assert!(matches!(update.frequency, FrequencyUpdate::Adapted { .. }));
    }
}

#[test]
fn phase_advance_equals_omega_t_modulo_two_pi() {
    for omega in [8.0_f32, 10.0, 3.3] {
        let config = OscillatorConfig {
            omega_init_rad_s: omega,
            ..OscillatorConfig::five_link_fixed()
        };
        let mut osc = Oscillator::new(config);
        let dt_s = 0.001_f32;
        let steps = 20_000; // 20 s at 1 kHz
        let mut worst = 0.0_f64;
        for n in 1..=steps {
            osc.advance(dt_s);
            let phase = f64::from(osc.phase_rad());
            assert!((0.0..TAU64).contains(&phase));
            if n % 100 == 0 {
                let exact = f64::from(omega) * f64::from(dt_s) * f64::from(n);
                worst = worst.max(wrap_pi_ref(phase - exact).abs());
            }
        }
        // Bound: the rounding of ω̂·dt (½ε relative, every step), the excess of f32 2π
        // over 2π (1.8e-7 rad per wrap), and a few ulp of 2π from the compensated sum. An
        // uncompensated sum drifts by ~1.3e-3 rad here.
        let total = f64::from(omega) * f64::from(dt_s) * f64::from(steps);
        let wraps = total / TAU64;
        let bound = 0.5 * f64::from(f32::EPSILON) * total + 2e-7 * wraps + 4e-6;
        assert!(
            worst < bound,
            "ω = {omega}: drift {worst} rad ≥ bound {bound}"
        );
    }
}

#[test]
fn bad_time_steps_change_nothing() {
    let mut osc = Oscillator::new(OscillatorConfig::five_link_fixed());
    osc.advance(0.1);
    let before = osc;
    for dt in [-0.001, f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        assert_eq!(osc.advance(dt), None);
        assert_eq!(osc, before);
    }
}

#[test]
fn crossing_detection_across_wrap_around() {
    let (s0, s1) = (Section::Mid0.phase_rad(), Section::Mid1.phase_rad());
    assert!(crossed(1.5, 1.6, s0));
    assert!(!crossed(1.6, 1.5, s0), "backwards is no crossing");
    assert!(
        !crossed(s0, 1.6, s0),
        "starting on the target is no crossing"
    );
    assert!(crossed(1.5, s0, s0), "arriving on the target is a crossing");
    assert!(crossed(4.6, 4.8, s1));
    assert!(!crossed(1.5, 1.6, s1));
    // Across 2π → 0.
    assert!(crossed(6.2, 0.05, 0.0));
    assert!(crossed(6.2, 0.05, 6.25));
    assert!(crossed(6.2, 0.05, 0.02));
    assert!(!crossed(0.05, 6.2, 0.0), "a backward wrap crosses nothing");
    assert!(!crossed(6.2, 0.05, 0.1));
    // A backward reset over a section, then a forward one.
    assert!(!crossed(0.6 * PI, 0.18 * PI, s0));
    assert!(crossed(1.4 * PI, 1.82 * PI, s1));
}

proptest! {
    #[test]
    fn crossing_matches_unwrapped_interval(
        prev in 0.0_f64..TAU64,
        delta in -3.0_f64..3.0,
        target in 0.0_f64..TAU64,
    ) {
        let new = (prev + delta).rem_euclid(TAU64);
        // Reference on the real line: some target + 2πm lies in (prev, prev + delta].
        let m = ((prev - target) / TAU64).floor() + 1.0;
        let first_above = target + m * TAU64;
        let expected = delta > 0.0 && first_above <= prev + delta;
        // Skip cases within float resolution of an interval end.
        let margin = 1e-4;
        prop_assume!((first_above - prev).abs() > margin);
        prop_assume!((first_above - prev - delta).abs() > margin);
        prop_assume!((first_above - TAU64 - prev - delta).abs() > margin);
        prop_assert_eq!(crossed(prev as f32, new as f32, target as f32), expected);
    }

    #[test]
    fn wrapping_keeps_angles_in_range_and_equivalent(x in -100.0_f32..100.0) {
        let w = wrap_two_pi(x);
        prop_assert!((0.0..TAU).contains(&w));
        let p = wrap_pi(x);
        prop_assert!(p > -PI && p <= PI);
        prop_assert!(wrap_pi_ref(f64::from(w) - f64::from(x)).abs() < 1e-5);
        prop_assert!(wrap_pi_ref(f64::from(p) - f64::from(x)).abs() < 1e-5);
    }
}

#[test]
fn sections_alternate_in_plain_running() {
    let mut osc = Oscillator::new(OscillatorConfig::five_link_fixed());
    let mut seen = Vec::new();
    for tick in 0..10_000 {
        if let Some(section) = osc.advance(0.001) {
            seen.push((tick, section));
        }
    }
    // 10 s at 8 rad/s is 80/π ≈ 25.5 half cycles, starting from φ = 0.
    assert_eq!(seen.len(), 25);
    for (i, &(tick, section)) in seen.iter().enumerate() {
        assert_eq!(section, Section::BOTH[i % 2]);
        // The k-th section is reached at t = (π/2 + kπ)/ω.
        let t_expected = (FRAC_PI_2 + i as f32 * PI) / 8.0;
        let t = (tick + 1) as f32 * 0.001;
        assert!(
            t >= t_expected - 1e-5 && t < t_expected + 0.001 + 1e-5,
            "section {i} at {t} s, expected within a tick after {t_expected} s"
        );
    }
}

#[test]
fn a_backward_reset_over_a_fired_section_does_not_fire_it_again() {
    let mut osc = Oscillator::new(OscillatorConfig::five_link_adaptive());
    // Run past π/2 without the right touchdown having come: Mid0 fires.
    osc.restart(0.4 * PI);
    let fired: Vec<_> = (0..100).filter_map(|_| osc.advance(0.001)).collect();
    assert_eq!(fired, [Section::Mid0]);
    assert!(osc.phase_rad() > 0.6 * PI);
    // A late right touchdown: the phase jumps back over π/2.
    let update = osc.on_touchdown(Leg::Right, None);
    assert_eq!(update.section, None);
    assert!(osc.phase_rad() < FRAC_PI_2);
    // Re-crossing π/2 fires nothing; the next section is Mid1.
    let mut fired = Vec::new();
    while osc.phase_rad() < PI {
        fired.extend(osc.advance(0.001));
    }
    assert!(fired.is_empty());
    assert_eq!(osc.next_section(), Section::Mid1);
}

#[test]
fn a_forward_reset_over_the_pending_section_reports_it() {
    let mut osc = Oscillator::new(OscillatorConfig::five_link_adaptive());
    osc.restart(1.4 * PI);
    assert_eq!(osc.next_section(), Section::Mid1);
    // An early right touchdown: φ̄_R = 0, error −0.6π, jump +0.42π past 3π/2.
    let update = osc.on_touchdown(Leg::Right, None);
    assert_eq!(update.section, Some(Section::Mid1));
    assert!(osc.phase_rad() > 1.5 * PI);
    assert_eq!(osc.next_section(), Section::Mid0);
    let fired: Vec<_> = (0..400).filter_map(|_| osc.advance(0.001)).collect();
    assert_eq!(fired, [Section::Mid0]);
}

// The adaptation about the nominal touchdown phases (φ̄ = π, 0), as the gaits these tests
// make are centred on them.
fn nominal_adaptive() -> OscillatorConfig {
    OscillatorConfig {
        phi_bar_init_rad: [PI, 0.0],
        ..OscillatorConfig::five_link_adaptive()
    }
}

/// Runs touchdowns of alternating legs whose half periods are `mean_s · (1 + spread·u)`,
/// u uniform in [−1, 1], for `duration_s` at 1 kHz, with both adaptations on.
fn jittered_gait(mean_s: f32, spread: f32, duration_s: f32) -> JitteredRun {
    let mut osc = Oscillator::new(nominal_adaptive());
    let mut rng_state = 0x2545_f491_u32;
    let mut next_rand = move || {
        rng_state ^= rng_state << 13;
        rng_state ^= rng_state >> 17;
        rng_state ^= rng_state << 5;
        2.0 * (rng_state as f32 / u32::MAX as f32) - 1.0
    };
    let mut run = JitteredRun::default();
    let (mut unwrapped, mut leg) = (0.0_f64, Leg::Right);
    let (mut countdown_ms, mut half_period_s) = (0_i32, 0.0_f32);
    for _ in 0..(duration_s * 1000.0) as usize {
        if countdown_ms == 0 {
            let before = osc.phase_rad();
            let update = osc.on_touchdown(leg, Some(half_period_s).filter(|&t| t > 0.0));
            let after = osc.phase_rad();
            if let PhaseUpdate::Reset { jump_rad, .. } = update.phase {
                unwrapped += f64::from(jump_rad);
            }
            for s in Section::BOTH.map(Section::phase_rad) {
                run.over_back += usize::from(crossed(after, before, s));
                run.over_forward += usize::from(crossed(before, after, s));
            }
            run.events.push(Err(leg));
            run.events.extend(update.section.map(Ok));
            leg = leg.other();
            half_period_s = mean_s * (1.0 + spread * next_rand());
            countdown_ms = (half_period_s * 1000.0) as i32;
        }
        countdown_ms -= 1;
        unwrapped += f64::from(osc.omega_hat_rad_s()) * f64::from(0.001_f32);
        run.max_unwrapped_rad = run.max_unwrapped_rad.max(unwrapped);
        run.events.extend(osc.advance(0.001).map(Ok));
    }
    let drift = wrap_pi_ref(unwrapped - f64::from(osc.phase_rad()));
    assert!(drift.abs() < 1e-2, "f64 tracking drifted by {drift} rad");
    run
}

#[derive(Default)]
struct JitteredRun {
    /// In order: each touchdown (`Err(leg)`) and each section reported (`Ok`).
    events: Vec<Result<Section, Leg>>,
    /// The maximum of the unwrapped phase, integrated independently in f64 from ω̂·dt and
    /// the reported reset jumps.
    max_unwrapped_rad: f64,
    /// Resets that jumped backwards over a section phase.
    over_back: usize,
    /// Resets that jumped forwards over a section phase.
    over_forward: usize,
}

#[test]
fn resets_over_section_phases_keep_one_section_per_half_cycle_of_phase() {
    // Half periods of 0.3–1.7× a gait slower than ω̂₀: resets jump both ways, many of them
    // over a section phase. Some periods fall below the window and are rejected.
    let run = jittered_gait(0.45, 0.7, 120.0);
    assert!(
        run.over_back > 5 && run.over_forward > 5,
        "too few jumps over a section"
    );
    let sections: Vec<Section> = run.events.iter().filter_map(|e| e.ok()).collect();
    for pair in sections.windows(2) {
        assert_eq!(pair[1], pair[0].other(), "sections must alternate");
    }
    // One section per section phase the unwrapped phase has reached: π/2 + kπ ≤ max φ.
    let reached = ((run.max_unwrapped_rad - core::f64::consts::FRAC_PI_2) / core::f64::consts::PI)
        .floor()
        + 1.0;
    let diff = (sections.len() as f64 - reached).abs();
    assert!(
        diff <= 1.0,
        "{} sections, {reached} section phases",
        sections.len()
    );
}

#[test]
fn a_moderately_irregular_gait_has_one_section_between_touchdowns() {
    // ±15 % jitter about the nominal half period: after the first two touchdowns, each half
    // cycle from one touchdown to the next holds exactly one section, the one of its
    // stance leg.
    let run = jittered_gait(PI / 8.0, 0.15, 60.0);
    let mut current: Option<(Leg, usize)> = None;
    let mut half_cycles = 0;
    for (i, event) in run.events.iter().enumerate().skip(2) {
        match *event {
            Err(leg) => {
                if let Some((stance, count)) = current {
                    assert_eq!(
                        count, 1,
                        "half cycle on {stance:?} had {count} sections at event {i}"
                    );
                    half_cycles += 1;
                }
                current = Some((leg, 0));
            }
            Ok(section) => {
                let (stance, count) = current.as_mut().unwrap();
                assert_eq!(section.stance_leg(), *stance, "event {i}");
                *count += 1;
            }
        }
    }
    assert!(half_cycles > 100);
}

#[test]
fn steady_gait_drives_the_reset_error_to_zero() {
    // Constant half period T, frequency and phase adaptation on: ω̂ → π/T and the legs'
    // average phases settle π apart, so touchdowns arrive exactly at φ̄ (zero error).
    let mut osc = Oscillator::new(OscillatorConfig::three_link_adaptive());
    let period_ms = 350;
    let mut last_error = f32::INFINITY;
    for n in 0..60 {
        let update = osc.on_touchdown(alternate(n), (n > 0).then_some(0.35));
        if let PhaseUpdate::Reset { error_rad, .. } = update.phase {
            last_error = error_rad;
        }
        for _ in 0..period_ms {
            osc.advance(0.001);
        }
    }
    assert!((osc.omega_hat_rad_s() - PI / 0.35).abs() < 1e-4);
    assert!(last_error.abs() < 1e-3, "error {last_error}");
    let gap = wrap_two_pi(osc.phi_bar_rad(Leg::Left) - osc.phi_bar_rad(Leg::Right));
    assert!((gap - PI).abs() < 1e-3, "φ̄_L − φ̄_R = {gap}");
}

#[test]
fn state_round_trips_through_postcard_and_bad_states_are_refused() {
    let mut osc = Oscillator::new(OscillatorConfig::five_link_adaptive());
    osc.advance(0.123);
    osc.on_touchdown(Leg::Left, None);
    osc.on_touchdown(Leg::Right, Some(0.41));
    let state = osc.state();
    let mut buf = [0u8; 32];
    let bytes = postcard::to_slice(&state, &mut buf).unwrap();
    let back: OscillatorState = postcard::from_bytes(bytes).unwrap();
    assert_eq!(back.phase_rad.to_bits(), state.phase_rad.to_bits());
    assert_eq!(
        back.omega_hat_rad_s.to_bits(),
        state.omega_hat_rad_s.to_bits()
    );
    let mut other = Oscillator::new(OscillatorConfig::five_link_adaptive());
    other.set_state(back).unwrap();
    assert_eq!(other.state(), state);
    let before = other;
    for bad in [
        OscillatorState {
            phase_rad: f32::NAN,
            ..state
        },
        OscillatorState {
            omega_hat_rad_s: 0.0,
            ..state
        },
        OscillatorState {
            omega_hat_rad_s: -8.0,
            ..state
        },
        OscillatorState {
            phi_bar_rad: [0.0, f32::INFINITY],
            ..state
        },
    ] {
        assert_eq!(other.set_state(bad), Err(InvalidOscillatorState));
        assert_eq!(other, before);
    }
}

#[test]
fn next_section_after_a_phase() {
    let cases = [
        (0.0, Section::Mid0),
        (1.0, Section::Mid0),
        (FRAC_PI_2, Section::Mid1),
        (PI, Section::Mid1),
        (3.0 * FRAC_PI_2, Section::Mid0),
        (6.0, Section::Mid0),
    ];
    for (phase, section) in cases {
        assert_eq!(Section::next_after(phase), section, "φ = {phase}");
    }
    assert_eq!(Section::Mid0.swing_leg(), Leg::Left);
    assert_eq!(Section::Mid1.swing_leg(), Leg::Right);
}
