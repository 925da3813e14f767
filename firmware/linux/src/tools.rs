//! The operator's tools on a running robot's bus, as the PC tool node (id 7): `estop` sends
//! the emergency stop as the protocol says (at once, then every 100 ms while it is held), and
//! `send-policy` transfers a `.fflp` to a running controller (the runner or the board) in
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
use footfall_hal::protocol::{EmergencyStopRepr, ErrorCode, Message, RawFrame};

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

/// The segment period of the protocol.
pub const fn segment_period() -> Duration {
    Duration::from_micros(SEGMENT_PERIOD_US as u64)
}
