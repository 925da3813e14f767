//! [`serve`]: a node run until a stop flag is set, in lockstep or on a 1 ms clock.

use super::*;

/// What [`serve`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ServeReport {
    /// The nodes' counters at the end.
    pub stats: NodeStats,
    /// Real-time pacing: periods whose deadline had passed by more than a period when the loop
    /// woke (the simulation fell behind the wall clock).
    pub overruns: u64,
}

/// Runs `node` until `stop` is set (a signal handler's flag) or, if given, `max_periods` control
/// periods have gone by.
///
/// - [`Pacing::Lockstep`]: answers COMMANDs as they arrive, one period each; sleeps `idle` when
///   the bus is quiet, so a waiting node does not spin. On `stop` it answers what has already
///   arrived, then returns.
/// - [`Pacing::Realtime`]: one period per tick of a 1 ms clock on absolute deadlines
///   (`start + k · period`, so sleep errors do not add up); COMMANDs that arrived in between set
///   the torques. A tick woken more than a period late is an overrun; the periods it missed are
///   simulated at once, so simulated time keeps to wall time.
pub fn serve<C: footfall_hal::bus::StampedReceive>(
    node: &mut CanNode<C>,
    stop: &std::sync::atomic::AtomicBool,
    max_periods: Option<u64>,
    idle: std::time::Duration,
) -> Result<ServeReport, NodeError<C::Error>> {
    use std::sync::atomic::Ordering;
    use std::time::{Duration, Instant};

    let mut report = ServeReport::default();
    let done = |node: &CanNode<C>| max_periods.is_some_and(|n| node.stats().periods >= n);
    match node.pacing() {
        Pacing::Lockstep => {
            while !stop.load(Ordering::Relaxed) && !done(node) {
                if node.poll()? == 0 {
                    std::thread::sleep(idle);
                }
            }
            // Asked to stop: first answer what has already arrived (the controller's last
            // torque-off, say), so that no COMMAND received before the stop goes unanswered.
            while node.poll()? > 0 {}
        }
        Pacing::Realtime => {
            let period = Duration::from_micros(node.control_period_us());
            let start = Instant::now();
            let mut k: u32 = 0;
            while !stop.load(Ordering::Relaxed) && !done(node) {
                k = k.saturating_add(1);
                let deadline = start + period * k;
                let now = Instant::now();
                if let Some(wait) = deadline.checked_duration_since(now) {
                    std::thread::sleep(wait);
                } else if now - deadline > period {
                    report.overruns += 1;
                }
                node.poll()?;
                node.advance()?;
            }
        }
    }
    report.stats = *node.stats();
    Ok(report)
}
