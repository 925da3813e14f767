//! Simulated control ticks per second for the 5-link robot walking-ish on the ground.
//!
//! One iteration is one simulated second (1000 ticks at 1 kHz) from a double-support start,
//! driven by the paper's PD servo (eq. 8: k = 2, stance knee 8, b = 0.05) towards the Table III
//! pattern with the phase advancing at 10 rad/s: contacts open and close as in walking. The
//! throughput criterion prints is ticks per second; the real-time factor is that divided by
//! 1000. `cargo bench -p footfall-sim --bench sim_step`.

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use footfall_firmware::trajectory::{FiveLinkPattern, stance_leg};
use footfall_hal::robot::{JointMotors, read_sensors};
use footfall_hal::types::{Joint, JointTorques};
use footfall_sim::model::RobotModel;
use footfall_sim::robot::{SensorConfig, SimConfig, SimRobot};
use footfall_sim::world::{State, World, WorldConfig};
use std::hint::black_box;

const TICKS_PER_ITERATION: u64 = 1000;
// Eq. (8) gains and the 3-link example's ω = 10 rad/s (T = 0.63 s per step pair).
const OMEGA_RAD_S: f64 = 10.0;
const THETA_ACT_RAD: f32 = 0.17;

fn start() -> (RobotModel, WorldConfig, State) {
    let model = RobotModel::five_link();
    let config = WorldConfig::default();
    let initial = State::double_support(&model, config.slope_rad, 0.35, 0.2);
    (model, config, initial)
}

/// Eq. (8) towards the Table III pattern at phase ω t.
fn pd_torques(pattern: &FiveLinkPattern, t_s: f64, q: &[f64; 4], qd: &[f64; 4]) -> [f64; 4] {
    let phase = (OMEGA_RAD_S * t_s) as f32;
    let desired = pattern.desired(phase, [THETA_ACT_RAD; 2]);
    let stance_knee = Joint::knee(stance_leg(phase));
    Joint::ALL.map(|j| {
        let k = if j == stance_knee { 8.0 } else { 2.0 };
        let i = j.index();
        k * (f64::from(desired[i]) - q[i]) - 0.05 * qd[i]
    })
}

fn bench(c: &mut Criterion) {
    let pattern = FiveLinkPattern::default();
    let mut group = c.benchmark_group("five_link_walking_pattern");
    group.throughput(Throughput::Elements(TICKS_PER_ITERATION));

    group.bench_function("world_step_tick", |b| {
        b.iter_batched(
            || {
                let (model, config, initial) = start();
                World::new(model, config, initial).unwrap()
            },
            |mut world| {
                for _ in 0..TICKS_PER_ITERATION {
                    let s = world.state();
                    let q = [s.q[2], s.q[3], s.q[4], s.q[5]];
                    let qd = [s.qd[2], s.qd[3], s.qd[4], s.qd[5]];
                    let tau = pd_torques(&pattern, world.time_s(), &q, &qd);
                    world.step_tick(&tau).unwrap();
                }
                black_box(world.state())
            },
            BatchSize::SmallInput,
        )
    });

    group.bench_function("sim_robot_through_the_hal", |b| {
        b.iter_batched(
            || {
                let (model, world, initial) = start();
                SimRobot::new(SimConfig {
                    model,
                    world,
                    sensors: SensorConfig {
                        angle_noise_std_rad: 1e-3,
                        velocity_noise_std_rad_s: 1e-2,
                        encoder_counts_per_rev: Some(4096),
                        ..SensorConfig::default()
                    },
                    initial,
                })
                .unwrap()
            },
            |mut robot| {
                for _ in 0..TICKS_PER_ITERATION {
                    let sensors = read_sensors(&mut robot).unwrap();
                    let q = Joint::ALL.map(|j| f64::from(sensors.joint(j).angle_rad));
                    let qd = Joint::ALL.map(|j| f64::from(sensors.joint(j).velocity_rad_s));
                    let tau = pd_torques(&pattern, robot.time_s(), &q, &qd);
                    robot
                        .set_torques(&JointTorques(tau.map(|t| t as f32)))
                        .unwrap();
                    robot.step().unwrap();
                }
                black_box(robot.world().state())
            },
            BatchSize::SmallInput,
        )
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
