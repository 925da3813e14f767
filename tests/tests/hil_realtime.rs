//! Hardware in the loop on vcan, in real time: `footfall-controller` on 1 kHz absolute deadlines
//! (SCHED_FIFO, locked memory) against `footfall-sim can-node --realtime`, each in a thread of
//! this binary, which runs in a VM of its own (`.ci/vm/hil.sh`), away from the lockstep tests.
//!
//! A timed test would measure the machine, not the code: under TCG emulation on a shared CI
//! machine the loop's lateness says little about a PREEMPT_RT board. So this test checks what the
//! runner must do whatever the machine — run the requested cycles on its deadlines, account for
//! every one of them in the jitter report, end with torque-off — and prints the figures for the
//! README's table.

mod runner_rig;

use std::sync::atomic::AtomicBool;

use clap::Parser;
use footfall_controller::cli::{self as controller_cli, Cli};
use footfall_controller::runner::StopReason;

use runner_rig::vcan::{Monitor, NodeCli, Vcan};
use runner_rig::*;

/// 3 s at 1 kHz.
const CYCLES: u64 = 3_000;

#[test]
fn the_runner_keeps_its_deadlines_against_a_real_time_node_and_reports_every_tick() {
    let vcan = Vcan::new("ffrt");
    let dir = temp_dir("hil-rt");
    let policy = policy_file(&dir, THETA_A_RAD);
    let monitor = Monitor::start(vcan.name());
    let node = NodeCli::spawn(vcan.name(), false);
    let cli = Cli::parse_from([
        "footfall-controller",
        "--iface",
        vcan.name(),
        "--policy",
        policy.to_str().unwrap(),
        "--servo-gain-scale",
        &GAIN_SCALE.to_string(),
        "--cycles",
        &CYCLES.to_string(),
        "--rt-priority",
        "50",
        "--lock-memory",
        "--out",
        dir.to_str().unwrap(),
    ]);
    // In a thread of its own: SCHED_FIFO applies to the calling thread.
    let report = std::thread::spawn(move || {
        controller_cli::run(&cli.args, &AtomicBool::new(false)).expect("controller")
    })
    .join()
    .unwrap();
    let node_report = node.finish();
    let log = monitor.finish();

    assert_eq!(report.pacing, "deadlines");
    assert_eq!(report.stopped_by, Some(StopReason::Cycles));
    assert_eq!(report.cycles, CYCLES);
    // Every tick is in the jitter report, and its order statistics are ordered.
    let jitter = report.jitter.expect("a jitter report with deadlines");
    assert_eq!(jitter.ticks, CYCLES);
    let (p50, p99, max) = (
        jitter.p50_us.unwrap(),
        jitter.p99_us.unwrap(),
        jitter.max_us.unwrap(),
    );
    assert!(p50 <= p99 && p99 <= max, "{jitter:?}");
    // A tick is an overrun only if it woke more than a period late.
    assert!(jitter.overruns == 0 || max > 1_000, "{jitter:?}");
    // One COMMAND per cycle, and the last one on the wire is torque-off.
    let commands: Vec<_> = log.iter().filter_map(command_of).collect();
    assert_eq!(
        commands.len() as u64,
        report.torque_commands + report.torque_off_commands
    );
    assert!(commands.last().unwrap().is_torque_off());
    assert!(node_report.stats.commands > 0);
    let json = std::fs::read_to_string(dir.join("report.json")).unwrap();
    assert!(json.contains("\"p99_us\""));
    println!(
        "hil real time (VM, TCG): {} cycles, jitter p50 {p50} µs, p99 {p99} µs, max {max} µs, {} overruns; {} trials, {} steps; node: {} periods, {} overruns",
        report.cycles,
        jitter.overruns,
        report.trials_ended,
        report.total_steps,
        node_report.stats.periods,
        node_report.overruns
    );
    let _ = std::fs::remove_dir_all(&dir);
}
