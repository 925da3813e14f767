//! The simulated robot's hardware boundary: torque limits, torque-off, sensor noise and
//! quantization, foot switches, the boom, time stamps.

use footfall_hal::robot::{
    Boom, Error, ErrorKind, FootContacts, JointEncoders, JointMotors, Robot, read_sensors,
};
use footfall_hal::types::{Instant, Joint, JointTorques, Leg};
use footfall_sim::model::RobotModel;
use footfall_sim::robot::{SensorConfig, SimConfig, SimRobot};
use footfall_sim::world::{Mode, State, World, WorldConfig};

fn hanging(model: RobotModel, sensors: SensorConfig) -> SimRobot {
    let world = WorldConfig {
        mode: Mode::Stand {
            hip_x_m: 0.0,
            hip_z_m: 1.0,
        },
        ..WorldConfig::default()
    };
    SimRobot::new(SimConfig {
        model,
        world,
        sensors,
        initial: State::hanging(0.0, 1.0),
    })
    .unwrap()
}

#[test]
fn torques_beyond_the_limit_are_clamped_and_reported() {
    let model = RobotModel::five_link();
    let limit = model.hip_torque_limit_nm;
    let mut robot = hanging(model.clone(), SensorConfig::default());
    let command = [2.0 * limit, 0.5, -3.0 * limit, 0.0];
    robot
        .set_torques(&JointTorques(command.map(|t| t as f32)))
        .unwrap();
    robot.step().unwrap();
    let applied = robot.last_applied_torques();
    assert_eq!(robot.torque_limited(), [true, false, true, false]);
    assert!((applied[0] - limit).abs() < 1e-12 && (applied[2] + limit).abs() < 1e-12);
    assert!((applied[1] - 0.5).abs() < 1e-12);
    // The world moved exactly as under the clamped torques.
    let mut world = World::new(model, *robot.world().config(), State::hanging(0.0, 1.0)).unwrap();
    world.step_tick(&applied).unwrap();
    assert!(world.state() == robot.world().state());
}

#[test]
fn torque_off_leaves_the_joints_free_and_a_nan_command_switches_off() {
    let mut robot = hanging(RobotModel::five_link(), SensorConfig::default());
    robot.set_torques(&JointTorques([1.0; 4])).unwrap();
    robot.torque_off().unwrap();
    robot.step().unwrap();
    assert_eq!(
        robot.last_applied_torques().map(f64::to_bits),
        [0.0f64.to_bits(); 4]
    );
    assert!(robot.is_torque_off());
    robot.set_torques(&JointTorques([1.0; 4])).unwrap();
    let err = robot
        .set_torques(&JointTorques([0.0, f32::NAN, 0.0, 0.0]))
        .unwrap_err();
    assert_eq!(err.kind(), ErrorKind::OutOfRange);
    assert!(robot.is_torque_off(), "a bad command turns the motors off");
}

#[test]
fn a_robot_without_knees_has_no_knee_readings() {
    let mut robot = hanging(RobotModel::three_link(), SensorConfig::default());
    assert_eq!(
        robot.read_joint(Joint::KneeL).unwrap_err().kind(),
        ErrorKind::Unsupported
    );
    // The HAL's snapshot reads only the joints present.
    let sensors = read_sensors(&mut robot).unwrap();
    assert_eq!(sensors.topology.joints(), &[Joint::HipL, Joint::HipR]);
}

#[test]
fn encoder_noise_has_the_configured_spread() {
    let sensors = SensorConfig {
        angle_noise_std_rad: 0.01,
        velocity_noise_std_rad_s: 0.1,
        seed: 3,
        ..SensorConfig::default()
    };
    // Hanging straight at rest, the true angles and rates stay zero.
    let mut robot = hanging(RobotModel::five_link(), sensors);
    let n = 4000;
    let (mut sum, mut sum_sq, mut sum_v_sq) = (0.0, 0.0, 0.0);
    for _ in 0..n {
        robot.step().unwrap();
        let s = robot.read_joint(Joint::KneeR).unwrap().value;
        let (a, v) = (f64::from(s.angle_rad), f64::from(s.velocity_rad_s));
        sum += a;
        sum_sq += a * a;
        sum_v_sq += v * v;
    }
    let mean = sum / n as f64;
    let std = (sum_sq / n as f64 - mean * mean).sqrt();
    let v_std = (sum_v_sq / n as f64).sqrt();
    // Sample standard deviation of n Gaussian draws: relative spread ≈ 1/√(2n) = 1.1 %.
    assert!((std - 0.01).abs() < 0.05 * 0.01, "angle std {std}");
    assert!((v_std - 0.1).abs() < 0.05 * 0.1, "velocity std {v_std}");
    assert!(mean.abs() < 4.0 * 0.01 / (n as f64).sqrt(), "mean {mean}");
    assert!(robot.world().state().q[5].abs() < 1e-12);
}

#[test]
fn quantized_angles_are_whole_counts_within_half_a_count() {
    let counts = 1000;
    let count_rad = core::f64::consts::TAU / f64::from(counts);
    let sensors = SensorConfig {
        encoder_counts_per_rev: Some(counts),
        ..SensorConfig::default()
    };
    let model = RobotModel::five_link();
    let world = WorldConfig {
        mode: Mode::Stand {
            hip_x_m: 0.0,
            hip_z_m: 1.0,
        },
        ..WorldConfig::default()
    };
    let mut initial = State::hanging(0.0, 1.0);
    initial.q[2] = 0.5;
    initial.q[3] = 0.2;
    let mut robot = SimRobot::new(SimConfig {
        model,
        world,
        sensors,
        initial,
    })
    .unwrap();
    for _ in 0..300 {
        robot.step().unwrap();
        let truth = robot.world().state().q[2];
        let read = f64::from(robot.read_joint(Joint::HipL).unwrap().value.angle_rad);
        let in_counts = read / count_rad;
        assert!((in_counts - in_counts.round()).abs() < 1e-4, "{in_counts}");
        assert!((read - truth).abs() <= 0.5 * count_rad + 1e-6);
    }
}

#[test]
fn foot_switches_close_under_load_above_the_threshold() {
    let model = RobotModel::five_link();
    let weight_n = model.total_mass_kg() * 9.81;
    for (threshold_n, closed) in [(2.0, true), (0.6 * weight_n, false)] {
        let mut robot = SimRobot::new(SimConfig {
            model: model.clone(),
            world: WorldConfig::default(),
            sensors: SensorConfig {
                contact_force_threshold_n: threshold_n,
                ..SensorConfig::default()
            },
            initial: State::standing(&model, 0.0),
        })
        .unwrap();
        // Standing on straight legs held by PD: each foot carries half the weight.
        for _ in 0..500 {
            let s = robot.world().state();
            let tau = Joint::ALL.map(|j| {
                let i = 2 + j.index();
                (-50.0 * s.q[i] - 1.0 * s.qd[i]) as f32
            });
            robot.set_torques(&JointTorques(tau)).unwrap();
            robot.step().unwrap();
        }
        for leg in Leg::BOTH {
            assert_eq!(
                robot.read_contact(leg).unwrap().value,
                closed,
                "{threshold_n} N"
            );
        }
    }
}

#[test]
fn the_boom_reads_the_hip_and_stamps_are_simulated_time() {
    let model = RobotModel::five_link();
    let slope_rad = 0.05;
    let mut initial = State::standing(&model, slope_rad);
    initial.q[0] = 0.3;
    let mut robot = SimRobot::new(SimConfig {
        model,
        world: WorldConfig {
            slope_rad,
            ..WorldConfig::default()
        },
        sensors: SensorConfig::default(),
        initial,
    })
    .unwrap();
    for _ in 0..25 {
        robot.step().unwrap();
    }
    let hip = robot.read_hip().unwrap();
    assert_eq!(hip.stamp, Instant::from_ticks(25_000));
    assert_eq!(robot.now(), Instant::from_ticks(25_000));
    let s = robot.world().state();
    assert!((f64::from(hip.value.x_m) - s.q[0]).abs() < 1e-6);
    // Height above the ground below the hip, not the world z.
    let above = s.q[1] + s.q[0] * slope_rad.tan();
    assert!((f64::from(hip.value.z_m) - above).abs() < 1e-6);
}

// A robot whose readings lag 3 periods reads, each period, what an identical robot without the
// lag read 3 periods before (the same motion: both get the same torques), stamped now, when
// they come out of the delay line (a reading's time is its arrival); its clock is still now.
#[test]
fn readings_held_back_n_periods_are_the_readings_of_n_periods_before() {
    let lag = 3;
    let model = RobotModel::five_link();
    let mut prompt = hanging(model.clone(), SensorConfig::default());
    let mut late = hanging(
        model,
        SensorConfig {
            delay_periods: lag,
            ..SensorConfig::default()
        },
    );
    let torques = JointTorques([0.5, -0.3, 0.8, -0.2]);
    prompt.set_torques(&torques).unwrap();
    late.set_torques(&torques).unwrap();
    let mut history = vec![read_sensors(&mut prompt).unwrap()];
    for k in 1..=50usize {
        prompt.step().unwrap();
        late.step().unwrap();
        history.push(read_sensors(&mut prompt).unwrap());
        let read = read_sensors(&mut late).unwrap();
        // Before the lag has passed, the delay line holds the start's sample.
        let then = &history[k.saturating_sub(lag as usize)];
        // The values of then, the stamps of now.
        let value = |s: &footfall_hal::types::Sample<_>| s.value;
        assert_eq!(
            read.joints.map(|s| s.value),
            then.joints.map(|s| s.value),
            "period {k}"
        );
        assert_eq!(value(&read.hip), value(&then.hip), "period {k}");
        assert_eq!(
            read.contacts.map(|s| s.value),
            then.contacts.map(|s| s.value),
            "period {k}"
        );
        let stamps = read.joints.iter().map(|s| s.stamp).chain([read.hip.stamp]);
        assert!(
            stamps
                .chain(read.contacts.map(|s| s.stamp))
                .all(|t| t == prompt.now())
        );
        assert_eq!(late.now(), prompt.now());
    }
    // The motion is real: the knees have moved by more than a count of any encoder.
    let moved = history[50].joints[Joint::KneeL.index()].value.angle_rad
        - history[0].joints[Joint::KneeL.index()].value.angle_rad;
    assert!(moved.abs() > 1e-3, "knee moved {moved} rad");
}

// Footfall's drive (16 384 counts, the velocity from a 1000 rad/s tracking loop at 8 kHz) on a
// joint swinging freely: the estimate follows the true velocity to within what its lag of
// about 2/ω = 2 ms and the counts allow, and never reads the true velocity exactly.
#[test]
fn the_drive_estimates_the_velocity_from_its_counts() {
    let model = RobotModel::five_link();
    let mut truth = hanging(model.clone(), SensorConfig::default());
    let mut drive = hanging(model, SensorConfig::footfall_drive());
    let torques = JointTorques([0.0, 0.02, 0.0, -0.02]);
    truth.set_torques(&torques).unwrap();
    drive.set_torques(&torques).unwrap();
    let (mut worst, mut exact) = (0.0f32, 0);
    let mut peak = 0.0f32;
    for _ in 0..200 {
        truth.step().unwrap();
        drive.step().unwrap();
        let v = truth.read_joint(Joint::KneeL).unwrap().value;
        let d = drive.read_joint(Joint::KneeL).unwrap().value;
        // The angle is the true one to within half a count.
        let count = core::f32::consts::TAU / 16_384.0;
        assert!((d.angle_rad - v.angle_rad).abs() <= 0.5 * count + 1e-6);
        peak = peak.max(v.velocity_rad_s.abs());
        worst = worst.max((d.velocity_rad_s - v.velocity_rad_s).abs());
        exact += usize::from(d.velocity_rad_s.to_bits() == v.velocity_rad_s.to_bits());
    }
    assert!(peak > 1.0, "the knee swings at up to {peak} rad/s");
    // Acceleration a lags the estimate by about 2a/ω: bounded by a fraction of the swing.
    assert!(worst < 0.1 * peak, "worst error {worst} rad/s of {peak}");
    assert!(worst > 0.0 && exact < 10, "{exact} exact readings");
}
