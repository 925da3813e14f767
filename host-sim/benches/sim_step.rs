//! Simulated control ticks per second for the 5-link robot walking-ish on the ground.
//!
//! Three cases: the world alone, the world through the HAL with noisy sensors, and the firmware
//! controller in the loop (`firmware_controller_in_the_loop`, the figure the README reports).
//!
//! One iteration is one simulated second (1000 ticks at 1 kHz) from a double-support start,
//! driven by the paper's PD servo (eq. 8: k = 2, stance knee 8, b = 0.05) towards the Table III
//! pattern with the phase advancing at 10 rad/s: contacts open and close as in walking. The
//! throughput criterion prints is ticks per second; the real-time factor is that divided by
//! 1000. On a machine shared with other work the wall time includes waiting for a core, so the
//! bench ends with the real-time factor measured on the process's CPU time as well.
//! `cargo bench -p footfall-sim --bench sim_step`.

mod common;
use common::process_cpu_time_s;
use criterion::{BatchSize, Criterion, Throughput, criterion_group};
use footfall_firmware::controller::{Controller, ControllerConfig, FixedPlacement, Mode};
use footfall_firmware::trajectory::{FiveLinkPattern, stance_leg};
use footfall_hal::robot::{JointMotors, apply, read_sensors};
use footfall_hal::types::{Joint, JointTorques};
use footfall_sim::experiments::walk::{InitialStep, ground_sim};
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
    // The case that matters: the firmware controller itself in the loop (safety gate, gait events,
    // oscillator, sections, Table III, servo), walking from the learning runs' initial step and
    // put back there whenever a trial ends, as `learn` does between trials.
    group.bench_function("firmware_controller_in_the_loop", |b| {
        let model = RobotModel::five_link();
        let step = InitialStep::default();
        let initial = step.state(&model, 0.0);
        let mut config = ControllerConfig::five_link();
        config.gait.steps_per_trial = None;
        b.iter_batched(
            || {
                let robot = SimRobot::new(ground_sim(model.clone(), 0.0, initial)).unwrap();
                let controller = Controller::new(config, FixedPlacement { theta_act_rad: 0.2 });
                (robot, controller)
            },
            |(mut robot, mut controller)| {
                for _ in 0..TICKS_PER_ITERATION {
                    if controller.mode() != Mode::Walking {
                        robot.set_state(initial).unwrap();
                        controller.reset_fault();
                        controller.start_trial(step.trial_start()).unwrap();
                    }
                    let sensors = read_sensors(&mut robot).unwrap();
                    let out = controller.tick(sensors.now, &sensors);
                    apply(&mut robot, &out.command).unwrap();
                    robot.step().unwrap();
                }
                black_box(robot.world().state())
            },
            BatchSize::SmallInput,
        )
    });
    group.finish();
}

/// The real-time factor from CPU time rather than wall time: on a machine shared with other
/// work, wall time counts the time this process waited for a core.
fn cpu_time_real_time_factor() {
    let pattern = FiveLinkPattern::default();
    let simulated_s = 600.0;
    let Some(start_s) = process_cpu_time_s() else {
        return;
    };
    let wall = std::time::Instant::now();
    let mut ticks = 0u64;
    while (ticks as f64) * 1e-3 < simulated_s {
        let (model, config, initial) = start();
        let mut world = World::new(model, config, initial).unwrap();
        for _ in 0..TICKS_PER_ITERATION {
            let s = world.state();
            let q = [s.q[2], s.q[3], s.q[4], s.q[5]];
            let qd = [s.qd[2], s.qd[3], s.qd[4], s.qd[5]];
            let tau = pd_torques(&pattern, world.time_s(), &q, &qd);
            world.step_tick(&tau).unwrap();
        }
        black_box(world.state());
        ticks += TICKS_PER_ITERATION;
    }
    let wall_s = wall.elapsed().as_secs_f64();
    let cpu_s = process_cpu_time_s().unwrap_or(start_s) - start_s;
    println!(
        "five_link_walking_pattern/world_step_tick: {simulated_s} s simulated in {cpu_s:.2} s of CPU \
         ({wall_s:.2} s wall): {:.0}× real time on CPU time, {:.0}× on wall time, {:.0} ns CPU per tick",
        simulated_s / cpu_s,
        simulated_s / wall_s,
        cpu_s / ticks as f64 * 1e9
    );
}

criterion_group!(benches, bench);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    cpu_time_real_time_factor();
}
