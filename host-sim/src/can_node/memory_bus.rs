//! [`MemoryBus`]: an in-memory CAN bus, untimed or timed at a bit rate (arbitration by
//! identifier, the transmit mailboxes, the receive queues), and its [`MemoryPort`]s.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

pub use footfall_hal::bus::MemoryFrame;
use footfall_hal::bus::StampedReceive;
use footfall_hal::embedded_can;
use footfall_hal::embedded_can::nb::Can;
use footfall_hal::protocol::RawFrame;
use footfall_hal::protocol::schedule::{frame_bits, worst_case_frame_bits};
use footfall_hal::types::Instant;

/// An error of the [`MemoryBus`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MemoryBusError {
    /// A thread holding the bus panicked.
    Poisoned,
    /// The port is bus-off ([`MemoryBus::set_bus_off`]): it neither sends nor receives until
    /// it recovers.
    BusOff,
    /// No mailbox came free for a frame in 1 ms of a timed bus's time: the wire is jammed.
    Jammed,
}

impl embedded_can::Error for MemoryBusError {
    fn kind(&self) -> embedded_can::ErrorKind {
        embedded_can::ErrorKind::Other
    }
}

/// A port's transmit mailboxes on a timed bus: bxCAN's 3 (the board's controller).
pub const TX_MAILBOXES: usize = 3;

/// Frames a port's receive queue holds on a timed bus before it drops (and counts) the next:
/// a socket's receive buffer, or the board's queues.
pub const RX_QUEUE_FRAMES: usize = 256;

#[derive(Debug, Default)]
pub(super) struct Wire {
    // Per port: each frame with its arrival (only on a timed bus).
    inboxes: Vec<VecDeque<(MemoryFrame, Option<Instant>)>>,
    log: Vec<MemoryFrame>,
    pub(super) timing: Option<Timing>,
}

// The timed bus: arbitration by identifier, frames taking their bit time, bounded queues.
#[derive(Debug)]
pub(super) struct Timing {
    bit_ns: u64,
    pub(super) clock_ns: u64,
    // Per port (indexed as the inboxes): the frames waiting, and how many mailboxes it has.
    outboxes: Vec<Vec<MemoryFrame>>,
    mailboxes: Vec<usize>,
    lost: Vec<u32>,
    bus_off_until_ns: Vec<u64>,
    // A node that always has this frame pending (a fault test).
    babbler: Option<MemoryFrame>,
    babbled: u64,
    // The frame on the wire past the end of the last run: it arrives at its end.
    in_flight: Option<(MemoryFrame, Option<usize>, u64)>,
}

impl Timing {
    pub(super) fn is_bus_off(&self, port: usize) -> bool {
        self.bus_off_until_ns
            .get(port)
            .is_some_and(|&until| self.clock_ns < until)
    }
}

impl Wire {
    pub(super) fn add_port(&mut self, mailboxes: usize) -> usize {
        self.inboxes.push(VecDeque::new());
        if let Some(t) = &mut self.timing {
            t.outboxes.push(Vec::new());
            t.mailboxes.push(mailboxes);
            t.lost.push(0);
            t.bus_off_until_ns.push(0);
        }
        self.inboxes.len() - 1
    }

    // Puts `frame` in every inbox but `from`'s (and the log), stamped `at`.
    pub(super) fn deliver(&mut self, from: Option<usize>, frame: MemoryFrame, at: Option<Instant>) {
        self.log.push(frame);
        for (i, inbox) in self.inboxes.iter_mut().enumerate() {
            if Some(i) == from {
                continue;
            }
            match &mut self.timing {
                None => inbox.push_back((frame, at)),
                Some(t) if t.is_bus_off(i) => {}
                Some(t) if inbox.len() >= RX_QUEUE_FRAMES => {
                    t.lost[i] = t.lost[i].saturating_add(1)
                }
                Some(_) => inbox.push_back((frame, at)),
            }
        }
    }

    // The timed bus for `duration_ns`: while a frame is pending, the lowest identifier of all
    // the ports' mailboxes (and the babbler's) wins the arbitration and takes the wire for its
    // bits (stuffing included) and the 3-bit interframe space; a frame started runs to its end.
    pub(super) fn run_for(&mut self, duration_ns: u64) {
        let Some(t) = &mut self.timing else {
            return;
        };
        let end_ns = t.clock_ns + duration_ns;
        loop {
            let Some(t) = &mut self.timing else {
                return;
            };
            if let Some((frame, source, done_ns)) = t.in_flight {
                if done_ns > end_ns {
                    t.clock_ns = end_ns;
                    break;
                }
                t.in_flight = None;
                t.clock_ns = done_ns;
                self.deliver(source, frame, Some(Instant::from_ticks(done_ns / 1_000)));
                continue;
            }
            if t.clock_ns >= end_ns {
                break;
            }
            let mut winner: Option<(u32, Option<(usize, usize)>)> =
                t.babbler.map(|frame| (arbitration_key(&frame), None));
            for (port, outbox) in t.outboxes.iter().enumerate() {
                if t.is_bus_off(port) {
                    continue;
                }
                for (slot, frame) in outbox.iter().enumerate() {
                    let id = arbitration_key(frame);
                    if winner.is_none_or(|(best, _)| id < best) {
                        winner = Some((id, Some((port, slot))));
                    }
                }
            }
            let Some((_, source)) = winner else {
                t.clock_ns = end_ns;
                break;
            };
            let frame = match source {
                Some((port, slot)) => t.outboxes[port].remove(slot),
                None => {
                    t.babbled += 1;
                    t.babbler.expect("the babbler won")
                }
            };
            let bits = RawFrame::from_can(&frame)
                .map(|raw| frame_bits(&raw))
                .unwrap_or_else(|_| worst_case_frame_bits(embedded_can::Frame::dlc(&frame)));
            let done_ns = t.clock_ns + u64::from(bits + INTERFRAME_BITS) * t.bit_ns;
            t.in_flight = Some((frame, source.map(|(port, _)| port), done_ns));
        }
    }
}

// The 3 recessive bits between frames (ISO 11898-1 intermission).
const INTERFRAME_BITS: u32 = 3;

// Which of two frames wins arbitration (the lower key), an extended identifier by its base
// identifier and IDE bit; a queue's order is `footfall_hal::tx::raw_id`'s, the whole identifier.
fn arbitration_key(frame: &MemoryFrame) -> u32 {
    match embedded_can::Frame::id(frame) {
        embedded_can::Id::Standard(id) => u32::from(id.as_raw()),
        // An extended identifier's base identifier arbitrates first; then the IDE bit loses.
        embedded_can::Id::Extended(id) => (id.as_raw() >> 18) << 1 | 1,
    }
}

/// A CAN bus in memory: every frame a port transmits reaches every other port, in order, and
/// the wire's log. Two kinds:
/// - [`MemoryBus::new`]: no time, no arbitration and no loss; a frame arrives as it is sent.
///   It checks the protocol's logic, not timing.
/// - [`MemoryBus::timed`]: a wire at a bit rate that time moves ([`MemoryBus::run_for`]): each
///   port has [`TX_MAILBOXES`] mailboxes (a full set refuses with `WouldBlock`), frames go out
///   by arbitration (lowest identifier first) taking their bit time, arrive stamped with the
///   wire's time, and a receive queue beyond [`RX_QUEUE_FRAMES`] drops and counts
///   ([`StampedReceive::frames_lost`]). Fault tests add a babbling node
///   ([`MemoryBus::set_babbler`]) and take a port bus-off ([`MemoryBus::set_bus_off`]). Not
///   modelled: error frames and their retransmissions, bit errors, acknowledgement.
#[derive(Debug, Clone, Default)]
pub struct MemoryBus {
    pub(super) wire: Arc<Mutex<Wire>>,
}

impl MemoryBus {
    /// A bus with no ports and no time.
    pub fn new() -> Self {
        MemoryBus::default()
    }

    /// A timed bus at `bits_per_s` (the protocol's 1 Mbit/s: 1,000,000) whose clock starts at
    /// `start_us`, µs (the controller's clock).
    pub fn timed(bits_per_s: u32, start_us: u64) -> Self {
        let wire = Wire {
            timing: Some(Timing {
                bit_ns: 1_000_000_000 / u64::from(bits_per_s.max(1)),
                clock_ns: start_us * 1_000,
                outboxes: Vec::new(),
                mailboxes: Vec::new(),
                lost: Vec::new(),
                bus_off_until_ns: Vec::new(),
                babbler: None,
                babbled: 0,
                in_flight: None,
            }),
            ..Wire::default()
        };
        MemoryBus {
            wire: Arc::new(Mutex::new(wire)),
        }
    }

    /// A new node's port on the bus ([`TX_MAILBOXES`] on a timed bus).
    pub fn port(&self) -> MemoryPort {
        self.port_with_mailboxes(TX_MAILBOXES)
    }

    /// A port with `mailboxes` transmit mailboxes on a timed bus: one port that plays several
    /// nodes (the simulator's drives and boom board) has each node's.
    pub fn port_with_mailboxes(&self, mailboxes: usize) -> MemoryPort {
        let index = match self.wire.lock() {
            Ok(mut wire) => wire.add_port(mailboxes),
            // A poisoned bus: the port never receives.
            Err(_) => usize::MAX,
        };
        MemoryPort {
            wire: Arc::clone(&self.wire),
            index,
            taken: VecDeque::new(),
        }
    }

    /// Puts a frame on the bus from outside every port (an injector): all ports receive it
    /// (on a timed bus, at the wire's time and without taking it).
    pub fn inject(&self, frame: MemoryFrame) {
        if let Ok(mut wire) = self.wire.lock() {
            let at = wire
                .timing
                .as_ref()
                .map(|t| Instant::from_ticks(t.clock_ns / 1_000));
            wire.deliver(None, frame, at);
        }
    }

    /// Moves a timed bus's clock on by `us` µs, sending what the arbitration lets through (a
    /// bus without time: nothing to do).
    pub fn run_for(&self, us: u64) {
        if let Ok(mut wire) = self.wire.lock() {
            wire.run_for(us * 1_000);
        }
    }

    /// A babbling node on a timed bus: from now on it always has `frame` pending (`None`
    /// silences it). With an identifier below every other it wins every arbitration.
    pub fn set_babbler(&self, frame: Option<MemoryFrame>) {
        if let Ok(mut wire) = self.wire.lock()
            && let Some(t) = &mut wire.timing
        {
            t.babbler = frame;
        }
    }

    /// Frames the babbler has put on the wire.
    pub fn babbled(&self) -> u64 {
        self.wire
            .lock()
            .ok()
            .and_then(|wire| wire.timing.as_ref().map(|t| t.babbled))
            .unwrap_or(0)
    }

    /// Takes `port` bus-off on a timed bus for `us` µs from the wire's now (its error counter
    /// past 255; the recovery of 128 × 11 recessive bits is part of `us`): its mailboxes are
    /// aborted, it sends and receives nothing, and its transmits fail with
    /// [`MemoryBusError::BusOff`] until then.
    pub fn set_bus_off(&self, port: &MemoryPort, us: u64) {
        if let Ok(mut wire) = self.wire.lock() {
            let Wire {
                inboxes, timing, ..
            } = &mut *wire;
            if let Some(t) = timing
                && port.index < t.outboxes.len()
            {
                t.bus_off_until_ns[port.index] = t.clock_ns + us * 1_000;
                t.outboxes[port.index].clear();
                inboxes[port.index].clear();
            }
        }
    }

    /// Frames of `port` not yet arrived: in its mailboxes or on the wire (a bus without time:
    /// none).
    pub fn pending(&self, port: &MemoryPort) -> usize {
        self.wire
            .lock()
            .ok()
            .and_then(|wire| {
                wire.timing.as_ref().and_then(|t| {
                    let on_wire = t
                        .in_flight
                        .is_some_and(|(_, from, _)| from == Some(port.index));
                    t.outboxes
                        .get(port.index)
                        .map(|outbox| outbox.len() + usize::from(on_wire))
                })
            })
            .unwrap_or(0)
    }

    /// Sets a timed bus's clock, µs.
    pub(super) fn set_clock_us(&self, us: u64) {
        if let Ok(mut wire) = self.wire.lock()
            && let Some(t) = &mut wire.timing
        {
            t.clock_ns = us * 1_000;
        }
    }

    /// Forgets the wire's log, keeping its memory (a long run that does not read it).
    pub fn clear_log(&self) {
        if let Ok(mut wire) = self.wire.lock() {
            wire.log.clear();
        }
    }

    /// Every frame on the wire since the last call, in order.
    pub fn take_log(&self) -> Vec<MemoryFrame> {
        self.wire
            .lock()
            .map(|mut wire| std::mem::take(&mut wire.log))
            .unwrap_or_default()
    }
}

/// One node's connection to a [`MemoryBus`].
#[derive(Debug)]
pub struct MemoryPort {
    wire: Arc<Mutex<Wire>>,
    index: usize,
    // On a bus without time: the frames taken from the inbox at once, in order, handed out
    // before the inbox is locked again (a poll of five frames locks the bus twice, not six
    // times).
    taken: VecDeque<(MemoryFrame, Option<Instant>)>,
}

impl Can for MemoryPort {
    type Frame = MemoryFrame;
    type Error = MemoryBusError;

    fn transmit(&mut self, frame: &MemoryFrame) -> nb::Result<Option<MemoryFrame>, Self::Error> {
        let mut wire = self
            .wire
            .lock()
            .map_err(|_| nb::Error::Other(MemoryBusError::Poisoned))?;
        match &mut wire.timing {
            None => wire.deliver(Some(self.index), *frame, None),
            Some(t) if t.is_bus_off(self.index) => {
                return Err(nb::Error::Other(MemoryBusError::BusOff));
            }
            Some(t) => {
                let outbox = t
                    .outboxes
                    .get_mut(self.index)
                    .ok_or(nb::Error::Other(MemoryBusError::Poisoned))?;
                if outbox.len() >= t.mailboxes[self.index] {
                    return Err(nb::Error::WouldBlock);
                }
                outbox.push(*frame);
            }
        }
        Ok(None)
    }

    fn receive(&mut self) -> nb::Result<MemoryFrame, Self::Error> {
        self.receive_stamped(Instant::from_ticks(0))
            .map(|(frame, _)| frame)
    }
}

/// A bus without time cannot tell when a frame arrived: its stamp is the poll's time, or the
/// one the caller gives ([`BusRobot::poll_arrived`], as [`BusPlant`] does). A timed bus stamps
/// each frame with the wire's time at its end.
impl StampedReceive for MemoryPort {
    fn receive_stamped(
        &mut self,
        _now: Instant,
    ) -> nb::Result<(MemoryFrame, Option<Instant>), Self::Error> {
        if let Some(frame) = self.taken.pop_front() {
            return Ok(frame);
        }
        let mut wire = self
            .wire
            .lock()
            .map_err(|_| nb::Error::Other(MemoryBusError::Poisoned))?;
        let timed = wire.timing.is_some();
        let inbox = wire
            .inboxes
            .get_mut(self.index)
            .ok_or(nb::Error::WouldBlock)?;
        if timed {
            // The receive queue's bound counts what the node has not taken: one at a time.
            return inbox.pop_front().ok_or(nb::Error::WouldBlock);
        }
        std::mem::swap(inbox, &mut self.taken);
        self.taken.pop_front().ok_or(nb::Error::WouldBlock)
    }

    fn frames_lost(&self) -> u32 {
        self.wire
            .lock()
            .ok()
            .and_then(|wire| {
                wire.timing
                    .as_ref()
                    .and_then(|t| t.lost.get(self.index).copied())
            })
            .unwrap_or(0)
    }
}
