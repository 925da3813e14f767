//! The replay of `footfall-qemu-replay` with `footfall_marker(1)` before and
//! `footfall_marker(2)` after every `Controller::tick`, so that QEMU's execution log
//! (`-singlestep -d exec,nochain`) gives each tick's instruction count (`count.sh`). The spans,
//! in order: an empty pair (the markers' own cost), loading the policy blob, the policy-only
//! replay, the learning replay, and the board's tick (the bus client over an in-memory CAN).
//! After the last it prints what each span was (`kinds <case> …`, one letter a tick, see
//! `replay::tick_kind`) and the stack each case used below its loop (`stack <case> …`, bytes,
//! by painting), outside the marked spans. With the `an500` feature (the Cortex-M7 build) the
//! learner's map is sparse (`replay::SparseReplayModels`).
#![no_std]
#![no_main]

use core::ptr::addr_of_mut;

use core::fmt::Write;

use cortex_m_rt::entry;
use cortex_m_semihosting::hio;
use footfall_firmware::controller::{Controller, TickOutput};
use footfall_firmware::learner::FootPlacement;
use footfall_hal::bus::{BusConfig, BusRobot, switch_drive};
use footfall_hal::drives::client::FootfallOnly;
use footfall_hal::protocol::{BoomFeedbackRepr, DriveFeedbackRepr, Message};
use footfall_hal::robot::{apply, read_sensors_into};
use footfall_hal::rx::{self, RxCounts, RxDrain, RxProducer};
use footfall_hal::tx::Queued;
use footfall_hal::types::{Instant, Joint, JointState, Sample, Sensors};
use footfall_qemu::memory_can::{Frame, MemoryCan};
use footfall_qemu::replay::{self, Log};
use heapless::spsc::Queue;

use footfall_qemu::{POLICY, SENSOR_LOG, exit, footfall_marker, stack};

/// The control period, µs (1 kHz).
const PERIOD_US: u64 = 1_000;

#[cfg(not(feature = "an500"))]
type CountModels = footfall_firmware::learner::Models;
#[cfg(feature = "an500")]
type CountModels = replay::SparseReplayModels;

#[allow(unsafe_code, reason = "a zeroed static too large for the stack")]
static mut MODELS: CountModels = unsafe { core::mem::zeroed() };

// One letter per tick; the fixture has at most this many ticks.
const MAX_TICKS: usize = 4096;

// Starts a trial and calls `tick` for each of the log's sensor snapshots, storing the kind of
// tick it returns (one letter, `replay::tick_kind`); returns how many ticks ran.
fn replay_log<P: FootPlacement>(
    log: &Log<'_>,
    controller: &mut Controller<P>,
    kinds: &mut [u8],
    mut tick: impl FnMut(&mut Controller<P>, &Sensors) -> u8,
) -> usize {
    let _ = controller.start_trial(log.start);
    let n = log.len().min(kinds.len());
    for (i, kind) in kinds.iter_mut().enumerate().take(n) {
        let Some(sensors) = log.sensors(i) else {
            break;
        };
        *kind = tick(controller, &sensors);
    }
    n
}

// Not inlined: its frame (with the tick inlined into it) lies below the painted stack pointer.
#[inline(never)]
fn run<P: FootPlacement>(
    log: &Log<'_>,
    controller: &mut Controller<P>,
    kinds: &mut [u8],
    learning: impl Fn(&P) -> bool,
) -> usize {
    replay_log(log, controller, kinds, |controller, sensors| {
        // Updates still under way when a tick starts: it does a slice of them (`W`).
        let busy = learning(controller.placement());
        footfall_marker(1);
        let out = controller.tick(sensors.now, sensors);
        footfall_marker(2);
        match replay::tick_kind(&out) {
            b'-' if busy => b'W',
            k => k,
        }
    })
}

// The frames the drives and the boom board send for `sensors` (values the wire cannot carry are
// left out: that reading goes stale), arrived one period before the tick, as they answer the
// last COMMAND at once: the board's RX interrupt stamps them then.
fn feed(can: &mut MemoryCan, sensors: &Sensors) {
    let topology = sensors.topology;
    let arrived = Instant::from_ticks(sensors.now.as_ticks().saturating_sub(PERIOD_US));
    for &joint in topology.joints() {
        let leg = joint.leg();
        let switch = joint == switch_drive(topology, leg) && sensors.contact(leg);
        if let Ok(feedback) = DriveFeedbackRepr::from_state(sensors.joint(joint), switch, false) {
            let message = Message::DriveFeedback { joint, feedback };
            if let Some(f) = message.emit().to_can::<Frame>() {
                can.push_arrived(f, arrived);
            }
        }
    }
    if let Ok(boom) = BoomFeedbackRepr::from_hip(sensors.hip.value)
        && let Some(f) = Message::BoomFeedback(boom).emit().to_can::<Frame>()
    {
        can.push_arrived(f, arrived);
    }
}

// The board's tick (firmware/boards/*/src/main.rs) without its hardware: poll the bus, read,
// tick, command.
#[inline(never)]
fn run_board<P: FootPlacement>(
    log: &Log<'_>,
    bus: &mut BusRobot<Queued<MemoryCan>, [u8; 0], FootfallOnly>,
    controller: &mut Controller<P>,
    kinds: &mut [u8],
) -> usize {
    // As the board keeps them: one snapshot and one output, filled in place each tick.
    let mut read = Sensors {
        now: Instant::from_ticks(0),
        topology: log.topology,
        joints: [Sample::default(); 4],
        contacts: [Sample::default(); 2],
        hip: Sample::default(),
    };
    let mut out = TickOutput::default();
    replay_log(log, controller, kinds, |controller, sensors| {
        feed(bus.can_mut().inner_mut(), sensors);
        footfall_marker(1);
        let _ = bus.poll(sensors.now);
        let kind = match read_sensors_into(bus, &mut read) {
            Ok(()) => {
                controller.tick_into(sensors.now, &read, &mut out);
                let _ = apply(bus, &out.command);
                replay::tick_kind(&out)
            }
            Err(_) => b'x',
        };
        footfall_marker(2);
        kind
    })
}

/// Frames through the receive path, counted one by one.
const RX_FRAMES: usize = 16;

// Each frame into the queue as the RX interrupt puts it (`R`), then out as the tick takes it
// (`P`): one span each.
#[inline(never)]
fn run_rx(kinds: &mut [u8]) -> usize {
    static COUNTS: RxCounts = RxCounts::new();
    let mut urgent: Queue<(Frame, u32), 4> = Queue::new();
    let mut feedback: Queue<(Frame, u32), { RX_FRAMES + 1 }> = Queue::new();
    let (_, urgent_out) = urgent.split();
    let (feedback_in, feedback_out) = feedback.split();
    let mut isr = RxProducer::new(feedback_in, &COUNTS);
    let mut drain = RxDrain::new(urgent_out, feedback_out, &COUNTS);
    let state = JointState {
        angle_rad: 0.25,
        velocity_rad_s: -1.5,
    };
    let Some(frame) = DriveFeedbackRepr::from_state(state, false, false)
        .ok()
        .and_then(|feedback| {
            Message::DriveFeedback {
                joint: Joint::HipL,
                feedback,
            }
            .emit()
            .to_can::<Frame>()
        })
    else {
        return 0;
    };
    let mut n = 0;
    for i in 0..RX_FRAMES as u32 {
        let stamp = core::hint::black_box(168_000 * i);
        footfall_marker(1);
        let queued = isr.push(frame, stamp);
        footfall_marker(2);
        kinds[n] = if queued { b'R' } else { b'x' };
        n += 1;
    }
    let mut arrived = 0u64;
    for _ in 0..RX_FRAMES {
        footfall_marker(1);
        let got = drain
            .pop()
            .map(|(_, stamp)| rx::arrival_us(20_000, 168_000 * 20, stamp, 168));
        footfall_marker(2);
        arrived = arrived.wrapping_add(core::hint::black_box(got).unwrap_or(0));
        kinds[n] = b'P';
        n += 1;
    }
    core::hint::black_box(arrived);
    n
}

#[entry]
fn main() -> ! {
    #[allow(unsafe_code, reason = "the only reference to MODELS, taken once")]
    let models: &'static mut CountModels = unsafe { &mut *addr_of_mut!(MODELS) };
    let Ok(log) = Log::parse(SENSOR_LOG) else {
        exit(false)
    };
    let mut kinds = [[0u8; MAX_TICKS]; 3];
    let mut rx_kinds = [0u8; 2 * RX_FRAMES];
    // An empty span first: the markers' own cost, which count.sh subtracts.
    footfall_marker(1);
    footfall_marker(2);

    // Loading the policy blob (what the board does with one from the bus): one span.
    footfall_marker(1);
    let loaded = replay::load_policy(POLICY, &mut models.policy);
    footfall_marker(2);
    if loaded.is_err() {
        exit(false)
    }
    let sp = stack::paint();
    let n_policy = run(
        &log,
        &mut replay::policy_controller(&models.policy),
        &mut kinds[0],
        |_| false,
    );
    let stack_policy = stack::used(sp);
    let Ok(mut controller) = replay::learner_controller(&mut *models) else {
        exit(false)
    };
    let sp = stack::paint();
    let n_learner = run(&log, &mut controller, &mut kinds[1], |l| l.is_working());
    let stack_learner = stack::used(sp);

    // The policy again, behind the bus client (the policy was loaded into the models' slot,
    // which the learner has since reset: load it again).
    if replay::load_policy(POLICY, &mut models.policy).is_err() {
        exit(false)
    }
    // The board's client: Footfall's own robot, no ODrive or MIT drives, its frames through the
    // transmit queue as on the board.
    let mut bus = BusRobot::footfall_only(
        Queued::new(MemoryCan::default()),
        BusConfig::new(log.topology),
        [],
    );
    let sp = stack::paint();
    let n_board = run_board(
        &log,
        &mut bus,
        &mut replay::policy_controller(&models.policy),
        &mut kinds[2],
    );
    let stack_board = stack::used(sp);

    // The board's receive path (hal::rx): what an RX interrupt does with each frame (queue
    // it with its cycle-counter stamp), then what the tick does (take it, stamp first, and
    // turn the stamp into µs), per frame, for a cycle's worth of drive feedback.
    let n_rx = run_rx(&mut rx_kinds);

    let Ok(mut out) = hio::hstdout() else {
        exit(false)
    };
    let _ = out.write_all(b"kinds load L\nkinds policy ");
    let _ = out.write_all(&kinds[0][..n_policy]);
    let _ = out.write_all(b"\nkinds learner ");
    let _ = out.write_all(&kinds[1][..n_learner]);
    let _ = out.write_all(b"\nkinds board ");
    let _ = out.write_all(&kinds[2][..n_board]);
    let _ = out.write_all(b"\nkinds rx ");
    let _ = out.write_all(&rx_kinds[..n_rx]);
    let _ = out.write_all(b"\n");
    let _ = writeln!(out, "stack policy {stack_policy}");
    let _ = writeln!(out, "stack learner {stack_learner}");
    let _ = writeln!(out, "stack board {stack_board}");
    exit(true)
}
