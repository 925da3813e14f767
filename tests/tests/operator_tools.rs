//! The operator's tools (`footfall_controller::tools`, `footfall-controller estop` and
//! `send-policy`) against a running runner, over the in-memory bus with the simulator's nodes.
//!
//! References: the runner's own report (the blob it loaded and the trial that used it; the
//! latched e-stop) and the protocol's segment count for a blob.

mod runner_rig;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use footfall_controller::runner::{Limits, Runner};
use footfall_controller::tools::{SendOutcome, emergency_stop, send_policy};
use footfall_sim::can_node::MemoryBus;

use runner_rig::*;

const TIMEOUT: Duration = Duration::from_secs(5);

#[test]
fn a_policy_sent_by_the_tool_is_taken_and_used_from_the_next_trial() {
    let bus = MemoryBus::new();
    let node = NodeThread::spawn(node(bus.port()), |_| {});
    let mut config = runner_config(Limits::trials(1_000), TIMEOUT);
    config.controller.gait.steps_per_trial = Some(4);
    let stop = Arc::new(AtomicBool::new(false));
    let runner = {
        let port = bus.port();
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || {
            let mut runner = Runner::new(port, config, placement(&config, THETA_A_RAD));
            let flag = Arc::clone(&stop);
            runner
                .run(&stop, move |record, _| {
                    // A trial that ran with the policy sent: enough.
                    if record.blobs_loaded >= 1 {
                        flag.store(true, Ordering::Relaxed);
                    }
                })
                .unwrap()
        })
    };
    let blob = policy_blob(THETA_B_RAD);
    let mut port = bus.port();
    let mut last = (0, 0);
    let outcome = send_policy(
        &mut port,
        &blob,
        Duration::from_micros(50),
        &AtomicBool::new(false),
        |sent, total| last = (sent, total),
    )
    .unwrap();
    assert_eq!(outcome, SendOutcome::Complete, "{outcome}");
    // The START and ⌈len / 7⌉ data segments, every one reported.
    let segments = 1 + blob.len().div_ceil(7);
    assert_eq!(last, (segments, segments));
    let report = runner.join().unwrap();
    node.finish();
    assert_eq!(report.blobs.len(), 1, "{:?}", report.blobs);
    assert_eq!(report.blobs[0].refused, None);
    let loaded = report.blobs[0]
        .loaded_at_trial
        .expect("loaded at a trial start");
    // The trials from that one on walk the sent policy's θ_act, the ones before the first's.
    assert_policy(&report, loaded..=loaded, THETA_B_RAD);
    assert_policy(&report, 1..=1, THETA_A_RAD);
}

#[test]
fn the_tools_emergency_stop_halts_the_running_controller() {
    let bus = MemoryBus::new();
    let node = NodeThread::spawn(node(bus.port()), |_| {});
    let config = runner_config(Limits::trials(1_000), TIMEOUT);
    let stop = Arc::new(AtomicBool::new(false));
    let runner = {
        let port = bus.port();
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || {
            let mut runner = Runner::new(port, config, placement(&config, THETA_A_RAD));
            runner.run(&stop, |_, _| {}).unwrap()
        })
    };
    // Until the robot walks: a COMMAND with torques on the bus.
    let mut watch = bus.port();
    loop {
        match footfall_hal::embedded_can::nb::Can::receive(&mut watch) {
            Ok(f) => {
                let raw = footfall_hal::protocol::RawFrame::from_can(&f).unwrap();
                if command_of(&raw).is_some_and(|c| !c.is_torque_off()) {
                    break;
                }
            }
            Err(_) => std::thread::sleep(Duration::from_micros(100)),
        }
    }
    // The tool holds the stop for 300 ms: a frame at once and one every 100 ms.
    let tool_stop = Arc::new(AtomicBool::new(false));
    let started = std::time::Instant::now();
    let tool = {
        let mut port = bus.port();
        let tool_stop = Arc::clone(&tool_stop);
        std::thread::spawn(move || emergency_stop(&mut port, &tool_stop).unwrap())
    };
    std::thread::sleep(Duration::from_millis(300));
    tool_stop.store(true, Ordering::Relaxed);
    let sent = tool.join().unwrap();
    // One at once, then one per 100 ms held (however late this thread woke).
    let held_ms = started.elapsed().as_millis() as u64;
    assert!(
        (3..=held_ms / 100 + 1).contains(&sent),
        "{sent} e-stop frames in {held_ms} ms"
    );
    // The controller latched it (torque off, no trial after); then the runner is stopped.
    std::thread::sleep(Duration::from_millis(100));
    stop.store(true, Ordering::Relaxed);
    let report = runner.join().unwrap();
    node.finish();
    assert!(report.emergency_stop, "{report:?}");
    assert_eq!(
        report.fault,
        Some(footfall_firmware::safety::FaultCode::EmergencyStop.code())
    );
    // No trial started after it: every trial ended by then, none succeeded after the stop.
    assert!(report.trials.iter().all(|t| t.end_cycle.is_some()));
}
