//! The same inputs give bit-identical trajectories: the simulated robot with noisy, quantized
//! sensors, walking-ish on a slope under a PD servo that reads those sensors, run twice.

use footfall_firmware::trajectory::{FiveLinkPattern, stance_leg};
use footfall_hal::robot::{JointMotors, read_sensors};
use footfall_hal::types::{Joint, JointTorques, Sensors};
use footfall_sim::model::RobotModel;
use footfall_sim::robot::{SensorConfig, SimConfig, SimRobot};
use footfall_sim::world::{State, WorldConfig};

fn config(seed: u64) -> SimConfig {
    let model = RobotModel::five_link();
    let slope_rad = 1f64.to_radians();
    let initial = State::double_support(&model, slope_rad, 0.35, 0.3);
    SimConfig {
        model,
        world: WorldConfig {
            slope_rad,
            ..WorldConfig::default()
        },
        sensors: SensorConfig {
            encoder_counts_per_rev: Some(4096),
            angle_noise_std_rad: 2e-3,
            velocity_noise_std_rad_s: 2e-2,
            seed,
            ..SensorConfig::default()
        },
        initial,
    }
}

/// Every tick's true state and sensor snapshot, as bits.
fn run(robot: &mut SimRobot, ticks: usize) -> Vec<(Vec<u64>, Sensors)> {
    let pattern = FiveLinkPattern::default();
    let mut log = Vec::new();
    for _ in 0..ticks {
        let sensors = read_sensors(robot).unwrap();
        let phase = (10.0 * robot.time_s()) as f32;
        let desired = pattern.desired(phase, [0.2; 2]);
        let stance_knee = Joint::knee(stance_leg(phase));
        let mut torques = JointTorques::ZERO;
        for j in Joint::ALL {
            let k = if j == stance_knee { 8.0 } else { 2.0 };
            let s = sensors.joint(j);
            torques.set(
                j,
                k * (desired[j.index()] - s.angle_rad) - 0.05 * s.velocity_rad_s,
            );
        }
        robot.set_torques(&torques).unwrap();
        robot.step().unwrap();
        let state = robot.world().state();
        let bits = state
            .q
            .iter()
            .chain(&state.qd)
            .map(|v| v.to_bits())
            .collect();
        log.push((bits, sensors));
    }
    log
}

#[test]
fn two_runs_of_one_configuration_are_bit_identical() {
    let mut a = SimRobot::new(config(7)).unwrap();
    let mut b = SimRobot::new(config(7)).unwrap();
    let (la, lb) = (run(&mut a, 3000), run(&mut b, 3000));
    assert!(la == lb, "the runs diverged");
    // The run did make contact and move: the comparison is not of two resting robots.
    assert!(a.world().state().q[0].abs() > 0.05);
    // A copy taken mid-run continues exactly as the original.
    let mut c = a.clone();
    assert!(run(&mut a, 500) == run(&mut c, 500));
}

#[test]
fn another_noise_seed_gives_another_run() {
    let mut a = SimRobot::new(config(7)).unwrap();
    let mut b = SimRobot::new(config(8)).unwrap();
    assert!(run(&mut a, 200) != run(&mut b, 200));
}
