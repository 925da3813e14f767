//! A board's receive path: CAN receive interrupts stamp every frame with its arrival and put it
//! in a bounded queue; the control tick drains the queues through the bus client.
//!
//! ```text
//!  RX1 interrupt (e-stop, heartbeats, segments) ─► RxProducer ─► urgent queue ─┐
//!  RX0 interrupt (drive and boom feedback)      ─► RxProducer ─► feedback queue ┴► RxDrain ─► BusRobot::poll
//! ```
//!
//! A CAN controller's receive FIFO is small (bxCAN: 3 frames each); a cycle brings 4 drive
//! answers, a boom answer every second cycle and heartbeats, so a FIFO read only in the 1 kHz
//! tick overruns every cycle. An interrupt per frame empties the FIFO within microseconds, and
//! the queues hold several cycles' frames. Nothing is lost silently: a FIFO overrun (the
//! interrupt came too late) and a full queue (the tick stalled) are each counted in [`RxCounts`],
//! which the board reports. The drain takes the urgent queue first, so an e-stop queued behind a
//! burst of feedback is handled before it.
//!
//! Generic over the frame and the stamp: a board stamps with whatever its interrupt can read
//! fastest (the cycle counter) and turns it into the controller's time in the tick.

use core::sync::atomic::{AtomicU32, Ordering};

use heapless::spsc::{Consumer, Producer};

/// What the receive path lost, counted where it happened.
#[derive(Debug, Default)]
pub struct RxCounts {
    fifo_overruns: AtomicU32,
    queue_overflows: AtomicU32,
    received: AtomicU32,
}

/// A snapshot of [`RxCounts`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RxLosses {
    /// Times the CAN controller's receive FIFO overran (a frame arrived with the FIFO full):
    /// the interrupt was held off too long. Each is at least one frame lost.
    pub fifo_overruns: u32,
    /// Frames dropped because their queue was full: the tick stopped draining.
    pub queue_overflows: u32,
    /// Frames queued.
    pub received: u32,
}

impl RxLosses {
    /// Frames known lost (a FIFO overrun counts as one; it may have been more).
    pub fn lost(&self) -> u32 {
        self.fifo_overruns.saturating_add(self.queue_overflows)
    }
}

impl RxCounts {
    /// No losses yet.
    pub const fn new() -> Self {
        RxCounts {
            fifo_overruns: AtomicU32::new(0),
            queue_overflows: AtomicU32::new(0),
            received: AtomicU32::new(0),
        }
    }

    /// The counts now.
    pub fn snapshot(&self) -> RxLosses {
        RxLosses {
            fifo_overruns: self.fifo_overruns.load(Ordering::Relaxed),
            queue_overflows: self.queue_overflows.load(Ordering::Relaxed),
            received: self.received.load(Ordering::Relaxed),
        }
    }

    /// The interrupt found its FIFO overrun.
    pub fn fifo_overrun(&self) {
        self.fifo_overruns.fetch_add(1, Ordering::Relaxed);
    }
}

/// The interrupt's end of one queue.
pub struct RxProducer<'a, F, S> {
    queue: Producer<'a, (F, S)>,
    counts: &'a RxCounts,
}

impl<'a, F, S> RxProducer<'a, F, S> {
    /// The interrupt's end of a queue, counting into `counts`.
    pub fn new(queue: Producer<'a, (F, S)>, counts: &'a RxCounts) -> Self {
        RxProducer { queue, counts }
    }

    /// Queues `frame`, arrived at `stamp`; a full queue drops it and counts it. Returns whether
    /// it was queued.
    pub fn push(&mut self, frame: F, stamp: S) -> bool {
        match self.queue.enqueue((frame, stamp)) {
            Ok(()) => {
                self.counts.received.fetch_add(1, Ordering::Relaxed);
                true
            }
            Err(_) => {
                self.counts.queue_overflows.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// The counts this producer adds to (for the FIFO overruns its interrupt sees).
    pub fn counts(&self) -> &'a RxCounts {
        self.counts
    }
}

/// The tick's end of both queues: the urgent one first.
pub struct RxDrain<'a, F, S> {
    urgent: Consumer<'a, (F, S)>,
    feedback: Consumer<'a, (F, S)>,
    counts: &'a RxCounts,
}

impl<'a, F, S> RxDrain<'a, F, S> {
    /// The tick's end of the urgent (e-stop, heartbeats, segments) and feedback queues.
    pub fn new(
        urgent: Consumer<'a, (F, S)>,
        feedback: Consumer<'a, (F, S)>,
        counts: &'a RxCounts,
    ) -> Self {
        RxDrain {
            urgent,
            feedback,
            counts,
        }
    }

    /// The next frame with its stamp: every urgent frame before any feedback.
    pub fn pop(&mut self) -> Option<(F, S)> {
        self.urgent.dequeue().or_else(|| self.feedback.dequeue())
    }

    /// What the receive path has lost so far.
    pub fn losses(&self) -> RxLosses {
        self.counts.snapshot()
    }
}

/// The arrival of a frame stamped `stamp` on a wrapping counter of `ticks_per_us`, on the clock of
/// the tick that read the counter as `tick_counter` at `tick_now_us`: µs. A stamp after the
/// tick's reading (the frame came in between the reading and the poll: the wrapped difference is
/// over half the counter's range) counts as the tick's time.
pub fn arrival_us(tick_now_us: u64, tick_counter: u32, stamp: u32, ticks_per_us: u32) -> u64 {
    let behind = tick_counter.wrapping_sub(stamp);
    if behind > u32::MAX / 2 {
        return tick_now_us;
    }
    tick_now_us.saturating_sub(u64::from(behind / ticks_per_us.max(1)))
}

/// The tick's clock on a board: µs since boot from a 32-bit cycle counter (the DWT's, which
/// wraps every 25.6 s at 168 MHz, 8.9 s at 480 MHz) extended to 64 bits, at `CYCLES_PER_US`
/// counts a µs (the core clock in MHz; a constant, so that the tick divides by a constant, not
/// through a library call). Read at least once between two wraps (every millisecond, by the
/// tick), so at most one wrap lies between reads.
#[derive(Debug, Clone, Copy, Default)]
pub struct CycleClock<const CYCLES_PER_US: u32> {
    last: u32,
    high: u64,
}

impl<const CYCLES_PER_US: u32> CycleClock<CYCLES_PER_US> {
    /// A clock at 0 when the counter is.
    pub const fn new() -> Self {
        CycleClock { last: 0, high: 0 }
    }

    /// The time at counter value `cycles`, read now.
    pub fn at(&mut self, cycles: u32) -> crate::types::Instant {
        if cycles < self.last {
            self.high += 1 << 32;
        }
        self.last = cycles;
        crate::types::Instant::from_ticks(
            (self.high | u64::from(cycles)) / u64::from(CYCLES_PER_US),
        )
    }
}

#[cfg(test)]
mod tests {
    extern crate std;

    use heapless::spsc::Queue;

    use super::*;

    #[test]
    fn the_cycle_clock_counts_through_the_counters_wraps() {
        // A 64-bit count of cycles read in steps of up to one wrap, against its truncation:
        // the clock's µs are the whole count's, over five wraps.
        let mut clock = CycleClock::<480>::new();
        let (mut cycles, mut step) = (0u64, 1u64);
        while cycles < 5 << 32 {
            let now = clock.at(cycles as u32);
            assert_eq!(now.as_ticks(), cycles / 480, "at {cycles} cycles");
            step = step
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407)
                >> 33;
            cycles += 1 + step % (u64::from(u32::MAX) - 1);
        }
    }

    #[test]
    fn urgent_frames_come_first_and_a_full_queue_counts_what_it_drops() {
        let counts = RxCounts::new();
        let mut urgent: Queue<(u32, u32), 4> = Queue::new();
        let mut feedback: Queue<(u32, u32), 4> = Queue::new();
        let (up, uc) = urgent.split();
        let (fp, fc) = feedback.split();
        let (mut up, mut fp) = (RxProducer::new(up, &counts), RxProducer::new(fp, &counts));
        let mut drain = RxDrain::new(uc, fc, &counts);
        // Capacity N − 1 = 3: the fourth and fifth feedback frames are dropped and counted.
        for i in 0..5 {
            assert_eq!(fp.push(100 + i, i), i < 3);
        }
        assert!(up.push(0, 7), "the e-stop, after the burst");
        fp.counts().fifo_overrun();
        let order: std::vec::Vec<u32> =
            core::iter::from_fn(|| drain.pop().map(|(f, _)| f)).collect();
        assert_eq!(order, [0, 100, 101, 102]);
        let losses = drain.losses();
        assert_eq!(
            losses,
            RxLosses {
                fifo_overruns: 1,
                queue_overflows: 2,
                received: 4
            }
        );
        assert_eq!(losses.lost(), 3);
    }

    #[test]
    fn frames_pushed_from_another_thread_all_arrive_once_in_order_or_are_counted() {
        // Conservation under concurrency: every frame the producer offered is either drained,
        // in the order offered, or counted as an overflow.
        static COUNTS: RxCounts = RxCounts::new();
        let mut urgent: Queue<(u32, u32), 8> = Queue::new();
        let mut feedback: Queue<(u32, u32), 8> = Queue::new();
        let (_up, uc) = urgent.split();
        let (fp, fc) = feedback.split();
        let offered = 200_000u32;
        let mut drained = std::vec::Vec::new();
        std::thread::scope(|scope| {
            let mut producer = RxProducer::new(fp, &COUNTS);
            scope.spawn(move || {
                for i in 0..offered {
                    producer.push(i, i);
                }
            });
            let mut drain = RxDrain::new(uc, fc, &COUNTS);
            loop {
                while let Some((f, s)) = drain.pop() {
                    assert_eq!(f, s);
                    drained.push(f);
                }
                let l = drain.losses();
                if l.received + l.queue_overflows == offered {
                    while let Some((f, _)) = drain.pop() {
                        drained.push(f);
                    }
                    break;
                }
                std::thread::yield_now();
            }
        });
        let losses = COUNTS.snapshot();
        assert_eq!(drained.len() as u32, losses.received);
        assert_eq!(losses.received + losses.queue_overflows, offered);
        assert!(
            drained.windows(2).all(|w| w[0] < w[1]),
            "in order, none twice"
        );
    }

    #[test]
    fn a_counter_stamp_becomes_the_tick_clock_s_microseconds_across_a_wrap() {
        // 168 cycles a µs (the F446 at 168 MHz); the counter wraps every 25.6 s.
        let per_us = 168;
        assert_eq!(arrival_us(50_000, 168_000, 0, per_us), 49_000);
        // Across the wrap: stamped 1,000 µs before the counter went round to 84.
        let stamp = 84u32.wrapping_sub(168_000);
        assert_eq!(arrival_us(50_000, 84, stamp, per_us), 49_000);
        // In the same µs, and after the tick's reading (between the reading and the poll).
        assert_eq!(arrival_us(50_000, 1_000, 900, per_us), 50_000);
        assert_eq!(arrival_us(50_000, 1_000, 1_100, per_us), 50_000);
        // Older than the clock: its start.
        assert_eq!(arrival_us(10, 2_000_000, 0, per_us), 0);
    }
}
