//! The controller's state estimator on the simulated robot: the age it finds follows the delay
//! the robot adds, and finding it brings the estimate closer to the true state.

use footfall_firmware::estimator::EstimatorConfig;
use footfall_sim::envelope::Variation;
use footfall_sim::experiments::estimation::measure;
use footfall_sim::experiments::learn::{self, LearnConfig};

const POLICY: &[u8] = include_bytes!("../../firmware/boards/nucleo-f446re/policy/default.fflp");

fn delayed(periods: u32) -> Variation {
    Variation {
        extra_delay_periods: periods,
        ..Variation::NOMINAL
    }
}

#[test]
fn the_age_found_grows_with_the_delay_the_robot_adds_and_improves_the_estimate() {
    let config = LearnConfig::default();
    let policy = learn::load_policy(&config, POLICY).unwrap();
    let found = |periods| {
        measure(
            &config,
            &policy,
            &delayed(periods),
            EstimatorConfig::kalman(),
        )
        .unwrap()
    };
    let (nominal, late) = (found(0), found(2));
    // Two periods of delay the stamps do not show: the estimator finds two more.
    assert_eq!(
        late.extra_periods,
        nominal.extra_periods + 2,
        "{nominal:?} {late:?}"
    );
    // The truth is the reference: with a period the stamps do not show, carried forward by the
    // age found, the estimate is nearer the simulator's state than carried by the stamps' age
    // alone, and the policy walks at least as far.
    let late = found(1);
    let assumed = measure(
        &config,
        &policy,
        &delayed(1),
        EstimatorConfig {
            max_extra_periods: 0,
            ..EstimatorConfig::kalman()
        },
    )
    .unwrap();
    assert_eq!(assumed.extra_periods, 0);
    assert!(
        late.angle_mrad < 0.8 * assumed.angle_mrad && late.steps >= assumed.steps,
        "estimated {late:?}, assumed {assumed:?}"
    );
}
