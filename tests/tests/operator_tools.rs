//! The operator's tools (`footfall_controller::tools`, `footfall-controller estop`, `clear`
//! and `send-policy`) against a running runner, over the in-memory bus with the simulator's
//! nodes.
//!
//! References: the runner's own report (the blob it loaded and the trial that used it; the
//! latched e-stop; the clears it heard and the trials after them), the COMMANDs on the bus, the
//! controller's heartbeat as the protocol defines it, and the protocol's segment count for a
//! blob.

mod runner_rig;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use footfall_controller::runner::{Limits, Runner};
use footfall_controller::runner::{RunReport, TrialOutcome};
use footfall_controller::tools::{ClearOutcome, SendOutcome, clear, emergency_stop, send_policy};
use footfall_hal::embedded_can::nb::Can;
use footfall_hal::protocol::ids::Node;
use footfall_hal::protocol::{ClearRepr, FaultCode, Message, NodeState, RawFrame};
use footfall_sim::can_node::MemoryBus;
use footfall_sim::can_node::{CanNode, MemoryPort};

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

/// A runner and the simulated robot on one in-memory bus, and every frame on it, in order.
struct Rig {
    bus: MemoryBus,
    node: NodeThread<MemoryPort>,
    stop: Arc<AtomicBool>,
    runner: std::thread::JoinHandle<RunReport>,
    log: Arc<Mutex<Vec<RawFrame>>>,
    logging: Arc<AtomicBool>,
    logger: std::thread::JoinHandle<()>,
}

impl Rig {
    fn start() -> Rig {
        let bus = MemoryBus::new();
        let log = Arc::new(Mutex::new(Vec::new()));
        let logging = Arc::new(AtomicBool::new(true));
        let logger = {
            let mut watch = bus.port();
            let (log, logging) = (Arc::clone(&log), Arc::clone(&logging));
            std::thread::spawn(move || {
                while logging.load(Ordering::Relaxed) {
                    match watch.receive() {
                        Ok(f) => log.lock().unwrap().push(RawFrame::from_can(&f).unwrap()),
                        Err(_) => std::thread::sleep(Duration::from_micros(50)),
                    }
                }
                while let Ok(f) = watch.receive() {
                    log.lock().unwrap().push(RawFrame::from_can(&f).unwrap());
                }
            })
        };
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
            log,
            logging,
            logger,
        }
    }

    /// Waits until the bus has carried a COMMAND with torque after the first frame `after`
    /// says; false if none within `TIMEOUT`.
    fn torque_after(&self, after: impl Fn(&RawFrame) -> bool) -> bool {
        let started = std::time::Instant::now();
        while started.elapsed() < TIMEOUT {
            let log = self.log.lock().unwrap();
            if let Some(at) = log.iter().position(&after)
                && log[at..]
                    .iter()
                    .filter_map(command_of)
                    .any(|c| !c.is_torque_off())
            {
                return true;
            }
            drop(log);
            std::thread::sleep(Duration::from_millis(1));
        }
        false
    }

    fn finish(self) -> (RunReport, CanNode<MemoryPort>, Vec<RawFrame>) {
        self.stop.store(true, Ordering::Relaxed);
        let report = self.runner.join().unwrap();
        let node = self.node.finish();
        self.logging.store(false, Ordering::Relaxed);
        self.logger.join().unwrap();
        let log = std::mem::take(&mut *self.log.lock().unwrap());
        (report, node, log)
    }
}

fn is_stop(f: &RawFrame) -> bool {
    matches!(Message::parse(f), Ok(Message::EmergencyStop(_)))
}

fn is_clear(f: &RawFrame) -> bool {
    matches!(Message::parse(f), Ok(Message::Clear(c)) if c.source == Node::Tool)
}

/// The COMMANDs of `frames`: at most one with torque first (sent before the stop reached the
/// runner: in lockstep it sends the next COMMAND only once the answers, and with them what came
/// before, are in), then torque-off only. Panics otherwise; returns how many.
fn assert_torque_off_after_a_stop(frames: &[RawFrame]) -> usize {
    let commands: Vec<_> = frames.iter().filter_map(command_of).collect();
    let in_flight = commands.iter().take_while(|c| !c.is_torque_off()).count();
    assert!(in_flight <= 1, "{in_flight} torque COMMANDs after the stop");
    assert!(
        commands[in_flight..].iter().all(|c| c.is_torque_off()),
        "torque while halted"
    );
    commands.len()
}

/// The tool's e-stop, held for 300 ms.
fn hold_emergency_stop(bus: &MemoryBus) {
    let tool_stop = Arc::new(AtomicBool::new(false));
    let tool = {
        let mut port = bus.port();
        let tool_stop = Arc::clone(&tool_stop);
        std::thread::spawn(move || emergency_stop(&mut port, &tool_stop).unwrap())
    };
    std::thread::sleep(Duration::from_millis(300));
    tool_stop.store(true, Ordering::Relaxed);
    tool.join().unwrap();
}

#[test]
fn the_tools_clear_lifts_an_emergency_stop_and_the_trials_go_on_after_a_rest() {
    let rig = Rig::start();
    assert!(rig.torque_after(|_| true), "the robot never walked");
    hold_emergency_stop(&rig.bus);
    std::thread::sleep(Duration::from_millis(100));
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
    assert!(rig.torque_after(is_clear), "no torque after the clear");
    let (report, node, log) = rig.finish();
    // On the wire: from the first stop to the clear, torque-off (the cycle going on).
    let stop_at = log.iter().position(is_stop).expect("the stop on the wire");
    let clear_at = log
        .iter()
        .position(is_clear)
        .expect("the clear on the wire");
    assert!(stop_at < clear_at);
    assert!(assert_torque_off_after_a_stop(&log[stop_at..clear_at]) > 1);
    assert!(!report.emergency_stop, "{report:?}");
    // Nothing latched at the end (the last trial was walking when the runner was stopped).
    assert_eq!(report.fault, None, "{:?}", report.trials);
    assert!(report.clears >= 1, "{}", report.clears);
    assert_eq!(report.bus.clears_ignored, 0);
    // The trial the stop ended, then one after it, started after the rest.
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
    assert!(
        matches!(after.outcome, TrialOutcome::Stopped | TrialOutcome::Success),
        "{:?}",
        report.trials
    );
    // The drives' latch went with it.
    assert_eq!(node.emergency_stop(), None);
}

#[test]
fn a_clear_from_another_node_is_ignored_and_the_tool_reports_a_stop_still_sent() {
    let rig = Rig::start();
    assert!(rig.torque_after(|_| true), "the robot never walked");
    // The e-stop held on while the clears come.
    let tool_stop = Arc::new(AtomicBool::new(false));
    let estop = {
        let mut port = rig.bus.port();
        let tool_stop = Arc::clone(&tool_stop);
        std::thread::spawn(move || emergency_stop(&mut port, &tool_stop).unwrap())
    };
    std::thread::sleep(Duration::from_millis(150));
    // From a drive and from the controller's id: ignored, counted.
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
    std::thread::sleep(Duration::from_millis(50));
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
    std::thread::sleep(Duration::from_millis(100));
    let (report, _, log) = rig.finish();
    assert!(report.emergency_stop, "{report:?}");
    assert!(report.halted);
    assert_eq!(report.bus.clears_ignored, 2);
    assert!(report.clears >= 1, "the tool's clears are counted");
    // Up to the tool's clear, the other nodes' clears changed nothing: torque-off only since
    // the first stop; after the last stop, torque-off only again.
    let stop_at = log.iter().position(is_stop).unwrap();
    let clear_at = log.iter().position(is_clear).unwrap();
    assert_torque_off_after_a_stop(&log[stop_at..clear_at]);
    let last_stop = log.iter().rposition(is_stop).unwrap();
    assert!(last_stop > clear_at);
    assert_torque_off_after_a_stop(&log[last_stop..]);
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
