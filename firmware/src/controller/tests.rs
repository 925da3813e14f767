//! Tests of the controller.

use super::*;
use crate::learner::{Learner, Models};
use footfall_hal::robot::mock::ScriptedRobot;
use footfall_hal::robot::read_sensors;
use footfall_hal::types::HipPosition;
use std::boxed::Box;
use std::vec::Vec as StdVec;

const PERIOD_US: u64 = 1_000;

// A robot walking by script: feet alternate every `half_period_us`, the right foot lands at
// t = 0; joints swing gently; the hip is at `hip_z_m`.
struct Script {
    robot: ScriptedRobot,
    half_period_us: u64,
    hip_z_m: f32,
}

impl Script {
    fn new(half_period_us: u64) -> Self {
        Script {
            robot: ScriptedRobot::new(Topology::HipsAndKnees),
            half_period_us,
            hip_z_m: 0.39,
        }
    }

    fn sensors(&mut self, t_us: u64) -> Sensors {
        let r = &mut self.robot;
        r.set_time(Instant::from_ticks(t_us));
        // Right foot down in the first half of each cycle, left in the second; both down
        // for a short double support after each touchdown.
        let cycle = 2 * self.half_period_us;
        let in_cycle = t_us % cycle;
        let double = 20_000;
        let right = in_cycle < self.half_period_us + double;
        let left = in_cycle >= self.half_period_us || in_cycle < double;
        r.set_contact(Leg::Right, right);
        r.set_contact(Leg::Left, left || t_us < double);
        let s = libm::sinf(t_us as f32 * 1e-6 * 8.0);
        for j in Joint::ALL {
            r.set_joint(
                j,
                JointState {
                    angle_rad: 0.1 * s,
                    velocity_rad_s: 0.8 * s,
                },
            );
        }
        r.set_hip(HipPosition {
            x_m: 0.3 * t_us as f32 * 1e-6,
            z_m: self.hip_z_m,
        });
        read_sensors(r).unwrap()
    }
}

#[test]
fn microseconds_convert_to_seconds_as_the_u64_conversion_does() {
    let edges = [
        0u64,
        1,
        999,
        1_000,
        (1 << 24) - 1,
        1 << 24,
        (1 << 24) + 1,
        (1 << 25) + 3,
        u64::from(u32::MAX) - 1,
        u64::from(u32::MAX),
        u64::from(u32::MAX) + 1,
        1 << 40,
        u64::MAX,
    ];
    let sweep = (0..100_000u64).map(|i| i.wrapping_mul(0x9E37_79B9) % (1 << 33));
    for us in edges.into_iter().chain(sweep) {
        assert_eq!(
            seconds_f32(us).to_bits(),
            (us as f32 * 1.0e-6).to_bits(),
            "{us} µs"
        );
    }
}

#[test]
fn readings_one_period_old_are_predicted_to_now_exactly_under_constant_acceleration() {
    // θ(t) = θ₀ + ω₀t + ½αt², read over the bus: the reading used at tick k is the state
    // of tick k − 1, stamped when it arrived, then. The predictor carries it forward by its
    // age with its velocity and the acceleration of the last two readings: exact for this
    // motion (the closed form), from the second reading on, to f32 rounding.
    let config = ControllerConfig::five_link();
    let plain = EstimatorConfig::extrapolate();
    let mut c = Estimator::new(plain, config.control_period_s);
    // The same readings stamped a period late, with that period as their age at arrival
    // (reading_delay_s), are predicted the same.
    let mut late = Estimator::new(
        EstimatorConfig {
            reading_delay_s: config.control_period_s,
            ..plain
        },
        config.control_period_s,
    );
    let (theta0, omega0, alpha) = (0.2f32, -1.5f32, 12.0f32);
    let state = |t_s: f32| JointState {
        angle_rad: theta0 + omega0 * t_s + 0.5 * alpha * t_s * t_s,
        velocity_rad_s: omega0 + alpha * t_s,
    };
    let mut robot = ScriptedRobot::new(Topology::HipsAndKnees);
    let mut worst = (0.0f32, 0.0f32);
    for k in 1..200u64 {
        let now = Instant::from_ticks(k * PERIOD_US);
        let arrived = Instant::from_ticks((k - 1) * PERIOD_US);
        robot.set_time(arrived);
        let measured_s = (k - 1) as f32 * 1e-3;
        for j in Joint::ALL {
            robot.set_joint(j, state(measured_s));
        }
        let sensors = read_sensors(&mut robot).unwrap();
        let predicted = c.estimate(now, &sensors).joints;
        let mut stamped_late = sensors;
        for joint in &mut stamped_late.joints {
            joint.stamp = now;
        }
        assert_eq!(late.estimate(now, &stamped_late).joints[0], predicted[0]);
        let exact = state(k as f32 * 1e-3);
        let p = predicted[0];
        if k == 1 {
            // No acceleration known yet: carried forward with the velocity only.
            let by_velocity = state(0.0).angle_rad + 1e-3 * omega0;
            assert!((p.angle_rad - by_velocity).abs() < 1e-6, "{p:?}");
            continue;
        }
        worst.0 = worst.0.max((p.angle_rad - exact.angle_rad).abs());
        worst.1 = worst.1.max((p.velocity_rad_s - exact.velocity_rad_s).abs());
    }
    assert!(worst.0 < 2e-6 && worst.1 < 1e-3, "worst error {worst:?}");
    // A reading of now (the simulator read directly) is used as it is.
    let mut direct = Estimator::new(plain, config.control_period_s);
    let now = Instant::from_ticks(PERIOD_US);
    robot.set_time(now);
    robot.set_joint(Joint::HipL, state(0.3));
    let sensors = read_sensors(&mut robot).unwrap();
    assert_eq!(
        direct.estimate(now, &sensors).joints,
        sensors.joints.map(|s| s.value)
    );
}

fn start() -> TrialStart {
    TrialStart {
        phase_rad: 0.0,
        theta_act_rad: [0.1, 0.1],
    }
}

fn run<P: FootPlacement>(
    c: &mut Controller<P>,
    script: &mut Script,
    ticks: u64,
) -> StdVec<(u64, Event)> {
    let mut events = StdVec::new();
    for i in 0..ticks {
        let t = i * PERIOD_US;
        let s = script.sensors(t);
        let out = c.tick(Instant::from_ticks(t), &s);
        events.extend(out.events.iter().map(|e| (t, *e)));
    }
    events
}

#[test]
fn scripted_touchdowns_are_debounced_and_counted() {
    let mut c = Controller::new(
        ControllerConfig::five_link(),
        FixedPlacement { theta_act_rad: 0.2 },
    );
    c.start_trial(start()).unwrap();
    let half = 390_000;
    let events = run(&mut c, &mut Script::new(half), 2_000);
    let touchdowns: StdVec<_> = events
        .iter()
        .filter_map(|(t, e)| match e {
            Event::Touchdown {
                leg, half_period_s, ..
            } => Some((*t, *leg, *half_period_s)),
            _ => None,
        })
        .collect();
    // Left lands at half, 3·half…, right at 2·half…; each seen after 3 ticks of debounce.
    let debounce_us = 3 * PERIOD_US - PERIOD_US;
    assert!(touchdowns.len() >= 4, "{touchdowns:?}");
    for (n, (t, leg, period)) in touchdowns.iter().enumerate() {
        let k = n as u64 + 1;
        assert_eq!(*leg, if k % 2 == 1 { Leg::Left } else { Leg::Right });
        assert_eq!(*t, k * half + debounce_us, "touchdown {n}");
        if n > 0 {
            assert!((period.unwrap() - half as f32 * 1e-6).abs() < 1e-6);
        }
    }
}

// Feet by schedule: each entry is (from µs, right down, left down); the hip stays up.
fn contacts_by_schedule(schedule: &[(u64, bool, bool)], ticks: u64) -> StdVec<(u64, Leg)> {
    let mut c = Controller::new(
        ControllerConfig::five_link(),
        FixedPlacement { theta_act_rad: 0.2 },
    );
    c.start_trial(start()).unwrap();
    let mut script = Script::new(390_000);
    let mut touchdowns = StdVec::new();
    for i in 0..ticks {
        let t = i * PERIOD_US;
        let mut s = script.sensors(t);
        let &(_, right, left) = schedule.iter().rev().find(|(from, ..)| *from <= t).unwrap();
        s.contacts[Leg::Right.index()].value = right;
        s.contacts[Leg::Left.index()].value = left;
        for e in c.tick(Instant::from_ticks(t), &s).events {
            if let Event::Touchdown { leg, steps, .. } = e {
                assert_eq!(steps as usize, touchdowns.len() + 1);
                touchdowns.push((t, leg));
            }
        }
    }
    touchdowns
}

#[test]
fn only_a_swing_longer_than_the_minimum_air_time_is_a_step() {
    let min_air_us = (GaitConfig::default().min_air_time_s * 1e6) as u64;
    assert_eq!(min_air_us, 100_000);
    // Right in stance throughout; the left foot lifts five times for 40 ms (chatter in
    // double support), then swings for 250 ms; then the right foot chatters once for
    // 60 ms and swings for 120 ms. Debounce adds 2 ms to every edge on both sides, so the
    // air times the controller sees are the scheduled ones.
    let mut schedule = StdVec::from([(0, true, true)]);
    for k in 0..5 {
        let t = 100_000 + k * 100_000;
        schedule.push((t, true, false));
        schedule.push((t + 40_000, true, true));
    }
    schedule.extend([
        (700_000, true, false),
        (950_000, true, true), // a 250 ms swing: step 1, left
        (1_100_000, false, true),
        (1_160_000, true, true), // 60 ms: chatter
        (1_300_000, false, true),
        (1_420_000, true, true), // a 120 ms swing: step 2, right
    ]);
    let touchdowns = contacts_by_schedule(&schedule, 1_600);
    let debounce_us = 2 * PERIOD_US;
    assert_eq!(
        touchdowns,
        [
            (950_000 + debounce_us, Leg::Left),
            (1_420_000 + debounce_us, Leg::Right)
        ]
    );
}

#[test]
fn a_foot_in_the_air_at_the_start_is_in_its_swing() {
    // The left foot is up from the trial's first tick and lands 150 ms later: a step;
    // landing after 50 ms would not be.
    for (land_us, steps) in [(150_000, 1), (50_000, 0)] {
        let touchdowns = contacts_by_schedule(&[(0, true, false), (land_us, true, true)], 400);
        assert_eq!(touchdowns.len(), steps, "landing at {land_us} µs");
    }
}

#[test]
fn sections_come_at_half_pi_and_three_half_pi_with_actions_in_range() {
    let models: Box<Models> = bytemuck::zeroed_box();
    let learner = Learner::new(Default::default(), models).unwrap();
    let mut c = Controller::new(ControllerConfig::five_link(), learner);
    c.start_trial(start()).unwrap();
    let events = run(&mut c, &mut Script::new(392_699), 3_000);
    let sections: StdVec<_> = events
        .iter()
        .filter_map(|(t, e)| match e {
            Event::Section {
                section, decision, ..
            } => Some((*t, *section, *decision)),
            _ => None,
        })
        .collect();
    // ω = 8 rad/s from φ = 0 with no phase resetting: φ = π/2 at t = π/16 s ≈ 196.3 ms,
    // then every π/8 s ≈ 392.7 ms.
    assert!(sections.len() >= 7, "{sections:?}");
    for (n, (t, section, decision)) in sections.iter().enumerate() {
        let expected_s = core::f32::consts::PI / 16.0 + n as f32 * core::f32::consts::PI / 8.0;
        assert!(
            (*t as f32 * 1e-6 - expected_s).abs() <= 1.5e-3,
            "section {n} at {t} µs"
        );
        let want = if n % 2 == 0 {
            Section::Mid0
        } else {
            Section::Mid1
        };
        assert_eq!(*section, want);
        assert!(decision.theta_act_rad.abs() <= 0.7);
        // The first section of a trial has no transition to learn from.
        assert_eq!(decision.td_error.is_some(), n > 0);
    }
    // The action chosen at a section drives the swing knee's via-point at the next
    // touchdown (Table III): the controller holds it per leg.
    let last = sections.last().unwrap();
    // Held, not recomputed: bit-equal.
    assert_eq!(
        c.telemetry().theta_act_rad[last.1.swing_leg().index()].to_bits(),
        last.2.theta_act_rad.to_bits()
    );
    assert!(c.total_reward() > 0.5, "reward {}", c.total_reward());
}

#[test]
fn a_trial_succeeds_after_the_step_limit() {
    let mut config = ControllerConfig::five_link();
    config.gait.steps_per_trial = Some(4);
    let mut c = Controller::new(config, FixedPlacement { theta_act_rad: 0.0 });
    c.start_trial(start()).unwrap();
    let events = run(&mut c, &mut Script::new(300_000), 2_000);
    let end = events.iter().find_map(|(t, e)| match e {
        Event::TrialEnded { outcome, steps, .. } => Some((*t, *outcome, *steps)),
        _ => None,
    });
    assert_eq!(end, Some((4 * 300_000 + 2_000, Outcome::Success, 4)));
    assert_eq!(c.mode(), Mode::Ended(Outcome::Success));
}

#[test]
fn the_hip_below_the_reward_height_ends_the_trial_with_the_fall_reward() {
    let models: Box<Models> = bytemuck::zeroed_box();
    let learner = Learner::new(Default::default(), models).unwrap();
    let mut c = Controller::new(ControllerConfig::five_link(), learner);
    c.start_trial(start()).unwrap();
    let mut script = Script::new(390_000);
    run(&mut c, &mut script, 500);
    script.hip_z_m = 0.3;
    let s = script.sensors(500_000);
    let out = c.tick(Instant::from_ticks(500_000), &s);
    assert_eq!(out.command, Command::TorqueOff);
    assert!(matches!(
        out.events[0],
        Event::TrialEnded {
            outcome: Outcome::Fell,
            ..
        }
    ));
    // The only section so far (≈196 ms) was the first of the trial and paid nothing: −1 in all.
    assert!(
        (c.total_reward() + 1.0).abs() < 1e-6,
        "{}",
        c.total_reward()
    );
    // Not a fault: the next trial starts without a reset.
    assert!(c.fault().is_none());
    assert!(c.start_trial(start()).is_ok());
}

#[test]
fn every_fault_turns_torque_off_and_latches_until_reset() {
    type Breaker = fn(&mut Sensors);
    let cases: [(FaultCode, Breaker); 5] = [
        (FaultCode::NonFinite, |s| {
            s.joints[1].value.angle_rad = f32::NAN
        }),
        (FaultCode::OutOfRange, |s| {
            s.joints[2].value.velocity_rad_s = 1e6
        }),
        (FaultCode::Stale, |s| {
            s.joints[0].stamp = Instant::from_ticks(0)
        }),
        (FaultCode::JointLimit, |s| s.joints[3].value.angle_rad = 2.5),
        (FaultCode::Fall, |s| s.hip.value.z_m = 0.1),
    ];
    for (code, breaker) in cases {
        let mut c = Controller::new(
            ControllerConfig::five_link(),
            FixedPlacement { theta_act_rad: 0.0 },
        );
        c.start_trial(start()).unwrap();
        let mut script = Script::new(390_000);
        run(&mut c, &mut script, 100);
        let t = 100_000;
        let mut s = script.sensors(t);
        breaker(&mut s);
        let out = c.tick(Instant::from_ticks(t), &s);
        assert_eq!(out.command, Command::TorqueOff, "{code:?}");
        assert!(
            matches!(out.events[0], Event::Fault(f) if f.code == code),
            "{code:?}"
        );
        assert!(matches!(
            out.events[1],
            Event::TrialEnded { outcome: Outcome::Fault(c), .. } if c == code
        ));
        // A collapse is punished like a fall; a sensor fault is not the gait's doing. No
        // section has paid yet at 100 ms (the first pays nothing anyway).
        let punished = matches!(code, FaultCode::Fall | FaultCode::JointLimit);
        let want = if punished { -1.0 } else { 0.0 };
        assert!(
            (c.total_reward() - want).abs() < 1e-6,
            "{code:?}: {}",
            c.total_reward()
        );
        // Latched: healthy readings keep torque off, a trial cannot start.
        let s = script.sensors(t + 1_000);
        assert_eq!(
            c.tick(Instant::from_ticks(t + 1_000), &s).command,
            Command::TorqueOff
        );
        assert_eq!(c.start_trial(start()), Err(StartError::Faulted(code)));
        // The fault policy: a fall or a joint limit re-arms after the rest; the rest
        // stay latched until an operator clears them.
        if punished {
            assert_eq!(Recovery::of(code), Recovery::AfterRest);
            c.rearm().unwrap();
        } else {
            assert_eq!(Recovery::of(code), Recovery::Operator);
            assert_eq!(c.rearm().map_err(|f| f.code), Err(code));
            assert_eq!(c.start_trial(start()), Err(StartError::Faulted(code)));
            c.reset_fault();
        }
        c.start_trial(start()).unwrap();
        let s = script.sensors(t + 2_000);
        assert!(matches!(
            c.tick(Instant::from_ticks(t + 2_000), &s).command,
            Command::Torques(_)
        ));
    }
}

// An e-stop and a robot error end the trial with the events of any other fault, latch
// until an operator clears them, and take effect on the next tick.
#[test]
fn an_emergency_stop_or_a_robot_error_ends_the_trial_and_latches() {
    type Trip = fn(&mut Controller<FixedPlacement>, Instant) -> Vec<Event, 4>;
    let cases: [(FaultCode, Trip); 2] = [
        (FaultCode::EmergencyStop, |c, now| c.emergency_stop(now)),
        (FaultCode::RobotError, |c, now| c.robot_error(now)),
    ];
    for (code, trip) in cases {
        let mut c = Controller::new(
            ControllerConfig::five_link(),
            FixedPlacement { theta_act_rad: 0.0 },
        );
        c.start_trial(start()).unwrap();
        let mut script = Script::new(390_000);
        run(&mut c, &mut script, 10);
        let events = trip(&mut c, Instant::from_ticks(10_000));
        assert!(
            matches!(events[0], Event::Fault(f) if f.code == code && f.source == Source::Robot),
            "{code:?}: {events:?}"
        );
        assert!(matches!(
            events[1],
            Event::TrialEnded { outcome: Outcome::Fault(c), .. } if c == code
        ));
        assert_eq!(events.len(), 2);
        assert_eq!(c.mode(), Mode::Ended(Outcome::Fault(code)));
        // Not the gait's doing: no fall reward.
        assert_eq!(c.total_reward().to_bits(), 0.0f32.to_bits());
        let s = script.sensors(10_000);
        let out = c.tick(Instant::from_ticks(10_000), &s);
        assert_eq!(out.command, Command::TorqueOff);
        assert!(out.events.is_empty(), "reported once: {:?}", out.events);
        // A second trip reports nothing: the first fault stays the one latched.
        assert!(c.robot_error(Instant::from_ticks(11_000)).is_empty());
        assert_eq!(c.fault().unwrap().code, code);
        assert!(c.rearm().is_err());
        c.reset_fault();
        assert_eq!(c.mode(), Mode::Idle);
        c.start_trial(start()).unwrap();
    }
}

// A foot placement that answers NaN: a policy gone bad.
struct NanPlacement;
impl FootPlacement for NanPlacement {
    fn start_trial(&mut self) {}
    fn section(&mut self, _x: State, _reward: Option<f32>) -> Decision {
        Decision::fixed(f32::NAN)
    }
    fn end_trial(&mut self, _end: TrialEnd) {}
    fn policy_mean(&self, _x: State) -> f32 {
        f32::NAN
    }
    fn work(&mut self) {}
}

// Runs `c` on the script until the first fault; returns it and the tick's command.
fn first_fault<P: FootPlacement>(c: &mut Controller<P>) -> (Fault, u64, Command) {
    let mut script = Script::new(390_000);
    for i in 0..2_000 {
        let t = i * PERIOD_US;
        let out = c.tick(Instant::from_ticks(t), &script.sensors(t));
        if let Some(Event::Fault(f)) = out.events.first() {
            assert!(
                matches!(
                    out.events[1],
                    Event::TrialEnded {
                        outcome: Outcome::Fault(FaultCode::NonFinite),
                        ..
                    }
                ),
                "{:?}",
                out.events
            );
            return (*f, t, out.command);
        }
        assert!(matches!(out.command, Command::Torques(t) if t.0.iter().all(|v| v.is_finite())));
    }
    panic!("no fault in 2 s");
}

// A non-finite value anywhere after the gate is a fault of the stage that made it, in the
// tick that made it: θ_act from the placement, a joint target from the trajectory, a torque
// from the servo. None reaches a motor.
#[test]
fn a_non_finite_value_at_any_stage_trips_the_gate_in_that_tick() {
    // The placement: at the first section (φ = π/2, 390 ms into the first half period).
    let mut c = Controller::new(ControllerConfig::five_link(), NanPlacement);
    c.start_trial(start()).unwrap();
    let (f, t, command) = first_fault(&mut c);
    assert_eq!(
        (f.code, f.source),
        (FaultCode::NonFinite, Source::Stage(Stage::Placement))
    );
    assert_eq!(command, Command::TorqueOff);
    assert!(t > 0, "at the first section, not before: {t} µs");
    assert!(c.rearm().is_err());

    // The trajectory: a NaN θ_act at the start reaches the swing knee's target at once.
    let mut c = Controller::new(
        ControllerConfig::five_link(),
        FixedPlacement { theta_act_rad: 0.0 },
    );
    c.start_trial(TrialStart {
        phase_rad: 0.0,
        theta_act_rad: [f32::NAN, f32::NAN],
    })
    .unwrap();
    let (f, t, command) = first_fault(&mut c);
    assert_eq!(
        (f.code, f.source),
        (FaultCode::NonFinite, Source::Stage(Stage::Trajectory))
    );
    assert_eq!((t, command), (0, Command::TorqueOff));

    // The servo: a NaN gain makes NaN torques from finite targets and readings.
    let mut config = ControllerConfig::five_link();
    config.servo.hip.k_nm_per_rad = f32::NAN;
    let mut c = Controller::new(config, FixedPlacement { theta_act_rad: 0.0 });
    c.start_trial(start()).unwrap();
    let (f, t, command) = first_fault(&mut c);
    assert_eq!(
        (f.code, f.source),
        (FaultCode::NonFinite, Source::Stage(Stage::Servo))
    );
    assert_eq!((t, command), (0, Command::TorqueOff));
}

#[test]
fn mid_step_state_matches_forward_kinematics_and_its_derivative() {
    let c = Controller::new(
        ControllerConfig::five_link(),
        FixedPlacement { theta_act_rad: 0.0 },
    );
    let mut robot = ScriptedRobot::new(Topology::HipsAndKnees);
    // Joint trajectories θ_h(t) = 0.3 − 0.5t, θ_k(t) = 0.2 + 0.4t; stance leg right.
    let angles = |t: f32| (0.3 - 0.5 * t, 0.2 + 0.4 * t);
    let foot_x = |t: f32| {
        // Independent: the foot position from link vectors, hip at the origin.
        let (h, k) = angles(t);
        let knee = (-0.2 * libm::sinf(h), -0.2 * libm::cosf(h));
        (
            knee.0 - 0.2 * libm::sinf(h + k),
            knee.1 - 0.2 * libm::cosf(h + k),
        )
    };
    let t = 0.1f32;
    let (h, k) = angles(t);
    robot.set_joint(
        Joint::HipR,
        JointState {
            angle_rad: h,
            velocity_rad_s: -0.5,
        },
    );
    robot.set_joint(
        Joint::KneeR,
        JointState {
            angle_rad: k,
            velocity_rad_s: 0.4,
        },
    );
    let s = read_sensors(&mut robot).unwrap();
    let x = c.mid_step_state(&s, Leg::Right);
    assert!((x[0] - foot_x(t).0).abs() < 1e-6);
    let eps = 1e-3;
    let rate = (foot_x(t + eps).0 - foot_x(t - eps).0) / (2.0 * eps);
    assert!(
        (x[1] - rate).abs() < 1e-3,
        "ḋ {} vs finite difference {rate}",
        x[1]
    );
    // A hip angle > 0 puts the foot behind the hip: d < 0.
    assert!(x[0] < 0.0);
}

#[test]
fn the_three_link_robot_walks_the_sinusoid_without_the_learner() {
    let mut c = Controller::new(
        ControllerConfig::three_link(),
        FixedPlacement { theta_act_rad: 0.5 },
    );
    c.start_trial(start()).unwrap();
    let mut script = Script::new(314_159);
    script.robot = ScriptedRobot::new(Topology::HipsOnly);
    let mut max_knee_torque = 0.0f32;
    for i in 0..700u64 {
        let s = script.sensors(i * PERIOD_US);
        let out = c.tick(Instant::from_ticks(i * PERIOD_US), &s);
        if let Command::Torques(t) = out.command {
            max_knee_torque = max_knee_torque.max(t.get(Joint::KneeL).abs());
        }
        // At φ = ω̂t the hip targets are ±a sin φ (eqs. 5–6).
        let phi = c.telemetry().phase_rad;
        let a = 10f32.to_radians();
        assert!((c.telemetry().desired_rad[0] - a * libm::sinf(phi)).abs() < 1e-5);
        assert!((c.telemetry().desired_rad[2] + a * libm::sinf(phi)).abs() < 1e-5);
    }
    // Absent joints get no torque at all.
    assert_eq!(max_knee_torque.to_bits(), 0.0f32.to_bits());
}
