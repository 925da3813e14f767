//! A transmit queue in front of a CAN controller's mailboxes.
//!
//! bxCAN has three transmit mailboxes; a Linux `can0` holds 10 frames in its queue by default.
//! One control cycle can ask for more than that (an ODrive robot's four torques and a COMMAND,
//! an e-stop and a heartbeat on top). [`TxQueue`] holds what the hardware cannot take yet, in
//! priority order — the lowest identifier first, as the bus itself arbitrates, and frames of one
//! identifier in the order they were queued — and [`TxQueue::pump`] moves frames into the
//! hardware as it frees room: on the board from the transmit-mailbox-empty interrupt, on Linux
//! whenever the socket takes frames again.
//!
//! A queued frame belongs to its control cycle. [`TxQueue::expire`] drops what is still queued
//! a whole cycle after it was sent (a torque that late is worse than none: the next cycle's
//! replaces it) and says how many, so that the bus client counts them and faults only when
//! frames miss their cycle several cycles in a row ([`LATE_CYCLES_FAULT`]).
//!
//! [`Queued`] puts a queue in front of any [`embedded_can::nb::Can`] driver that pumps on every
//! call; the board keeps its queue beside its mailboxes and pumps from the interrupt instead.

use crate::types::Instant;
use embedded_can::Frame;
use embedded_can::nb::Can;

use crate::can::StampedReceive;
pub use crate::can::TxStats;

/// Consecutive control cycles whose frames did not all go out before the next cycle began, at
/// which the bus client latches `RobotError` (`BusError::TransmitLate`). One or two such
/// cycles are back-pressure from a busy bus (a burst of other nodes' frames, a retransmission);
/// three in a row is a bus that cannot carry the robot's schedule.
pub const LATE_CYCLES_FAULT: u32 = 3;

/// Frames the queues of the board and the runner hold: a whole cycle of the largest robot (four
/// drives with their bring-up frames, a COMMAND, an e-stop for each drive kind, a heartbeat, a
/// blob status) with room to spare.
pub const QUEUE_FRAMES: usize = 24;

/// A fixed-capacity transmit queue in priority order (no heap).
#[derive(Debug, Clone)]
pub struct TxQueue<F, const N: usize> {
    // Sorted with the most urgent last (popped first): (identifier, sequence) descending.
    frames: heapless::Vec<(u32, u64, F), N>,
    sequence: u64,
    // The sequence when the last cycle began ([`TxQueue::expire`]).
    mark: u64,
    stats: TxStats,
}

impl<F, const N: usize> Default for TxQueue<F, N> {
    fn default() -> Self {
        TxQueue::new()
    }
}

impl<F, const N: usize> TxQueue<F, N> {
    /// An empty queue.
    pub const fn new() -> Self {
        TxQueue {
            frames: heapless::Vec::new(),
            sequence: 0,
            mark: 0,
            stats: TxStats {
                queued: 0,
                expired: 0,
                refused: 0,
                displaced: 0,
                high_water: 0,
            },
        }
    }

    /// Frames waiting.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether no frame waits.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// What the queue has done.
    pub fn stats(&self) -> TxStats {
        self.stats
    }

    /// Drops every waiting frame, uncounted (an operator's clear: what was queued before it,
    /// a drive's stop among it, must not reach the drives after it).
    pub fn discard(&mut self) {
        self.frames.clear();
        self.mark = self.sequence;
    }

    /// Called as each cycle begins: drops the frames that were already waiting when the
    /// previous cycle began (a whole cycle in the queue: the cycle they were for is over) and
    /// returns how many. A frame queued just before a cycle begins (an e-stop handled in the
    /// tick's receive, a bring-up step) keeps the next cycle to go out in.
    pub fn expire(&mut self) -> usize {
        let mark = self.mark;
        let before = self.frames.len();
        self.frames.retain(|&(_, seq, _)| seq > mark);
        self.mark = self.sequence;
        let n = before - self.frames.len();
        self.stats.expired = self.stats.expired.saturating_add(n as u32);
        n
    }
}

impl<F: Frame, const N: usize> TxQueue<F, N> {
    /// Queues `frame` behind every frame at least as urgent. A full queue refuses the least
    /// urgent of its frames and `frame`: `Err(frame)` when that is `frame`, `Ok(Some(other))`
    /// when a queued frame made room for it.
    pub fn push(&mut self, frame: F) -> Result<Option<F>, F> {
        self.sequence = self.sequence.wrapping_add(1);
        self.insert((raw_id(&frame), self.sequence), frame)
    }

    fn insert(&mut self, key: (u32, u64), frame: F) -> Result<Option<F>, F> {
        let mut refused = None;
        if self.frames.is_full() {
            // The least urgent is first; `frame` takes its place only if more urgent.
            match self.frames.first() {
                Some(&(id, seq, _)) if key < (id, seq) => refused = Some(self.frames.remove(0).2),
                _ => {
                    self.stats.refused = self.stats.refused.saturating_add(1);
                    return Err(frame);
                }
            }
        }
        let at = self.frames.partition_point(|&(id, seq, _)| (id, seq) > key);
        if self.frames.insert(at, (key.0, key.1, frame)).is_err() {
            unreachable!("the queue had room or made it");
        }
        self.stats.high_water = self.stats.high_water.max(self.frames.len() as u32);
        if refused.is_some() {
            self.stats.refused = self.stats.refused.saturating_add(1);
        }
        Ok(refused)
    }

    // A frame the hardware handed back: it went to the hardware before anything still queued,
    // so it is the first of its identifier.
    fn take_back(&mut self, frame: F) {
        self.stats.displaced = self.stats.displaced.saturating_add(1);
        let _ = self.insert((raw_id(&frame), 0), frame);
    }

    /// Moves waiting frames into `can`, the most urgent first, until it is full or the queue
    /// is empty. A frame the hardware hands back for a more urgent one is queued again.
    /// Returns the frames handed over, or the driver's first error (the frame it refused is
    /// dropped: an error is not back-pressure).
    pub fn pump<C: Can<Frame = F>>(&mut self, can: &mut C) -> Result<usize, C::Error> {
        let mut sent = 0;
        while let Some((id, seq, frame)) = self.frames.pop() {
            match can.transmit(&frame) {
                Ok(None) => sent += 1,
                Ok(Some(back)) => {
                    sent += 1;
                    // Less urgent than everything the hardware holds now: it waits here.
                    self.take_back(back);
                    break;
                }
                Err(nb::Error::WouldBlock) => {
                    // Back where it was: the end, the most urgent.
                    if self.frames.push((id, seq, frame)).is_err() {
                        unreachable!("it was just taken out");
                    }
                    break;
                }
                Err(nb::Error::Other(e)) => return Err(e),
            }
        }
        Ok(sent)
    }

    /// Queues `frame` and pumps: the frame goes straight to the hardware if nothing more urgent
    /// waits and there is room. `Err(WouldBlock)` only when the queue is full and `frame` is
    /// its least urgent.
    pub fn send<C: Can<Frame = F>>(&mut self, can: &mut C, frame: F) -> nb::Result<(), C::Error> {
        if self.frames.is_empty() {
            match can.transmit(&frame) {
                Ok(None) => return Ok(()),
                Ok(Some(back)) => {
                    self.stats.queued = self.stats.queued.saturating_add(1);
                    self.take_back(back);
                    return Ok(());
                }
                Err(nb::Error::WouldBlock) => {}
                Err(nb::Error::Other(e)) => return Err(nb::Error::Other(e)),
            }
        }
        self.stats.queued = self.stats.queued.saturating_add(1);
        let refused = self.push(frame).is_err();
        self.pump(can).map_err(nb::Error::Other)?;
        // (A queued frame that made room for this one is counted in the stats.)
        if refused {
            Err(nb::Error::WouldBlock)
        } else {
            Ok(())
        }
    }
}

/// A driver with a [`TxQueue`] in front of its transmit: `transmit` queues what the hardware
/// cannot take, and every call (transmit or receive) pumps the queue first. For drivers the
/// caller polls often (a Linux socket, a test double); a driver with a transmit interrupt
/// pumps from the interrupt instead.
#[derive(Debug, Clone)]
pub struct Queued<C: Can, const N: usize = QUEUE_FRAMES> {
    can: C,
    queue: TxQueue<C::Frame, N>,
}

impl<C: Can, const N: usize> Queued<C, N> {
    /// `can` behind an empty queue.
    pub fn new(can: C) -> Self {
        Queued {
            can,
            queue: TxQueue::new(),
        }
    }

    /// The driver.
    pub fn inner(&self) -> &C {
        &self.can
    }

    /// The driver, mutably.
    pub fn inner_mut(&mut self) -> &mut C {
        &mut self.can
    }

    /// The queue.
    pub fn queue(&self) -> &TxQueue<C::Frame, N> {
        &self.queue
    }

    /// Moves what waits into the driver as far as it takes it.
    pub fn pump(&mut self) -> Result<usize, C::Error> {
        self.queue.pump(&mut self.can)
    }
}

impl<C: Can, const N: usize> Can for Queued<C, N> {
    type Frame = C::Frame;
    type Error = C::Error;

    /// Never hands a frame back: what the hardware displaces waits in the queue.
    fn transmit(&mut self, frame: &C::Frame) -> nb::Result<Option<C::Frame>, C::Error> {
        self.queue.send(&mut self.can, clone_frame(frame))?;
        Ok(None)
    }

    fn receive(&mut self) -> nb::Result<C::Frame, C::Error> {
        self.queue.pump(&mut self.can).map_err(nb::Error::Other)?;
        self.can.receive()
    }
}

impl<C: StampedReceive, const N: usize> StampedReceive for Queued<C, N> {
    fn receive_stamped(
        &mut self,
        now: Instant,
    ) -> nb::Result<(C::Frame, Option<Instant>), C::Error> {
        self.queue.pump(&mut self.can).map_err(nb::Error::Other)?;
        self.can.receive_stamped(now)
    }

    fn frames_lost(&self) -> u32 {
        self.can.frames_lost()
    }

    fn expire_transmits(&mut self) -> usize {
        // What the hardware can still take goes; the rest missed its cycle.
        let _ = self.queue.pump(&mut self.can);
        self.queue.expire()
    }

    fn discard_transmits(&mut self) {
        self.queue.discard();
    }

    fn pump_transmits(&mut self) -> usize {
        // A driver error here shows at the next transmit or receive.
        let _ = self.queue.pump(&mut self.can);
        self.queue.len()
    }

    fn transmit_stats(&self) -> Option<TxStats> {
        Some(self.queue.stats())
    }
}

// embedded-can's `Frame` is not `Clone`; a frame is rebuilt from its parts.
fn clone_frame<F: Frame>(frame: &F) -> F {
    let copy = if frame.is_remote_frame() {
        F::new_remote(frame.id(), frame.dlc())
    } else {
        F::new(frame.id(), frame.data())
    };
    match copy {
        Some(f) => f,
        None => unreachable!("a frame's own parts make a valid frame"),
    }
}

/// A frame's identifier as a number (standard identifiers below extended ones of the same
/// value: the bus arbitrates a standard frame first).
pub fn raw_id<F: Frame>(frame: &F) -> u32 {
    match frame.id() {
        embedded_can::Id::Standard(id) => u32::from(id.as_raw()),
        embedded_can::Id::Extended(id) => id.as_raw(),
    }
}

#[cfg(test)]
mod tests {
    extern crate std;

    use std::vec::Vec;

    use embedded_can::{Frame as _, StandardId};
    use proptest::prelude::*;

    use super::*;
    use crate::can::MemoryFrame;

    #[derive(Debug, PartialEq)]
    struct Never;

    impl embedded_can::Error for Never {
        fn kind(&self) -> embedded_can::ErrorKind {
            embedded_can::ErrorKind::Other
        }
    }

    /// bxCAN's three mailboxes as the bxcan crate drives them (0.8, `Tx::transmit`): a frame is
    /// taken only if it is more urgent than every pending one (so that frames of one
    /// identifier keep their order, which the mailboxes' tie-break by index would not); into a
    /// free mailbox, or, with all full, in place of the least urgent, which is handed back. The
    /// wire sends the most urgent pending frame. `capacity` below 3 models a peripheral busy
    /// with frames of its own.
    struct Mailboxes {
        capacity: usize,
        pending: Vec<MemoryFrame>,
        wire: Vec<MemoryFrame>,
    }

    impl Mailboxes {
        fn new(capacity: usize) -> Self {
            Mailboxes {
                capacity,
                pending: Vec::new(),
                wire: Vec::new(),
            }
        }

        fn send_one(&mut self) {
            if let Some(i) = (0..self.pending.len()).min_by_key(|&i| raw_id(&self.pending[i])) {
                let f = self.pending.remove(i);
                self.wire.push(f);
            }
        }
    }

    impl Can for Mailboxes {
        type Frame = MemoryFrame;
        type Error = Never;

        fn transmit(&mut self, frame: &MemoryFrame) -> nb::Result<Option<MemoryFrame>, Never> {
            if self.capacity == 0 || self.pending.iter().any(|p| raw_id(p) <= raw_id(frame)) {
                return Err(nb::Error::WouldBlock);
            }
            if self.pending.len() < self.capacity {
                self.pending.push(*frame);
                return Ok(None);
            }
            let worst = (0..self.pending.len())
                .max_by_key(|&i| raw_id(&self.pending[i]))
                .ok_or(nb::Error::WouldBlock)?;
            Ok(Some(core::mem::replace(&mut self.pending[worst], *frame)))
        }

        fn receive(&mut self) -> nb::Result<MemoryFrame, Never> {
            Err(nb::Error::WouldBlock)
        }
    }

    fn frame(id: u16, tag: u8) -> MemoryFrame {
        MemoryFrame::new(StandardId::new(id).unwrap(), &[tag]).unwrap()
    }

    fn tags_of_queue<const N: usize>(q: &TxQueue<MemoryFrame, N>) -> Vec<(u32, u8)> {
        q.frames
            .iter()
            .map(|(_, _, f)| (raw_id(f), f.data()[0]))
            .collect()
    }

    fn tags(frames: &[MemoryFrame]) -> Vec<(u32, u8)> {
        frames.iter().map(|f| (raw_id(f), f.data()[0])).collect()
    }

    proptest! {
        /// Queued behind mailboxes that take none, then drained one frame at a time: the
        /// frames come out as a stable sort by identifier of the order they were sent.
        #[test]
        fn frames_leave_in_identifier_order_and_in_sent_order_within_one(
            ids in proptest::collection::vec(0u16..8, 1..20),
        ) {
            let mut hw = Mailboxes::new(0);
            let mut q: TxQueue<MemoryFrame, 24> = TxQueue::new();
            let sent: Vec<_> = ids.iter().enumerate().map(|(i, &id)| frame(id, i as u8)).collect();
            for f in &sent {
                q.send(&mut hw, *f).unwrap();
            }
            hw.capacity = 3;
            while !q.is_empty() {
                q.pump(&mut hw).unwrap();
                hw.send_one();
            }
            let mut reference = sent.clone();
            reference.sort_by_key(raw_id);
            prop_assert_eq!(tags(&hw.wire), tags(&reference));
        }

        /// Sending and the wire interleaved over bxCAN's three mailboxes with its swap: every
        /// frame reaches the wire once, and frames of one identifier in the order sent.
        #[test]
        fn no_frame_is_lost_or_doubled_and_one_identifier_keeps_its_order(
            steps in proptest::collection::vec((0u16..6, 0usize..3), 1..60),
        ) {
            let mut hw = Mailboxes::new(3);
            let mut q: TxQueue<MemoryFrame, 64> = TxQueue::new();
            let mut sent = Vec::new();
            for (i, &(id, wire_steps)) in steps.iter().enumerate() {
                let f = frame(id, i as u8);
                sent.push(f);
                q.send(&mut hw, f).unwrap();
                for _ in 0..wire_steps {
                    hw.send_one();
                    q.pump(&mut hw).unwrap();
                }
            }
            while !(q.is_empty() && hw.pending.is_empty()) {
                q.pump(&mut hw).unwrap();
                hw.send_one();
            }
            let mut out = tags(&hw.wire);
            let mut all = tags(&sent);
            for id in 0..6 {
                let of = |v: &Vec<(u32, u8)>| v.iter().filter(|t| t.0 == id).copied().collect::<Vec<_>>();
                prop_assert_eq!(of(&out), of(&all), "identifier {}", id);
            }
            out.sort_unstable();
            all.sort_unstable();
            prop_assert_eq!(out, all);
        }
    }

    #[test]
    fn a_full_queue_refuses_its_least_urgent_frame() {
        let mut hw = Mailboxes::new(0);
        let mut q: TxQueue<MemoryFrame, 2> = TxQueue::new();
        q.send(&mut hw, frame(0x300, 1)).unwrap();
        q.send(&mut hw, frame(0x100, 2)).unwrap();
        // More urgent than the queue's least urgent: that one is refused, not this one.
        assert!(q.send(&mut hw, frame(0x200, 3)).is_ok());
        // Less urgent than everything: this one.
        assert_eq!(q.send(&mut hw, frame(0x400, 4)), Err(nb::Error::WouldBlock));
        assert_eq!(q.stats().refused, 2);
        hw.capacity = 3;
        while !q.is_empty() {
            q.pump(&mut hw).unwrap();
            hw.send_one();
        }
        hw.send_one();
        assert_eq!(tags(&hw.wire), [(0x100, 2), (0x200, 3)]);
    }

    #[test]
    fn expiring_drops_and_counts_what_waits() {
        let mut hw = Mailboxes::new(1);
        let mut q: TxQueue<MemoryFrame, 8> = TxQueue::new();
        for i in 0..4 {
            q.send(&mut hw, frame(0x10 + i, i as u8)).unwrap();
        }
        assert_eq!(hw.pending.len(), 1);
        assert_eq!(q.len(), 3);
        // Queued in this cycle: they keep the next one to go out in.
        assert_eq!(q.expire(), 0);
        q.send(&mut hw, frame(0x20, 9)).unwrap();
        // The next cycle begins: the three are a cycle old and go; the one sent since stays.
        assert_eq!(q.expire(), 3);
        assert_eq!(tags_of_queue(&q), [(0x20, 9)]);
        assert_eq!(q.expire(), 1);
        assert!(q.is_empty());
        assert_eq!(q.stats().expired, 4);
        assert_eq!(q.stats().high_water, 4);
    }
}
