//! The operator's tools on a running robot's bus, as the PC tool node (id 7): `estop` sends
//! the emergency stop as the protocol says (at once, then every 100 ms while it is held),
//! `clear` sends the operator's `CLEAR` and reads back from the controller's heartbeat whether
//! it went back to rest, and `send-policy` transfers a `.fflp` to a running controller (the runner or the board) in
//! `BLOB_SEGMENT` frames and says whether it arrived whole or why not.
//!
//! Generic over embedded-can's `Can`, so tests run them on the in-memory bus against a running
//! runner; the commands open SocketCAN.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use footfall_firmware::safety::FaultCode;
use footfall_hal::embedded_can::nb::Can;
use footfall_hal::protocol::ids::Node;
use footfall_hal::protocol::schedule::EMERGENCY_STOP_REPEAT_US;
use footfall_hal::protocol::segmented::{
    BlobKind, SEGMENT_PERIOD_US, Sender, TransferError, TransferStatus,
};
use footfall_hal::protocol::{
    self as protocol, ClearRepr, EmergencyStopRepr, ErrorCode, HeartbeatRepr, Message, NodeState,
    RawFrame,
};

/// How long `send-policy` waits for the controller's answer to a START or to the last
/// segment before it gives up.
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(2);

/// How `send-policy` ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SendOutcome {
    /// The controller has the blob whole, its CRC matched: it checks the policy against its
    /// configuration and loads it at its next trial (its report says which, or why not).
    Complete,
    /// The controller refused the transfer.
    Refused(TransferError),
    /// No answer within [`ANSWER_TIMEOUT`].
    NoAnswer {
        /// What was being waited for: "the START" or "the last segment".
        after: &'static str,
    },
    /// Stopped by the operator; the transfer was aborted.
    Stopped,
}

impl core::fmt::Display for SendOutcome {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SendOutcome::Complete => f.write_str(
                "taken: the controller has the policy whole (CRC matched) and loads it at its \
                 next trial if it was learned for its configuration (its report.json says)",
            ),
            SendOutcome::Refused(TransferError::Busy) => f.write_str(
                "refused: the controller still holds a policy it has not loaded; wait for its \
                 next trial and send again",
            ),
            SendOutcome::Refused(TransferError::TooLarge) => f.write_str(
                "refused: larger than the controller takes (a board without learning takes the \
                 policy alone: send the .fflp `learn` wrote, not the learner's .bin)",
            ),
            SendOutcome::Refused(e) => write!(
                f,
                "refused: {e:?} (segments lost or out of order on the bus: check its load and \
                 send again)"
            ),
            SendOutcome::NoAnswer { after } => write!(
                f,
                "no answer after {after} within {} s: is the controller running on this bus, \
                 and is the interface up?",
                ANSWER_TIMEOUT.as_secs()
            ),
            SendOutcome::Stopped => f.write_str("stopped: the transfer was aborted"),
        }
    }
}

fn transmit<C: Can>(can: &mut C, raw: RawFrame) -> Result<(), String> {
    let frame = raw
        .to_can::<C::Frame>()
        .ok_or("the driver cannot carry a standard frame")?;
    // A full queue: wait for room, as long as a frame's time on the wire.
    for _ in 0..1_000 {
        match can.transmit(&frame) {
            Ok(_) => return Ok(()),
            Err(nb::Error::WouldBlock) => std::thread::sleep(Duration::from_micros(100)),
            Err(nb::Error::Other(e)) => return Err(format!("the bus refused a frame: {e:?}")),
        }
    }
    Err("the bus took no frame for 100 ms: is it up, and is another node on it?".into())
}

// The next transfer status on the bus within `timeout`, or None.
fn status<C: Can>(can: &mut C, timeout: Duration, stop: &AtomicBool) -> Option<TransferStatus> {
    let started = Instant::now();
    loop {
        match can.receive() {
            Ok(frame) => {
                let Ok(raw) = RawFrame::from_can(&frame) else {
                    continue;
                };
                if let Ok(Message::BlobStatus(s)) = Message::parse(&raw) {
                    return Some(s.status);
                }
            }
            // Nothing queued: wait, until `timeout` (0: look once).
            Err(_) if started.elapsed() >= timeout || stop.load(Ordering::Relaxed) => {
                return None;
            }
            Err(_) => std::thread::sleep(Duration::from_micros(200)),
        }
    }
}

/// Sends `blob` (a `.fflp`) to the controller on `can`: the START, its `Ready`, then every
/// segment `period` apart (the protocol's [`SEGMENT_PERIOD_US`] on a real bus), then its
/// `Complete` or failure. `progress` sees the segments sent of the total.
pub fn send_policy<C: Can>(
    can: &mut C,
    blob: &[u8],
    period: Duration,
    stop: &AtomicBool,
    mut progress: impl FnMut(usize, usize),
) -> Result<SendOutcome, String> {
    let mut sender = Sender::new(BlobKind::LearnedState, blob).ok_or_else(|| {
        format!(
            "a policy of {} bytes cannot be sent (empty, or beyond the transfer's limit)",
            blob.len()
        )
    })?;
    let total = sender.frames_total();
    let Some(start) = sender.next() else {
        return Err("the transfer has no START".into());
    };
    transmit(can, start)?;
    match status(can, ANSWER_TIMEOUT, stop) {
        Some(TransferStatus::Ready) => {}
        Some(TransferStatus::Failed(e)) => return Ok(SendOutcome::Refused(e)),
        Some(_) | None if stop.load(Ordering::Relaxed) => {
            transmit(can, Sender::abort_frame())?;
            return Ok(SendOutcome::Stopped);
        }
        Some(_) | None => return Ok(SendOutcome::NoAnswer { after: "the START" }),
    }
    let mut sent = 1;
    for segment in sender {
        if stop.load(Ordering::Relaxed) {
            transmit(can, Sender::abort_frame())?;
            return Ok(SendOutcome::Stopped);
        }
        transmit(can, segment)?;
        sent += 1;
        progress(sent, total);
        std::thread::sleep(period);
        // Read as it goes: a controller that gave up on the transfer says so at once, and the
        // receive queue never fills with what came before the answer.
        match status(can, Duration::ZERO, stop) {
            Some(TransferStatus::Failed(e)) => return Ok(SendOutcome::Refused(e)),
            Some(TransferStatus::Complete) => return Ok(SendOutcome::Complete),
            _ => {}
        }
    }
    Ok(match status(can, ANSWER_TIMEOUT, stop) {
        Some(TransferStatus::Complete) => SendOutcome::Complete,
        Some(TransferStatus::Failed(e)) => SendOutcome::Refused(e),
        Some(_) | None => SendOutcome::NoAnswer {
            after: "the last segment",
        },
    })
}

/// The emergency stop from the tool node: sent at once and every 100 ms until `stop` is set
/// (the drives and controllers that start later hear it too). Returns the frames sent.
pub fn emergency_stop<C: Can>(can: &mut C, stop: &AtomicBool) -> Result<u64, String> {
    let frame = Message::EmergencyStop(EmergencyStopRepr {
        source: Some(Node::Tool),
        reason: ErrorCode::Gate(FaultCode::EmergencyStop),
    })
    .emit();
    let mut sent = 0;
    let period = Duration::from_micros(u64::from(EMERGENCY_STOP_REPEAT_US));
    loop {
        transmit(can, frame)?;
        sent += 1;
        let until = Instant::now() + period;
        while Instant::now() < until {
            if stop.load(Ordering::Relaxed) {
                return Ok(sent);
            }
            // Drain what arrives, so a socket's queue does not fill.
            let _ = can.receive();
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// How long `clear` watches the controller's heartbeat (sent every 100 ms) for its rest.
pub const CLEAR_WAIT: Duration = Duration::from_secs(1);
/// How often `clear` sends the `CLEAR` again while the controller's heartbeat still reports a
/// latch (a frame a full receive queue dropped).
pub const CLEAR_REPEAT: Duration = Duration::from_millis(300);

/// What `clear` read back from the controller's heartbeat.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ClearOutcome {
    /// The controller reports no latch an operator must lift: `Ready` (at rest, torque off; its
    /// next trial follows the rest), `Operational` (its next trial has started), or `Fault` of
    /// the robot's fall, which the rest before the next trial clears.
    Cleared(NodeState),
    /// An e-stop came after the clear (a stop button held, a `footfall-controller estop`
    /// still running): the controller latched it again.
    StopStillSent {
        /// Who sends it, by name.
        by: &'static str,
    },
    /// The controller still reports a latch within [`CLEAR_WAIT`].
    Latched {
        /// Its last heartbeat.
        controller: HeartbeatRepr,
        /// The other nodes whose last heartbeat reports a latch (`Fault`, `EmergencyStop`).
        nodes: Vec<(Node, HeartbeatRepr)>,
    },
    /// No heartbeat of the controller within [`CLEAR_WAIT`].
    NoHeartbeat {
        /// The bus, for the message.
        on: String,
    },
    /// Stopped by the operator before the controller answered.
    Stopped,
}

impl ClearOutcome {
    /// Whether the controller went back to rest (or on to its next trial).
    pub fn is_cleared(&self) -> bool {
        matches!(self, ClearOutcome::Cleared(_))
    }
}

// What to check for a latch the clear did not lift.
fn latch_hint(code: ErrorCode) -> &'static str {
    match code.fault() {
        Some(FaultCode::EmergencyStop) => {
            "an e-stop is still being sent (stop `footfall-controller estop`, release the stop \
             button) or a drive still holds its stop; clear again once it is released"
        }
        Some(FaultCode::Fall | FaultCode::JointLimit) => {
            "the robot fell; this clears by itself after the rest between trials"
        }
        Some(FaultCode::Stale) => {
            "a node stopped answering: find it with `footfall-controller check`, check its \
             power and wiring, then clear again"
        }
        Some(FaultCode::RobotError) => {
            "a drive reports a fault or the bus failed: see each node with `footfall-controller \
             check`, fix it, then clear again"
        }
        Some(FaultCode::NonFinite | FaultCode::OutOfRange) => {
            "a reading is bad: check the sensors with `footfall-controller check`, then clear \
             again"
        }
        None if code == ErrorCode::BusError => {
            "the board lost frames on receive: check the bus's load, wiring and termination, \
             then clear again"
        }
        None => "see the node's state with `footfall-controller check`, then clear again",
    }
}

impl core::fmt::Display for ClearOutcome {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ClearOutcome::Cleared(NodeState::Operational) => {
                f.write_str("cleared: the controller is walking its next trial")
            }
            ClearOutcome::Cleared(NodeState::Fault) => f.write_str(
                "cleared: the controller reports the robot's fall (torque went off with the \
                 stop), which it clears at the rest before its next trial: put the robot back",
            ),
            ClearOutcome::Cleared(_) => f.write_str(
                "cleared: the controller is at rest (torque off) and starts its next trial \
                 after the rest",
            ),
            ClearOutcome::StopStillSent { by } => write!(
                f,
                "an e-stop from {by} is still being sent (a `footfall-controller estop` running, \
                 a stop button held): release it, then clear again"
            ),
            ClearOutcome::Latched { controller, nodes } => {
                write!(
                    f,
                    "the controller still reports {:?} ({}, {}): {}",
                    controller.state,
                    controller.code.name(),
                    controller.code,
                    latch_hint(controller.code)
                )?;
                for (node, hb) in nodes {
                    write!(
                        f,
                        "; {} reports {:?} ({})",
                        node.name(),
                        hb.state,
                        hb.code.name()
                    )?;
                }
                Ok(())
            }
            ClearOutcome::NoHeartbeat { on } => write!(
                f,
                "no controller heartbeat on {on} within {} s: is the controller running on \
                 this bus, and is the interface up?",
                CLEAR_WAIT.as_secs()
            ),
            ClearOutcome::Stopped => f.write_str("stopped before the controller answered"),
        }
    }
}

fn latched(state: NodeState) -> bool {
    matches!(state, NodeState::Fault | NodeState::EmergencyStop)
}

// A latch only an operator lifts: not the fall of a robot whose torque the stop took off, which
// the controller clears itself at the rest before its next trial.
fn awaits_operator(hb: &HeartbeatRepr) -> bool {
    latched(hb.state)
        && !matches!(
            hb.code.fault(),
            Some(FaultCode::Fall | FaultCode::JointLimit)
        )
}

/// An e-stop frame sooner than this after the clear may have been queued before it.
const STOP_IN_FLIGHT: Duration = Duration::from_millis(20);

/// The operator's clear from the tool node: a `CLEAR` of the e-stop and the faults that wait
/// for an operator, sent at once and again every [`CLEAR_REPEAT`] while the controller's
/// heartbeat reports a latch; then what the controller's heartbeat says within
/// [`CLEAR_WAIT`]. The controller counts as cleared once its heartbeat reports no latch and no
/// e-stop has come for one e-stop repeat period (100 ms) and a half after the clear; an e-stop
/// after it is a stop still held. `on` names the bus in the outcome. The clear never turns
/// torque on: the controller rests, then starts its next trial.
pub fn clear<C: Can>(can: &mut C, on: &str, stop: &AtomicBool) -> Result<ClearOutcome, String> {
    let frame = Message::Clear(ClearRepr::TOOL_ALL).emit();
    let started = Instant::now();
    let quiet = Duration::from_micros(u64::from(EMERGENCY_STOP_REPEAT_US) * 3 / 2);
    let mut last_sent = started;
    transmit(can, frame)?;
    let mut heartbeats: [Option<HeartbeatRepr>; 7] = [None; 7];
    while started.elapsed() < CLEAR_WAIT {
        if stop.load(Ordering::Relaxed) {
            return Ok(ClearOutcome::Stopped);
        }
        match can.receive() {
            Ok(f) => {
                if let Some(e) = protocol::emergency_stop_of(&f)
                    && started.elapsed() >= STOP_IN_FLIGHT
                {
                    return Ok(ClearOutcome::StopStillSent {
                        by: e.source_name(),
                    });
                }
                let Ok(raw) = RawFrame::from_can(&f) else {
                    continue;
                };
                if let Ok(Message::Heartbeat { node, heartbeat }) = Message::parse(&raw) {
                    heartbeats[usize::from(node.id() - 1)] = Some(heartbeat);
                }
            }
            Err(_) => std::thread::sleep(Duration::from_micros(200)),
        }
        if let Some(hb) = heartbeats[0]
            && !awaits_operator(&hb)
            && started.elapsed() >= quiet
        {
            return Ok(ClearOutcome::Cleared(hb.state));
        }
        if last_sent.elapsed() >= CLEAR_REPEAT {
            transmit(can, frame)?;
            last_sent = Instant::now();
        }
    }
    Ok(match heartbeats[0] {
        None => ClearOutcome::NoHeartbeat { on: on.to_owned() },
        Some(controller) => ClearOutcome::Latched {
            controller,
            nodes: Node::ALL[1..]
                .iter()
                .filter_map(|&n| {
                    heartbeats[usize::from(n.id() - 1)]
                        .filter(|hb| latched(hb.state))
                        .map(|hb| (n, hb))
                })
                .collect(),
        },
    })
}

/// The segment period of the protocol.
pub const fn segment_period() -> Duration {
    Duration::from_micros(SEGMENT_PERIOD_US as u64)
}
