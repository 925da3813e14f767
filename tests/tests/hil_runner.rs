//! Hardware in the loop on vcan: `footfall-controller`'s runner and `footfall-sim can-node` on
//! one SocketCAN bus, with a monitor socket logging every frame (a second socket on the same
//! interface, as `candump` would), and a tool socket sending blobs, e-stops and junk.
//!
//! Each test makes its own vcan interface, but the tests run one at a time ([`one_at_a_time`]:
//! side by side they once lost frames in the kernel). They need root and a kernel
//! with vcan: `.ci/vm/hil.sh` runs them in a QEMU VM (`required-features = ["vcan"]`).
//!
//! References: the same trial in process (no bus) must walk too; the same runner and node code
//! on the in-memory bus must give the same run bit for bit (lockstep: the wire is only a
//! transport); `hal/footfall.dbc` read by the `can-dbc` crate must decode every logged frame to
//! the codec's values; the protocol's 60 % budget for the load of the frames seen.

mod runner_rig;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use can_dbc::{ByteOrder, Dbc, MessageId as DbcId, Signal, ValueType};
use clap::Parser;
use footfall_controller::cli::{self as controller_cli, Cli};
use footfall_controller::runner::{Limits, RunReport, Runner, StopReason, TrialOutcome};
use footfall_hal::protocol::ids::{MessageId, Node};
use footfall_hal::protocol::schedule::{LOAD_BUDGET, LoadMeter};
use footfall_hal::protocol::segmented::{BlobKind, Sender, TransferStatus};
use footfall_hal::protocol::{
    EmergencyStopRepr, ErrorCode, FaultCode, JointCommand, Message, RawFrame,
};
use footfall_hal::socketcan::SocketBus;
use footfall_hal::types::Joint;
use footfall_sim::can_node::MemoryBus;
use footfall_sim::can_node::cli as node_cli;
use socketcan::{CanFrame, CanSocket, Socket};

use runner_rig::vcan::{Monitor, MonitorLog, NodeCli, Vcan};
use runner_rig::*;

/// The lockstep wait for a cycle's answers when every node answers: long, so that a guest under
/// TCG emulation, descheduled for a while, still runs the same deterministic trial.
const PATIENT: Duration = Duration::from_secs(2);
/// The wait when a node is silenced on purpose: each cycle without it waits this long.
const IMPATIENT: Duration = Duration::from_millis(30);
/// Cycles of walking before a fault is injected.
const WALK_BEFORE_FAULT: u64 = 500;

const DBC_TEXT: &str = include_str!("../../hal/footfall.dbc");

fn frame(raw: RawFrame) -> CanFrame {
    raw.to_can().expect("a classic frame")
}

fn dbc() -> Dbc {
    Dbc::try_from(DBC_TEXT).expect("footfall.dbc parses")
}

/// The raw value of a little-endian DBC signal, sign-extended if signed (the DBC rules; the
/// same reader as hal/tests/dbc.rs).
fn dbc_raw(s: &Signal, data: &[u8]) -> i64 {
    assert_eq!(s.byte_order, ByteOrder::LittleEndian, "{}", s.name);
    let mut word = [0u8; 8];
    word[..data.len()].copy_from_slice(data);
    let mask = if s.size >= 64 {
        u64::MAX
    } else {
        (1 << s.size) - 1
    };
    let bits = (u64::from_le_bytes(word) >> s.start_bit) & mask;
    match s.value_type {
        ValueType::Unsigned => bits as i64,
        ValueType::Signed if bits & (1 << (s.size - 1)) != 0 => bits as i64 - (1i64 << s.size),
        ValueType::Signed => bits as i64,
    }
}

fn dbc_value(dbc: &Dbc, id: u16, name: &str, data: &[u8]) -> f64 {
    let s = dbc
        .signal_by_name(DbcId::Standard(id), name)
        .unwrap_or_else(|| panic!("0x{id:03X}.{name} missing from the DBC"));
    dbc_raw(s, data) as f64 * s.factor + s.offset
}

/// Every frame of `log` is a DBC message of the right length, and its torques, angles and
/// velocities read through the DBC are the codec's. Returns the frames checked.
fn assert_log_decodes_with_the_dbc(log: &[RawFrame]) -> usize {
    let dbc = dbc();
    for (n, raw) in log.iter().enumerate() {
        let id = raw.id().as_raw();
        let data = raw.data();
        let message = dbc
            .messages
            .iter()
            .find(|m| m.id == DbcId::Standard(id))
            .unwrap_or_else(|| panic!("frame {n}: 0x{id:03X} is not in the DBC"));
        // A frame is as long as its message allows (a blob segment as its payload, the boom's
        // feedback 6 bytes, or 7 with the foot switches), and the longest is its DBC length.
        let (min, max) = MessageId::from_raw(id)
            .map(MessageId::len_range)
            .unwrap_or_else(|| panic!("frame {n}: 0x{id:03X} is not the protocol's"));
        assert_eq!(u64::from(max), message.size, "frame {n}: {}", message.name);
        assert!(
            (min..=max).contains(&(data.len() as u8)),
            "frame {n}: {} has {} bytes",
            message.name,
            data.len()
        );
        let parsed = Message::parse(raw).unwrap_or_else(|e| panic!("frame {n}: {e}"));
        match parsed {
            Message::Command(command) => {
                for (joint, signal) in [
                    (Joint::HipL, "TorqueHipL"),
                    (Joint::KneeL, "TorqueKneeL"),
                    (Joint::HipR, "TorqueHipR"),
                    (Joint::KneeR, "TorqueKneeR"),
                ] {
                    if let JointCommand::Torque(t) = command.joint(joint) {
                        let via_dbc = dbc_value(&dbc, id, signal, data);
                        assert!((via_dbc - f64::from(t.nm())).abs() < 1e-6, "frame {n}");
                    }
                }
            }
            Message::DriveFeedback { feedback, .. } => {
                let state = feedback.state();
                let angle = dbc_value(&dbc, id, "Angle", data);
                let velocity = dbc_value(&dbc, id, "Velocity", data);
                assert!(
                    (angle - f64::from(state.angle_rad)).abs() < 1e-6,
                    "frame {n}"
                );
                assert!(
                    (velocity - f64::from(state.velocity_rad_s)).abs() < 1e-5,
                    "frame {n}"
                );
                let switch = dbc_value(&dbc, id, "FootSwitch", data);
                assert_eq!(switch != 0.0, feedback.foot_switch, "frame {n}");
            }
            Message::BoomFeedback(boom) => {
                let hip = boom.hip();
                let z = dbc_value(&dbc, id, "HipZ", data);
                assert!((z - f64::from(hip.z_m)).abs() < 1e-6, "frame {n}");
            }
            _ => {}
        }
    }
    log.len()
}

/// The load of `frames` at the protocol's rate: one control period per COMMAND seen (lockstep
/// runs faster than real time, so wall time says nothing about the bus of the real robot).
fn load_per_cycle(frames: &[RawFrame]) -> (f32, f32, u64) {
    let mut meter = LoadMeter::new();
    let mut cycles = 0u64;
    for f in frames {
        meter.record(f);
        cycles += u64::from(command_of(f).is_some());
    }
    let elapsed_us = cycles * 1_000;
    (
        meter.load(elapsed_us),
        meter.worst_case_load(elapsed_us),
        cycles,
    )
}

/// The runner of the library in a thread on `iface`, stopped by `stop` or its limits; the
/// callback may set `stop` when a trial ends.
fn spawn_runner(
    iface: &str,
    config: footfall_controller::runner::RunnerConfig,
    theta: f32,
    stop: Arc<AtomicBool>,
    stop_when: impl Fn(&footfall_controller::runner::TrialRecord) -> bool + Send + 'static,
) -> JoinHandle<RunReport> {
    let can = controller_cli::open(iface).expect("controller socket");
    std::thread::spawn(move || {
        let mut runner = Runner::new(can, config, placement(&config, theta));
        let flag = Arc::clone(&stop);
        runner
            .run(&stop, move |record, _| {
                if stop_when(record) {
                    flag.store(true, Ordering::Relaxed);
                }
            })
            .expect("runner")
    })
}

/// The tests of this binary run one at a time, so that a lockstep walk has the VM's two emulated
/// CPUs to itself and the monitors' large receive buffers do not add up in the guest's memory.
///
/// Short counts here are the rig's: a monitor that stopped reading before the kernel had
/// delivered the runner's last frames (now the per-CPU flush, [`Monitor::finish_counted`]), and a
/// node stopped before it had been handed the runner's final torque-off (one run here: monitor and
/// runner 20,209 COMMANDs, node 20,208; now [`Monitor::sync`] first, and a lockstep node answers
/// what has arrived before it stops). One earlier run, with the tests side by side, had the
/// monitor two COMMANDs short of the runner and one write refused, with no drop counted; so the
/// walk test also holds every frame the programs count as written against the interface's own
/// count, and the monitor every frame the interface carried, so that a loss says where it lies.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// `footfall-controller` for one lockstep trial on `iface` with `policy`, writing to `dir`, with
/// `extra` arguments.
fn lockstep_trial(
    iface: &str,
    policy: &std::path::Path,
    dir: &std::path::Path,
    extra: &[&str],
) -> Cli {
    let mut args = vec![
        "footfall-controller",
        "--iface",
        iface,
        "--policy",
        policy.to_str().unwrap(),
        "--lockstep",
        "--feedback-timeout-ms",
        "2000",
        "--trials",
        "1",
        "--out",
        dir.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    Cli::parse_from(args)
}

#[test]
fn the_runner_and_the_node_walk_50_steps_on_vcan_as_they_do_on_the_in_memory_bus() {
    let _one_at_a_time = one_at_a_time();
    // The trial walks in process, with no bus at all.
    assert_walks_in_process(THETA_A_RAD);
    let vcan = Vcan::new("ffwalk");
    let dir = temp_dir("hil-walk");
    let policy = policy_file(&dir, THETA_A_RAD);
    let scale = GAIN_SCALE.to_string();
    let cli = lockstep_trial(vcan.name(), &policy, &dir, &["--servo-gain-scale", &scale]);

    // The reference: the same configuration, the same code, on the in-memory bus.
    let reference = {
        let bus = MemoryBus::new();
        let node = NodeThread::spawn(node(bus.port()), |_| {});
        let config = cli.args.config().unwrap();
        let report = run(bus.port(), config, cli.args.placement(&config).unwrap());
        node.finish();
        report
    };

    // The two programs' code paths, each in a thread, on vcan.
    let mut monitor = Monitor::start(vcan.name());
    let node = NodeCli::spawn(vcan.name(), true);
    let report = controller_cli::run(&cli.args, &AtomicBool::new(false)).expect("controller");
    // The node is handed every frame the runner sent before it is stopped.
    monitor.sync();
    let node_report = node.finish();
    let MonitorLog {
        frames: log,
        device,
    } = monitor.finish_counted();

    // (a) 50 steps, with the policy's action at every section, and the same run bit for bit.
    let trial = report.trials[0];
    assert_eq!((trial.outcome, trial.steps), (TrialOutcome::Success, 50));
    assert_eq!(report.stopped_by, Some(StopReason::Trials));
    assert_policy(&report, 1..=1, THETA_A_RAD);
    assert_eq!(report.feedback_timeouts, 0);
    assert_eq!(
        trials_and_sections(&report),
        trials_and_sections(&reference),
        "vcan and memory runs differ"
    );
    // The trial lasts as long, cycle for cycle. The rest before it may be one cycle longer on
    // one bus than on the other: a trial starts on a cycle the boom board answers (every
    // second), and the boom's phase then is set by how long the start-up took on that bus.
    let length = |r: &RunReport| {
        r.trials[0]
            .end_cycle
            .map(|end| end - r.trials[0].start_cycle)
    };
    assert_eq!(length(&report), length(&reference));
    let rest = |r: &RunReport| r.trials[0].start_cycle - r.startup_cycles;
    assert!(
        rest(&report).abs_diff(rest(&reference)) <= 1,
        "rest before the trial: {} cycles on vcan, {} on the in-memory bus",
        rest(&report),
        rest(&reference)
    );
    assert_eq!(node_report.stats.malformed, 0);
    // report.json says the same.
    let json = std::fs::read_to_string(dir.join("report.json")).unwrap();
    assert!(json.contains("\"pacing\": \"lockstep\"") && json.contains("\"Success\""));

    // (c) Every frame the two programs count as written is one the interface carried (the
    // kernel's own count; the monitor has checked that it received each of those).
    assert_eq!(
        device.tx_packets,
        u64::from(report.bus.frames_sent) + node_report.stats.frames_sent,
        "frames vcan carried, and frames the runner ({}) and the node ({}) count as written",
        report.bus.frames_sent,
        node_report.stats.frames_sent
    );
    // The monitor saw every COMMAND the runner sent: nothing was lost.
    let commands = log.iter().filter(|f| command_of(f).is_some()).count() as u64;
    let sent = report.torque_commands + report.torque_off_commands;
    assert_eq!(
        (commands, node_report.stats.commands),
        (sent, sent),
        "COMMANDs on the bus (monitor), received by the node, and sent by the runner ({} \
         torque, {} torque-off, {} writes refused)",
        report.torque_commands,
        report.torque_off_commands,
        report.command_errors
    );
    // Every frame decodes with the DBC, to the codec's values.
    let checked = assert_log_decodes_with_the_dbc(&log);
    assert!(
        checked as u64 > 5 * commands,
        "{checked} frames for {commands} cycles"
    );
    // The load of the frames seen at 1 kHz.
    let (load, worst, cycles) = load_per_cycle(&log);
    println!(
        "hil walk: {cycles} cycles, {} frames; measured load {:.1} %, worst case {:.1} % (budget {:.0} %)",
        log.len(),
        100.0 * load,
        100.0 * worst,
        100.0 * LOAD_BUDGET
    );
    assert!(worst <= LOAD_BUDGET, "worst-case load {worst}");
    assert!(load <= worst);
    let _ = std::fs::remove_dir_all(&dir);
}

/// What `footfall-sim learn` wrote (the board's default policy) walks on vcan with the runner's
/// defaults (the `learning` profile, no gain option): `footfall-controller`'s and `can-node`'s
/// code paths, the bus's sensing. References: the same policy in process (tests/tests/learning.rs)
/// and on the in-memory bus (runner_memory.rs) walk 50 steps; every COMMAND is on the bus.
#[test]
fn the_policy_learn_wrote_walks_50_steps_on_vcan_with_the_runners_defaults() {
    let _one_at_a_time = one_at_a_time();
    let vcan = Vcan::new("fflearned");
    let dir = temp_dir("hil-learned");
    let policy = write_board_default_policy(&dir);
    let cli = lockstep_trial(vcan.name(), &policy, &dir, &[]);
    let mut monitor = Monitor::start(vcan.name());
    let node = NodeCli::spawn(vcan.name(), true);
    let report = controller_cli::run(&cli.args, &AtomicBool::new(false)).expect("controller");
    monitor.sync();
    let node_report = node.finish();
    let log = monitor.finish();
    let trial = report.trials[0];
    println!(
        "hil learned policy: {:?} after {} steps",
        trial.outcome, trial.steps
    );
    assert_eq!((trial.outcome, trial.steps), (TrialOutcome::Success, 50));
    assert_eq!(report.feedback_timeouts, 0);
    let commands = log.iter().filter(|f| command_of(f).is_some()).count() as u64;
    assert_eq!(
        commands,
        report.torque_commands + report.torque_off_commands
    );
    assert_eq!(node_report.stats.commands, commands);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_policy_blob_sent_on_vcan_is_used_by_the_running_controller_from_the_next_trial() {
    let _one_at_a_time = one_at_a_time();
    let vcan = Vcan::new("ffblob");
    let monitor = Monitor::start(vcan.name());
    let node = NodeThread::spawn(node(node_cli::open(vcan.name()).unwrap()), |_| {});
    // The tool: START, then one DATA segment per ten COMMANDs it sees (the protocol's 10 ms),
    // listening for the controller's status.
    let tool_stop = Arc::new(AtomicBool::new(false));
    let tool = {
        let socket = CanSocket::open(vcan.name()).unwrap();
        socket.set_read_timeout(Duration::from_millis(50)).unwrap();
        let stop = Arc::clone(&tool_stop);
        std::thread::spawn(move || {
            let blob = policy_blob(THETA_B_RAD);
            let mut sender = Sender::new(BlobKind::LearnedState, &blob).unwrap();
            let mut statuses = Vec::new();
            let mut cycles = 0u64;
            while !stop.load(Ordering::Relaxed) {
                let Ok(f) = socket.read_frame() else { continue };
                let Ok(raw) = RawFrame::from_can(&f) else {
                    continue;
                };
                match Message::parse(&raw) {
                    Ok(Message::Command(_)) => {
                        cycles += 1;
                        if cycles.is_multiple_of(10)
                            && let Some(segment) = sender.next()
                        {
                            socket.write_frame(&frame(segment)).unwrap();
                        }
                    }
                    Ok(Message::BlobStatus(s)) => statuses.push(s.status),
                    _ => {}
                }
            }
            statuses
        })
    };
    let mut config = runner_config(Limits::default(), PATIENT);
    config.controller.gait.steps_per_trial = Some(50);
    let stop = Arc::new(AtomicBool::new(false));
    // Stop after the first trial that used the blob.
    let runner = spawn_runner(vcan.name(), config, THETA_A_RAD, stop, |t| {
        t.blobs_loaded > 0
    });
    let report = runner.join().unwrap();
    tool_stop.store(true, Ordering::Relaxed);
    let statuses = tool.join().unwrap();
    node.finish();
    let log = monitor.finish();

    assert_eq!(statuses.first(), Some(&TransferStatus::Ready));
    assert_eq!(statuses.last(), Some(&TransferStatus::Complete));
    let blob = &report.blobs[0];
    assert_eq!(blob.refused, None);
    let next = blob.loaded_at_trial.expect("the blob was loaded");
    assert!(next >= 2, "the blob cannot beat the first trial");
    let first_after = report
        .trials
        .iter()
        .find(|t| t.start_cycle > blob.cycle)
        .unwrap();
    assert_eq!(
        first_after.trial, next,
        "loaded at the first trial after it arrived"
    );
    assert_policy(&report, 1..=next - 1, THETA_A_RAD);
    assert_policy(&report, next..=next, THETA_B_RAD);
    for t in &report.trials {
        assert_eq!((t.outcome, t.steps), (TrialOutcome::Success, 50), "{t:?}");
    }

    // (c) The load while the transfer ran, from the first segment to the last.
    assert_log_decodes_with_the_dbc(&log);
    let is_segment = |f: &RawFrame| matches!(Message::parse(f), Ok(Message::BlobSegment(_)));
    let first = log.iter().position(is_segment).unwrap();
    let last = log.iter().rposition(is_segment).unwrap();
    let (load, worst, cycles) = load_per_cycle(&log[first..=last]);
    println!(
        "hil blob: {} B over {cycles} cycles; load with the transfer {:.1} %, worst case {:.1} %",
        policy_blob(THETA_B_RAD).len(),
        100.0 * load,
        100.0 * worst
    );
    assert!(
        worst <= LOAD_BUDGET,
        "worst-case load with a transfer {worst}"
    );
}

/// Runs a walk on `iface` whose node calls `fault` after every COMMAND once it has walked
/// [`WALK_BEFORE_FAULT`] cycles; stops after the first trial. Returns the report and the log.
fn walk_with_fault(
    iface: &str,
    feedback_timeout: Duration,
    mut fault: impl FnMut(&mut footfall_sim::can_node::CanNode<SocketBus>, u64) + Send + 'static,
) -> (RunReport, Vec<RawFrame>) {
    let monitor = Monitor::start(iface);
    let mut walked = 0u64;
    let node = NodeThread::spawn(node(node_cli::open(iface).unwrap()), move |node| {
        if !node.is_holding() {
            walked += 1;
            if walked >= WALK_BEFORE_FAULT {
                fault(node, walked - WALK_BEFORE_FAULT);
            }
        }
    });
    let config = runner_config(Limits::trials(1), feedback_timeout);
    let runner = spawn_runner(
        iface,
        config,
        THETA_A_RAD,
        Arc::new(AtomicBool::new(false)),
        |_| true,
    );
    let report = runner.join().unwrap();
    node.finish();
    (report, monitor.finish())
}

#[test]
fn a_drive_that_stops_answering_gets_torque_off_within_the_stale_timeout() {
    let _one_at_a_time = one_at_a_time();
    let vcan = Vcan::new("ffsilent");
    let (report, log) = walk_with_fault(vcan.name(), IMPATIENT, |node, n| {
        if n == 0 {
            node.set_drive_silent(Joint::KneeR, true);
        }
    });
    assert_eq!(
        report.trials[0].outcome,
        TrialOutcome::Fault(3),
        "{:?}",
        report.trials
    );
    assert_eq!(report.fault, Some(3), "Stale");
    assert!(report.halted);
    // From the last KneeR answer on the wire, count the COMMANDs that still carried torque.
    let knee_r = |f: &RawFrame| {
        matches!(
            Message::parse(f),
            Ok(Message::DriveFeedback {
                joint: Joint::KneeR,
                ..
            })
        )
    };
    let last_answer = log.iter().rposition(knee_r).unwrap();
    let after: Vec<_> = log[last_answer..].iter().filter_map(command_of).collect();
    let with_torque = after.iter().take_while(|c| !c.is_torque_off()).count();
    // The gate's 5 ms: the reading is stamped at its arrival (in lockstep, the COMMAND it
    // answered), stale 5 ms later.
    let timeout_cycles = (config_stale_timeout_us() / 1_000) as usize;
    assert!(
        with_torque <= timeout_cycles + 1,
        "{with_torque} torque COMMANDs after the drive went silent"
    );
    assert!(after.iter().skip(with_torque).all(|c| c.is_torque_off()));
    println!(
        "silent drive: torque-off at the {}th COMMAND after its last answer",
        with_torque + 1
    );
}

/// A drive that restarts mid-walk on vcan (its boot heartbeat: state Boot, sequence 0): the
/// runner's bus client refuses its joint, the controller latches RobotError and sends torque-off
/// within a cycle; the trials halt.
#[test]
fn a_drive_that_restarts_mid_walk_gets_torque_off_within_a_cycle_of_its_boot_heartbeat() {
    let _one_at_a_time = one_at_a_time();
    let vcan = Vcan::new("ffreboot");
    let (report, log) = walk_with_fault(vcan.name(), PATIENT, |node, n| {
        if n == 0 {
            node.reboot_drive(Joint::KneeR).expect("boot heartbeat");
        }
    });
    assert_eq!(
        report.trials[0].outcome,
        TrialOutcome::Fault(6),
        "{:?}",
        report.trials
    );
    assert_eq!(report.fault, Some(6), "RobotError");
    assert!(report.halted);
    assert_eq!(report.bus.node_restarts, 1);
    let booted = first_boot_heartbeat(&log).expect("the boot heartbeat on the wire");
    let after: Vec<_> = log[booted..].iter().filter_map(command_of).collect();
    // As for the e-stop: one COMMAND written before the heartbeat reached the runner may be
    // logged after it (vcan's per-CPU backlogs), and in lockstep the runner may tick once on
    // the answers that came before the heartbeat. No more.
    let with_torque = after.iter().take_while(|c| !c.is_torque_off()).count();
    assert!(
        with_torque <= 2,
        "{with_torque} torque COMMANDs after the restart"
    );
    assert!(after.len() > with_torque, "no torque-off after the restart");
    assert!(after[with_torque..].iter().all(|c| c.is_torque_off()));
    println!(
        "restarted drive on vcan: {with_torque} torque COMMAND(s) after its boot heartbeat, then torque-off"
    );
}

fn config_stale_timeout_us() -> u32 {
    controller_config().safety.stale_timeout_us
}

#[test]
fn an_emergency_stop_frame_stops_torque_within_one_cycle() {
    let _one_at_a_time = one_at_a_time();
    let vcan = Vcan::new("ffestop");
    let tool = CanSocket::open(vcan.name()).unwrap();
    let stop = EmergencyStopRepr {
        source: Some(Node::Tool),
        reason: ErrorCode::Gate(FaultCode::EmergencyStop),
    };
    let (report, log) = walk_with_fault(vcan.name(), PATIENT, move |_, n| {
        if n == 0 {
            tool.write_frame(&frame(Message::EmergencyStop(stop).emit()))
                .unwrap();
        }
    });
    assert!(report.emergency_stop);
    assert_eq!(report.fault, Some(7), "EmergencyStop");
    assert_eq!(report.trials[0].outcome, TrialOutcome::Fault(7));
    // After the e-stop frame, at most one COMMAND with torque, then torque-off only: the runner
    // sends torque-off in the cycle it receives the stop. vcan has no single wire: each CPU's
    // frames reach the monitor through that CPU's backlog, so a COMMAND the runner wrote before
    // the stop reached it (the node's thread may move between CPUs between writing the stop and
    // its feedback) can be logged after the stop. One, not more: in lockstep the runner sends the
    // next COMMAND only once that cycle's answers, and with them the stop, have arrived.
    let at = log
        .iter()
        .position(|f| matches!(Message::parse(f), Ok(Message::EmergencyStop(_))))
        .unwrap();
    let before = log[..at].iter().rev().find_map(command_of).unwrap();
    assert!(!before.is_torque_off(), "the robot was walking");
    let after: Vec<_> = log[at..].iter().filter_map(command_of).collect();
    let in_flight = after.iter().take_while(|c| !c.is_torque_off()).count();
    assert!(
        in_flight <= 1,
        "{in_flight} COMMANDs with torque after the e-stop"
    );
    assert!(after.len() > in_flight, "no torque-off after the e-stop");
    assert!(
        after[in_flight..].iter().all(|c| c.is_torque_off()),
        "torque after the e-stop's torque-off"
    );
}

#[test]
fn the_tools_clear_lifts_an_emergency_stop_over_vcan_and_the_next_trial_walks() {
    use footfall_controller::tools::clear;
    use footfall_hal::embedded_can::nb::Can as _;
    use footfall_hal::protocol::ids::Role;
    let _one_at_a_time = one_at_a_time();
    let vcan = Vcan::new("ffclear");
    let monitor = Monitor::start(vcan.name());
    let node = NodeThread::spawn(node(node_cli::open(vcan.name()).unwrap()), |_| {});
    // Two trials: the one the stop ends, and one after the clear.
    let config = runner_config(Limits::trials(2), PATIENT);
    let runner = spawn_runner(
        vcan.name(),
        config,
        THETA_A_RAD,
        Arc::new(AtomicBool::new(false)),
        |_| false,
    );
    // The tool's socket sees every frame, as `footfall-controller clear` opens it.
    let mut tool = SocketBus::open_with_filters(vcan.name(), Role::Monitor.filters()).unwrap();
    let mut walking = 0;
    while walking < WALK_BEFORE_FAULT {
        match tool.receive() {
            Ok(f) => {
                let raw = RawFrame::from_can(&f).unwrap();
                if command_of(&raw).is_some_and(|c| !c.is_torque_off()) {
                    walking += 1;
                }
            }
            Err(_) => std::thread::sleep(Duration::from_micros(100)),
        }
    }
    let stop = EmergencyStopRepr {
        source: Some(Node::Tool),
        reason: ErrorCode::Gate(FaultCode::EmergencyStop),
    };
    tool.transmit(&Message::EmergencyStop(stop).emit().to_can().unwrap())
        .unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let outcome = clear(&mut tool, vcan.name(), &AtomicBool::new(false)).unwrap();
    assert!(outcome.is_cleared(), "{outcome}");
    drop(tool);
    let report = runner.join().unwrap();
    node.finish();
    let log = monitor.finish();
    assert_eq!(report.trials.len(), 2, "{:?}", report.trials);
    assert_eq!(report.trials[0].outcome, TrialOutcome::Fault(7));
    assert_eq!(report.trials[1].outcome, TrialOutcome::Success);
    assert!(report.clears >= 1);
    assert!(!report.emergency_stop && !report.halted);
    // On the wire: torque-off from the stop to the clear, torque again after it.
    let stop_at = log
        .iter()
        .position(|f| matches!(Message::parse(f), Ok(Message::EmergencyStop(_))))
        .unwrap();
    let clear_at = log
        .iter()
        .position(|f| matches!(Message::parse(f), Ok(Message::Clear(_))))
        .unwrap();
    assert!(stop_at < clear_at);
    let between: Vec<_> = log[stop_at..clear_at]
        .iter()
        .filter_map(command_of)
        .collect();
    let in_flight = between.iter().take_while(|c| !c.is_torque_off()).count();
    assert!(
        in_flight <= 1,
        "{in_flight} torque COMMANDs after the e-stop"
    );
    assert!(between[in_flight..].iter().all(|c| c.is_torque_off()));
    assert!(
        log[clear_at..]
            .iter()
            .filter_map(command_of)
            .any(|c| !c.is_torque_off()),
        "no torque after the clear"
    );
}

// One trial of the walk the fault tests run, on the in-memory bus with nothing wrong: what the
// walk under a fault that must change nothing is held to.
fn clean_walk() -> RunReport {
    let bus = MemoryBus::new();
    let node = NodeThread::spawn(node(bus.port()), |_| {});
    let config = runner_config(Limits::trials(1), PATIENT);
    let report = run(bus.port(), config, placement(&config, THETA_A_RAD));
    node.finish();
    report
}

#[test]
fn malformed_frames_on_the_bus_are_counted_and_ignored_while_the_robot_walks_on() {
    let _one_at_a_time = one_at_a_time();
    let vcan = Vcan::new("ffjunk");
    // The clean run on the in-memory bus: what the walk must still be.
    let clean = clean_walk();
    // Frames in the controller's filters that do not decode: a short drive frame, a short boom
    // frame, a heartbeat with an unknown state.
    let junk = [
        RawFrame::from_parts(0x021, &[1, 2, 3]).unwrap(),
        RawFrame::from_parts(0x028, &[0; 5]).unwrap(),
        RawFrame::from_parts(0x702, &[9, 0, 0]).unwrap(),
    ];
    let injected = Arc::new(Mutex::new(0u32));
    let count = Arc::clone(&injected);
    let tool = CanSocket::open(vcan.name()).unwrap();
    let (report, log) = walk_with_fault(vcan.name(), PATIENT, move |_, n| {
        if n.is_multiple_of(50) && n < 5_000 {
            let f = junk[(n / 50) as usize % junk.len()];
            tool.write_frame(&frame(f)).unwrap();
            *count.lock().unwrap() += 1;
        }
    });
    let injected = *injected.lock().unwrap();
    assert!(injected >= 50, "only {injected} frames injected");
    assert_eq!(report.bus.malformed, injected);
    let trial = report.trials[0];
    assert_eq!((trial.outcome, trial.steps), (TrialOutcome::Success, 50));
    // Ignored means ignored: the walk is the clean one, section for section.
    assert_eq!(trials_and_sections(&report), trials_and_sections(&clean));
    let junk_seen = log.iter().filter(|f| Message::parse(f).is_err()).count();
    assert_eq!(junk_seen as u32, injected);
}

#[test]
// A node babbling on 0x002, a free identifier below COMMAND. On a real bus it wins every arbitration and jams
// the bus (tests/tests/bus_faults.rs, on the timed in-memory bus). vcan has no arbitration: the
// frames only reach the sockets, and the controller's and the drives' kernel filters drop them
// before any queue, so the walk is the clean one. The babbler here sends at the rate one could
// at 1 Mbit/s (8 frames of 8 bytes a millisecond).
fn a_babbler_below_command_on_vcan_is_filtered_in_the_kernel_and_the_walk_is_unchanged() {
    let _one_at_a_time = one_at_a_time();
    let vcan = Vcan::new("ffbabble");
    let clean = clean_walk();
    let babble = RawFrame::from_parts(0x002, &[0xFF; 8]).unwrap();
    let sent = Arc::new(Mutex::new(0u32));
    let count = Arc::clone(&sent);
    let tool = CanSocket::open(vcan.name()).unwrap();
    let (report, log) = walk_with_fault(vcan.name(), PATIENT, move |_, n| {
        if n < 2_000 {
            for _ in 0..8 {
                tool.write_frame(&frame(babble)).unwrap();
                *count.lock().unwrap() += 1;
            }
        }
    });
    let sent = *sent.lock().unwrap();
    assert_eq!(sent, 16_000, "the babbler ran 2 s");
    assert_eq!(log.iter().filter(|f| **f == babble).count() as u32, sent);
    // Filtered, not received: nothing malformed, nothing lost, the walk section for section.
    assert_eq!(report.bus.malformed, 0);
    assert_eq!(report.bus.receive_lost, 0);
    let trial = report.trials[0];
    assert_eq!((trial.outcome, trial.steps), (TrialOutcome::Success, 50));
    assert_eq!(trials_and_sections(&report), trials_and_sections(&clean));
}
