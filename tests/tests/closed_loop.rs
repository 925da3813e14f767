//! The firmware controller against the simulated robot, checked against the simulator's own
//! ground truth: contact forces for gait events, forward kinematics for the mid-step state, the
//! true hip height for trial termination.

use footfall_firmware::controller::{
    Controller, ControllerConfig, Event, FixedPlacement, Mode, Outcome, TickOutput,
};
use footfall_hal::robot::{apply, read_sensors};
use footfall_hal::types::{Command, Leg};
use footfall_sim::experiments::walk::InitialStep;
use footfall_sim::robot::SensorConfig;
use footfall_sim::world::World;
use footfall_tests::five_link_sim;

/// What the world looked like when the controller read it, and what the controller said.
struct Tick {
    left_contact: bool,
    right_contact: bool,
    // Stance-foot x minus hip x for [left, right], m.
    foot_minus_hip_m: [f64; 2],
    hip_height_m: f64,
    out: TickOutput,
}

fn observe(world: &World) -> (bool, bool, [f64; 2], f64) {
    let s = world.skeleton();
    // A foot switch closes above this normal force (the simulated robot's default).
    let threshold_n = SensorConfig::default().contact_force_threshold_n;
    let f = world.contact_forces();
    (
        f[Leg::Left.index()].normal_n > threshold_n,
        f[Leg::Right.index()].normal_n > threshold_n,
        [s.feet[0].x_m - s.hip.x_m, s.feet[1].x_m - s.hip.x_m],
        world.hip_height_above_ground_m(),
    )
}

/// Runs the 5-link robot from the default initial step for `ticks` ticks or until the trial
/// ends, with `config` and a fixed θ_act.
fn run(
    config: ControllerConfig,
    theta_act_rad: f32,
    ticks: usize,
) -> (Vec<Tick>, Controller<FixedPlacement>) {
    let mut robot = five_link_sim();
    let mut controller = Controller::new(config, FixedPlacement { theta_act_rad });
    controller
        .start_trial(InitialStep::default().trial_start())
        .unwrap();
    let mut log = Vec::new();
    for _ in 0..ticks {
        let (left_contact, right_contact, foot_minus_hip_m, hip_height_m) = observe(robot.world());
        let sensors = read_sensors(&mut robot).unwrap();
        let out = controller.tick(sensors.now, &sensors);
        apply(&mut robot, &out.command).unwrap();
        let done = controller.mode() != Mode::Walking;
        log.push(Tick {
            left_contact,
            right_contact,
            foot_minus_hip_m,
            hip_height_m,
            out,
        });
        if done {
            break;
        }
        robot.step().unwrap();
    }
    (log, controller)
}

fn walking() -> ControllerConfig {
    let mut config = ControllerConfig::five_link();
    config.gait.steps_per_trial = None;
    // The readings as they are: these tests hold the controller's sections and touchdowns
    // against the simulator's exact kinematics, which the estimator's filter would blur.
    config.estimator = footfall_firmware::estimator::EstimatorConfig::extrapolate();
    config
}

#[test]
fn touchdowns_follow_the_true_foot_contacts_within_the_debounce() {
    let (log, controller) = run(walking(), 0.2, 3000);
    let debounce = controller.config().gait.contact_debounce_ticks as usize;
    let mut touchdowns = 0;
    for (k, tick) in log.iter().enumerate() {
        for event in &tick.out.events {
            let Event::Touchdown { leg, .. } = *event else {
                continue;
            };
            touchdowns += 1;
            let contact = |t: &Tick| match leg {
                Leg::Left => t.left_contact,
                Leg::Right => t.right_contact,
            };
            // The foot has been loaded (by the world's contact forces) for the debounce
            // ticks that led to the event, and it was off the ground before them.
            let start = k + 1 - debounce;
            assert!(
                log[start..=k].iter().all(contact),
                "{leg:?} touchdown at tick {k} without the foot on the ground"
            );
            assert!(
                !contact(&log[start - 1]),
                "{leg:?} touchdown at tick {k} did not start at a landing"
            );
        }
    }
    assert!(touchdowns >= 1, "the robot must land a foot in 3 s");
}

#[test]
fn sections_report_the_mid_step_state_of_the_simulators_kinematics() {
    let (log, _) = run(walking(), 0.1, 2000);
    let dt_s = 1e-3;
    let mut sections = 0;
    for (k, tick) in log.iter().enumerate().skip(1) {
        for event in &tick.out.events {
            let Event::Section { section, x, .. } = *event else {
                continue;
            };
            sections += 1;
            let i = section.stance_leg().index();
            // d: the horizontal foot-minus-hip distance of the skeleton, exact encoders.
            let d = tick.foot_minus_hip_m[i];
            assert!(
                (f64::from(x[0]) - d).abs() < 1e-5,
                "section at tick {k}: d {} vs {d}",
                x[0]
            );
            // ḋ: a central difference of the skeleton's d (the foot may roll on its sphere, so
            // allow for the rolling and the O(dt²) error).
            let rate =
                (log[k + 1].foot_minus_hip_m[i] - log[k - 1].foot_minus_hip_m[i]) / (2.0 * dt_s);
            assert!(
                (f64::from(x[1]) - rate).abs() < 0.02,
                "section at tick {k}: ḋ {} vs finite difference {rate}",
                x[1]
            );
        }
    }
    assert!(sections >= 2, "{sections} sections in 2 s");
}

#[test]
fn the_hip_dropping_below_the_reward_height_ends_the_trial_in_that_tick() {
    // Motors that give no torque: the robot folds at the knees and the hip drops.
    let mut config = walking();
    config.servo.torque_limit_nm = [0.0; 4];
    let (log, controller) = run(config, 0.0, 5000);
    let min_height = f64::from(controller.config().gait.min_hip_height_m);
    let (last, before) = log.split_last().unwrap();
    assert!(
        last.out.events.iter().any(|e| matches!(
            e,
            Event::TrialEnded {
                outcome: Outcome::Fell,
                ..
            }
        )),
        "the trial must end as a fall: {:?}",
        last.out.events
    );
    assert_eq!(last.out.command, Command::TorqueOff);
    // It ended in the first tick whose reading was below the height, not before, not after.
    assert!(
        last.hip_height_m < min_height + 1e-6,
        "ended at {} m",
        last.hip_height_m
    );
    assert!(before.iter().all(|t| t.hip_height_m >= min_height - 1e-6));
    assert!(
        before
            .iter()
            .all(|t| matches!(t.out.command, Command::Torques(_)))
    );
}
