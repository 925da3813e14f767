//! The Linux runner (`footfall_controller::runner`) against the simulator's bus nodes on the
//! in-memory bus, without a kernel: the same runner code as `footfall-controller`, the same node
//! code as `footfall-sim can-node`, joined by `MemoryBus` instead of vcan
//! (`hil_runner.rs` is the same over SocketCAN).
//!
//! References: the same trial in process (no bus) for walking; the policies' own constants for
//! the actions; the frames on the wire for what the runner commanded; a trial against an exact
//! copy of itself for the trial restart.

mod runner_rig;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use footfall_controller::runner::{Limits, Runner, StopReason, TrialOutcome};
use footfall_hal::embedded_can::nb::Can;
use footfall_hal::protocol::segmented::{BlobKind, Sender, TransferStatus};
use footfall_hal::protocol::{Message, RawFrame};
use footfall_hal::types::Joint;
use footfall_sim::can_node::MemoryBus;

use runner_rig::*;

const TIMEOUT: Duration = Duration::from_secs(5);

#[test]
fn the_runner_walks_50_steps_over_the_bus_with_a_policy_that_walks_in_process() {
    assert_walks_in_process(THETA_A_RAD);
    let bus = MemoryBus::new();
    let node = NodeThread::spawn(node(bus.port()), |_| {});
    let config = runner_config(Limits::trials(1), TIMEOUT);
    let report = run(bus.port(), config, placement(&config, THETA_A_RAD));
    let mut node = node.finish();
    // What was still on its way to the node when it stopped.
    while node.poll().unwrap() > 0 {}
    let trial = report.trials[0];
    assert_eq!((trial.outcome, trial.steps), (TrialOutcome::Success, 50));
    let walked_m = node.sim().world().state().q[0];
    assert!(
        walked_m > WALKED_50_STEPS_M,
        "over the bus 50 steps cover {walked_m} m"
    );
    assert_eq!(report.stopped_by, Some(StopReason::Trials));
    assert_policy(&report, 1..=1, THETA_A_RAD);
    assert_eq!(report.feedback_timeouts, 0);
    assert_eq!(report.bus.malformed, 0);
    // One COMMAND per cycle, each answered: the node counted every one the runner sent.
    let commands = report.torque_commands + report.torque_off_commands;
    assert_eq!(node.stats().commands, commands);
    // The last COMMAND on the wire is torque-off.
    let log = bus.take_log();
    let last = log
        .iter()
        .rev()
        .find_map(|f| command_of(&RawFrame::from_can(f).unwrap()))
        .unwrap();
    assert!(last.is_torque_off());
}

#[test]
fn trials_restart_from_the_initial_step_and_repeat_exactly() {
    let bus = MemoryBus::new();
    let node = NodeThread::spawn(node(bus.port()), |_| {});
    let mut config = runner_config(Limits::trials(3), TIMEOUT);
    config.controller.gait.steps_per_trial = Some(4);
    let report = run(bus.port(), config, placement(&config, THETA_A_RAD));
    let node = node.finish();
    assert_eq!(report.trials_ended, 3);
    assert_eq!(node.stats().resets, 2, "put back after trials 1 and 2");
    // The robot put back exactly and the controller restarted: each trial is the first again.
    let of = |trial: u32| -> Vec<([u32; 2], u32, u64)> {
        let start = report.trials[trial as usize - 1].start_cycle;
        report
            .sections
            .iter()
            .filter(|s| s.trial == trial)
            .map(|s| {
                (
                    s.x.map(f32::to_bits),
                    s.theta_act_rad.to_bits(),
                    s.cycle - start,
                )
            })
            .collect()
    };
    assert!(!of(1).is_empty());
    assert_eq!(of(1), of(2));
    assert_eq!(of(1), of(3));
    for t in &report.trials {
        assert_eq!((t.outcome, t.steps), (TrialOutcome::Success, 4));
    }
}

#[test]
fn a_policy_blob_sent_over_the_bus_is_used_from_the_next_trial() {
    let bus = MemoryBus::new();
    let node = NodeThread::spawn(node(bus.port()), |_| {});
    // The tool: one segment per COMMAND it sees (ten times the protocol's rate: this bus has
    // no bit time), then it listens for the status.
    let stop = Arc::new(AtomicBool::new(false));
    let tool = {
        let mut port = bus.port();
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || {
            let blob = policy_blob(THETA_B_RAD);
            let mut sender = Sender::new(BlobKind::LearnedState, &blob).unwrap();
            let mut statuses = Vec::new();
            while !stop.load(Ordering::Relaxed) {
                let Ok(frame) = port.receive() else {
                    std::thread::sleep(Duration::from_micros(20));
                    continue;
                };
                match Message::parse(&RawFrame::from_can(&frame).unwrap()) {
                    Ok(Message::Command(_)) => {
                        if let Some(segment) = sender.next() {
                            port.transmit(&segment.to_can().unwrap()).unwrap();
                        }
                    }
                    Ok(Message::BlobStatus(s)) => statuses.push(s.status),
                    _ => {}
                }
            }
            statuses
        })
    };
    let mut config = runner_config(Limits::trials(5), TIMEOUT);
    config.controller.gait.steps_per_trial = Some(8);
    let report = run(bus.port(), config, placement(&config, THETA_A_RAD));
    stop.store(true, Ordering::Relaxed);
    let statuses = tool.join().unwrap();
    node.finish();
    assert_eq!(statuses.first(), Some(&TransferStatus::Ready));
    assert_eq!(statuses.last(), Some(&TransferStatus::Complete));
    assert_eq!(report.blobs.len(), 1, "{:?}", report.blobs);
    let blob = &report.blobs[0];
    assert_eq!(blob.refused, None);
    // 19.6 KB at one segment a cycle: ~2800 cycles, a few trials of 8 steps. The blob is loaded
    // at the start of the first trial after it arrived; that trial and the later ones use it,
    // the earlier ones (one under way when it arrived included) do not.
    let next = report
        .trials
        .iter()
        .find(|t| t.start_cycle > blob.cycle)
        .expect("a trial after the blob arrived")
        .trial;
    assert!((2..5).contains(&next), "loaded at trial {next}");
    assert_eq!(blob.loaded_at_trial, Some(next));
    assert_policy(&report, 1..=next - 1, THETA_A_RAD);
    assert_policy(&report, next..=5, THETA_B_RAD);
    assert_eq!(report.trials[next as usize - 1].blobs_loaded, 1);
    for t in &report.trials {
        assert_eq!((t.outcome, t.steps), (TrialOutcome::Success, 8), "{t:?}");
    }
}

#[test]
fn a_stop_request_ends_the_trial_with_torque_off_as_the_last_command() {
    let bus = MemoryBus::new();
    let walking = Arc::new(AtomicBool::new(false));
    let seen = Arc::clone(&walking);
    let node = NodeThread::spawn(node(bus.port()), move |node| {
        if node.is_torque_on() {
            seen.store(true, Ordering::Relaxed);
        }
    });
    let config = runner_config(Limits::default(), TIMEOUT);
    let stop = Arc::new(AtomicBool::new(false));
    let runner = {
        let stop = Arc::clone(&stop);
        let port = bus.port();
        std::thread::spawn(move || {
            let mut runner = Runner::new(port, config, placement(&config, THETA_A_RAD));
            runner.run(&stop, |_, _| {}).unwrap()
        })
    };
    // What a SIGINT does: the handler sets the flag while the robot walks.
    while !walking.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(Duration::from_millis(200));
    stop.store(true, Ordering::Relaxed);
    let report = runner.join().unwrap();
    let node = node.finish();
    assert_eq!(report.stopped_by, Some(StopReason::Signal));
    assert_eq!(report.trials[0].outcome, TrialOutcome::Stopped);
    assert!(report.torque_commands > 0);
    let commands: Vec<_> = bus
        .take_log()
        .iter()
        .filter_map(|f| command_of(&RawFrame::from_can(f).unwrap()))
        .collect();
    assert!(commands.last().unwrap().is_torque_off());
    // The node applied it: no torque after the runner is gone.
    let mut node = node;
    node.poll().unwrap();
    assert!(!node.is_torque_on());
}

#[test]
fn learning_on_the_bus_saves_the_learned_state_after_every_trial() {
    use footfall_controller::cli::PolicySaver;
    use footfall_controller::runner::Placement;
    use footfall_firmware::learner::Models;
    use footfall_firmware::params::{self, Contents, Target};

    let dir = temp_dir("learn-bus");
    let bus = MemoryBus::new();
    let node = NodeThread::spawn(node(bus.port()), |_| {});
    let mut config = runner_config(Limits::trials(3), TIMEOUT);
    config.controller.gait.steps_per_trial = Some(6);
    let mut saver = PolicySaver::new(&dir, config.fingerprint());
    let mut runner = Runner::new(
        bus.port(),
        config,
        Placement::learner(config.learner).unwrap(),
    );
    let mut ended = Vec::new();
    let report = runner
        .run(&AtomicBool::new(false), |record, controller| {
            ended.push(record.trial);
            saver.save(controller);
        })
        .unwrap();
    node.finish();
    let skipped = saver.skipped;
    let written = saver.finish(runner.controller()).unwrap();
    assert_eq!(ended, [1, 2, 3]);
    // Every trial's save was written or skipped; a skipped last save is written at the end.
    assert!(
        (3 - skipped..=4 - skipped).contains(&written),
        "{written} written, {skipped} skipped"
    );
    // The file is the learner's state after its last save: every model, its trial count, and
    // the very numbers the runner holds.
    let blob = std::fs::read(dir.join("policy.bin")).unwrap();
    let mut models = Models::new_boxed(&config.learner).unwrap();
    let loaded = params::decode(&blob, config.fingerprint(), Target::Models(&mut models)).unwrap();
    assert_eq!(loaded.contents, Contents::ALL);
    assert_eq!(loaded.trials, 3);
    let learned = runner.controller().placement().models().unwrap();
    assert!(learned.value.trained_count() > 0, "nothing was learned");
    assert_eq!(models.value.trained_count(), learned.value.trained_count());
    // Explored: the actions are not all the untrained policy's 0.
    assert!(report.sections.iter().any(|s| s.theta_act_rad.abs() > 1e-3));
    let _ = std::fs::remove_dir_all(&dir);
}

/// What `footfall-sim learn` wrote (the board's default policy, `policy-1.fflp` of the default
/// run) walks over the bus with the runner's defaults: the `learning` profile it was learned
/// with, the bus's sensing (the codec's resolution, the drives' readings one period old). The
/// reference is the same policy in process (`tests/tests/learning.rs`: 50 steps).
#[test]
fn the_policy_learn_wrote_walks_50_steps_over_the_bus_with_the_default_profile() {
    use footfall_controller::runner::{Pacing, Placement, RunnerConfig};
    let blob = include_bytes!("../../firmware/boards/nucleo-f446re/policy/default.fflp");
    let bus = MemoryBus::new();
    let node = NodeThread::spawn(node(bus.port()), |_| {});
    let mut config = RunnerConfig::five_link();
    config.pacing = Pacing::Lockstep {
        feedback_timeout: TIMEOUT,
    };
    config.limits = Limits::trials(1);
    let mut placement = Placement::policy_only(&config.learner).unwrap();
    placement.load(blob, config.fingerprint()).unwrap();
    let report = run(bus.port(), config, placement);
    let mut node = node.finish();
    while node.poll().unwrap() > 0 {}
    let trial = report.trials[0];
    let walked_m = node.sim().world().state().q[0];
    println!(
        "learned policy over the bus: {:?} after {} steps, {walked_m:.2} m",
        trial.outcome, trial.steps
    );
    assert_eq!((trial.outcome, trial.steps), (TrialOutcome::Success, 50));
    assert!(walked_m > WALKED_50_STEPS_M, "50 steps cover {walked_m} m");
}

/// A drive that restarts mid-walk (its boot heartbeat: state Boot, sequence 0) is a drive the
/// controller knows nothing of any more: the bus client refuses its joint, the controller latches
/// RobotError, and torque goes off at once; the trials halt until the runner is restarted.
#[test]
fn a_drive_that_restarts_mid_walk_gets_torque_off_at_its_boot_heartbeat_and_halts_the_trials() {
    const WALK_CYCLES: u64 = 500;
    let bus = MemoryBus::new();
    let mut walked = 0u64;
    let node = NodeThread::spawn(node(bus.port()), move |node| {
        if !node.is_holding() {
            walked += 1;
            if walked == WALK_CYCLES {
                node.reboot_drive(Joint::KneeR).expect("boot heartbeat");
            }
        }
    });
    let config = runner_config(Limits::trials(1), TIMEOUT);
    let report = run(bus.port(), config, placement(&config, THETA_A_RAD));
    node.finish();
    assert_eq!(
        report.trials[0].outcome,
        TrialOutcome::Fault(6),
        "RobotError"
    );
    assert_eq!(report.fault, Some(6));
    assert!(report.halted);
    assert_eq!(report.bus.node_restarts, 1);
    let log: Vec<RawFrame> = bus
        .take_log()
        .iter()
        .map(|f| RawFrame::from_can(f).unwrap())
        .collect();
    let booted = first_boot_heartbeat(&log).expect("the boot heartbeat on the wire");
    let before = log[..booted].iter().rev().find_map(command_of).unwrap();
    assert!(!before.is_torque_off(), "the robot was walking");
    let after: Vec<_> = log[booted..].iter().filter_map(command_of).collect();
    // In lockstep the runner may have its cycle's answers, and tick with torque, before the
    // boot heartbeat (sent after them) is in: one COMMAND at most, then torque-off only.
    let with_torque = after.iter().take_while(|c| !c.is_torque_off()).count();
    assert!(
        with_torque <= 1,
        "{with_torque} torque COMMANDs after the restart"
    );
    assert!(after[with_torque..].iter().all(|c| c.is_torque_off()));
    println!(
        "restarted drive: {with_torque} torque COMMAND(s) after its boot heartbeat, then torque-off"
    );
}
