//! Records the fixtures of the Cortex-M4F replay test (`firmware/qemu/`): a sensor log of one
//! simulated trial of the 5-link robot under the firmware controller, and the policy it was
//! walking with.
//!
//! `cargo run --release -p footfall-sim --example record_sensor_log -- [TRIALS] [TICKS] [SEED]`
//!
//! 1. Learns `TRIALS` trials (default 30) from fresh models with seed `SEED` (default 5), as
//!    `learn` does (Section IV-A: flat ground, the `learning` profile's controller and learner).
//! 2. (The replay runs the board's default policy, `learn`'s `policy-1.fflp`, not this one:
//!    the log is replayed open loop, so any policy of the profile replays it.)
//! 3. Walks one more learning trial from the initial step and writes what the sensors read at
//!    each of its first `TICKS` ticks (default 3000): `firmware/qemu/fixtures/sensor_log.ffsl`
//!    (format in `firmware/qemu/src/replay.rs`).
//!
//! The log is replayed open loop: the torques in the replay need not be those the simulator
//! applied, only the same on the host and on the target.
use std::path::Path;

use footfall_firmware::controller::{Controller, Event, Mode};
use footfall_firmware::learner::{Learner, LearnerConfig, Models};
use footfall_hal::robot::{apply, read_sensors};
use footfall_sim::experiments::walk::{InitialStep, ground_sim, run_trial};
use footfall_sim::model::RobotModel;
use footfall_sim::robot::SimRobot;

#[path = "../../firmware/qemu/src/replay.rs"]
#[allow(
    dead_code,
    reason = "the recorder writes logs; the readers are for the replays"
)]
mod replay;

fn main() -> anyhow::Result<()> {
    let arg = |i: usize, default: u64| -> anyhow::Result<u64> {
        std::env::args()
            .nth(i)
            .map_or(Ok(default), |a| a.parse().map_err(anyhow::Error::from))
    };
    let (trials, ticks, seed) = (arg(1, 30)? as u32, arg(2, 3000)? as usize, arg(3, 5)?);
    let out_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../firmware/qemu/fixtures");
    std::fs::create_dir_all(&out_dir)?;

    // 1. Learn.
    let config = replay::profile().controller;
    let learner_config = LearnerConfig {
        seed,
        ..replay::profile().learner
    };
    let step = InitialStep::default();
    let model = RobotModel::five_link();
    let fresh = || SimRobot::new(ground_sim(model.clone(), 0.0, step.state(&model, 0.0)));
    let models = Models::new_boxed(&learner_config).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let learner = Learner::new(learner_config, models).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let mut controller = Controller::new(config, learner);
    for trial in 1..=trials {
        let mut robot = fresh()?;
        // A trial that drove a joint past its limit latched a fault; the next starts afresh.
        controller.reset_fault();
        let record = run_trial(
            &mut robot,
            &mut controller,
            step.trial_start(),
            60.0,
            |_| {},
        )?;
        eprintln!(
            "trial {trial}: {} steps, reward {:.2}",
            record.steps, record.total_reward
        );
    }

    // 3. One more trial, its sensors recorded tick by tick (the loop of walk::run_trial).
    let mut robot = fresh()?;
    let start = step.trial_start();
    controller.reset_fault();
    controller
        .start_trial(start)
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let mut log = vec![0u8; replay::HEADER_LEN];
    let (mut touchdowns, mut sections) = (0, 0);
    for _ in 0..ticks {
        let sensors = read_sensors(&mut robot)?;
        let mut record = [0u8; replay::TICK_LEN];
        replay::write_tick(&mut record, &sensors).map_err(|e| anyhow::anyhow!("{e:?}"))?;
        log.extend_from_slice(&record);
        let out = controller.tick(sensors.now, &sensors);
        for event in &out.events {
            match event {
                Event::Touchdown { .. } => touchdowns += 1,
                Event::Section { .. } => sections += 1,
                _ => {}
            }
        }
        apply(&mut robot, &out.command)?;
        if controller.mode() != Mode::Walking {
            eprintln!("the recorded trial ended: {:?}", controller.mode());
            break;
        }
        robot.step()?;
    }
    let n = (log.len() - replay::HEADER_LEN) / replay::TICK_LEN;
    replay::write_header(&mut log, model.topology(), &start, n as u32);
    std::fs::write(out_dir.join("sensor_log.ffsl"), &log)?;
    eprintln!(
        "recorded {n} ticks ({} bytes): {touchdowns} touchdowns, {sections} sections",
        log.len()
    );
    Ok(())
}
