//! The operator's tools (`footfall_controller::tools`, `footfall-controller estop`, `clear`
//! and `send-policy`) against a running runner, over the in-memory bus with the simulator's
//! nodes.
//!
//! References: the runner's own report (the blob it loaded and the trial that used it; the
//! latched e-stop; the clears it heard and the trials after them), the COMMANDs on the bus, the
//! controller's heartbeat as the protocol defines it, and the protocol's segment count for a
//! blob.

mod runner_rig;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use footfall_controller::runner::{Limits, Runner};
use footfall_controller::runner::{RunReport, TrialOutcome};
use footfall_controller::tools::{ClearOutcome, SendOutcome, clear, emergency_stop, send_policy};
use footfall_hal::embedded_can::nb::Can;
use footfall_hal::protocol::ids::Node;
use footfall_hal::protocol::{ClearRepr, FaultCode, Message, NodeState, RawFrame};
use footfall_sim::can_node::MemoryBus;
use footfall_sim::can_node::MemoryPort;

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

/// A runner and the simulated robot on one in-memory bus, and a port that sees every frame.
struct Rig {
    bus: MemoryBus,
    node: NodeThread<MemoryPort>,
    stop: Arc<AtomicBool>,
    runner: std::thread::JoinHandle<RunReport>,
    watch: MemoryPort,
}

impl Rig {
    fn start() -> Rig {
        let bus = MemoryBus::new();
        let watch = bus.port();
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
        Rig {
            bus,
            node,
            stop,
            runner,
            watch,
        }
    }

    /// Reads the bus until a COMMAND with torque; false if none came within `TIMEOUT`.
    fn until_torque(&mut self) -> bool {
        let started = std::time::Instant::now();
        while started.elapsed() < TIMEOUT {
            match self.watch.receive() {
                Ok(f) => {
                    let raw = RawFrame::from_can(&f).unwrap();
                    if command_of(&raw).is_some_and(|c| !c.is_torque_off()) {
                        return true;
                    }
                }
                Err(_) => std::thread::sleep(Duration::from_micros(100)),
            }
        }
        false
    }

    /// The COMMANDs on the bus over `period` of wall time (what was queued before, too).
    fn commands_for(&mut self, period: Duration) -> Vec<footfall_hal::protocol::CommandRepr> {
        let started = std::time::Instant::now();
        let mut out = Vec::new();
        while started.elapsed() < period {
            match self.watch.receive() {
                Ok(f) => out.extend(command_of(&RawFrame::from_can(&f).unwrap())),
                Err(_) => std::thread::sleep(Duration::from_micros(100)),
            }
        }
        out
    }

    /// The tool's e-stop, held for 300 ms.
    fn emergency_stop(&self) {
        let tool_stop = Arc::new(AtomicBool::new(false));
        let tool = {
            let mut port = self.bus.port();
            let tool_stop = Arc::clone(&tool_stop);
            std::thread::spawn(move || emergency_stop(&mut port, &tool_stop).unwrap())
        };
        std::thread::sleep(Duration::from_millis(300));
        tool_stop.store(true, Ordering::Relaxed);
        tool.join().unwrap();
    }

    fn finish(self) -> (RunReport, footfall_sim::can_node::CanNode<MemoryPort>) {
        self.stop.store(true, Ordering::Relaxed);
        let report = self.runner.join().unwrap();
        (report, self.node.finish())
    }
}

#[test]
fn the_tools_clear_lifts_an_emergency_stop_and_the_trials_go_on_after_a_rest() {
    let mut rig = Rig::start();
    assert!(rig.until_torque(), "the robot never walked");
    rig.emergency_stop();
    // Halted: torque-off only (after the COMMANDs queued before the stop reached the runner).
    std::thread::sleep(Duration::from_millis(100));
    let _ = rig.commands_for(Duration::ZERO);
    let halted = rig.commands_for(Duration::from_millis(200));
    assert!(!halted.is_empty(), "the cycle goes on while halted");
    assert!(
        halted.iter().all(|c| c.is_torque_off()),
        "torque while halted"
    );
    // The clear, read back from the controller's heartbeat.
    let mut tool = rig.bus.port();
    let outcome = clear(&mut tool, "the memory bus", &AtomicBool::new(false)).unwrap();
    assert!(
        matches!(
            outcome,
            ClearOutcome::Cleared(NodeState::Ready | NodeState::Operational)
        ),
        "{outcome}"
    );
    assert!(outcome.to_string().starts_with("cleared: "), "{outcome}");
    // Torque again: a trial started after the rest.
    assert!(rig.until_torque(), "no torque after the clear");
    let (report, node) = rig.finish();
    assert!(!report.emergency_stop, "{report:?}");
    assert!(!report.halted);
    assert!(report.clears >= 1, "{}", report.clears);
    assert_eq!(report.bus.clears_ignored, 0);
    // The trial the stop ended, then at least one after it, started after the rest.
    let stopped = report
        .trials
        .iter()
        .position(|t| t.outcome == TrialOutcome::Fault(FaultCode::EmergencyStop.code()))
        .expect("a trial ended by the e-stop");
    let after = report
        .trials
        .get(stopped + 1)
        .expect("a trial after the clear");
    let rest = u64::from(runner_config(Limits::default(), TIMEOUT).rest_cycles);
    assert!(
        after.start_cycle >= report.trials[stopped].end_cycle.unwrap() + rest,
        "{:?}",
        report.trials
    );
    // The drives' latch went with it.
    assert_eq!(node.emergency_stop(), None);
}

#[test]
fn a_clear_from_another_node_is_ignored_and_the_tool_reports_a_stop_still_sent() {
    let mut rig = Rig::start();
    assert!(rig.until_torque(), "the robot never walked");
    // The e-stop held on while the clears come.
    let tool_stop = Arc::new(AtomicBool::new(false));
    let estop = {
        let mut port = rig.bus.port();
        let tool_stop = Arc::clone(&tool_stop);
        std::thread::spawn(move || emergency_stop(&mut port, &tool_stop).unwrap())
    };
    std::thread::sleep(Duration::from_millis(150));
    // A drive and the controller's id: ignored, counted.
    let mut other = rig.bus.port();
    for source in [
        Node::Drive(footfall_hal::types::Joint::HipL),
        Node::Controller,
    ] {
        let frame = Message::Clear(ClearRepr {
            source,
            ..ClearRepr::TOOL_ALL
        })
        .emit();
        other.transmit(&frame.to_can().unwrap()).unwrap();
    }
    // The tool's clear while the stop is still being sent: the next stop latches again, and
    // the tool says who sends it.
    let mut tool = rig.bus.port();
    let outcome = clear(&mut tool, "the memory bus", &AtomicBool::new(false)).unwrap();
    assert_eq!(outcome, ClearOutcome::StopStillSent { by: "Tool" });
    assert!(
        outcome.to_string().contains("footfall-controller estop"),
        "{outcome}"
    );
    tool_stop.store(true, Ordering::Relaxed);
    estop.join().unwrap();
    let after = rig.commands_for(Duration::from_millis(100));
    let (report, _) = rig.finish();
    assert!(report.emergency_stop, "{report:?}");
    assert!(report.halted);
    assert_eq!(report.bus.clears_ignored, 2);
    assert!(report.clears >= 1, "the tool's clears are counted");
    assert!(after.iter().all(|c| c.is_torque_off()));
}

#[test]
fn the_clear_tool_says_when_no_controller_answers() {
    let bus = MemoryBus::new();
    let mut tool = bus.port();
    let outcome = clear(&mut tool, "vcan9", &AtomicBool::new(false)).unwrap();
    assert_eq!(outcome, ClearOutcome::NoHeartbeat { on: "vcan9".into() });
    assert_eq!(
        outcome.to_string(),
        "no controller heartbeat on vcan9 within 1 s: is the controller running on this bus, \
         and is the interface up?"
    );
}
