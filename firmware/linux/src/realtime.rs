//! What the operating system gives a real-time loop: the monotonic clock, sleeping until an
//! absolute deadline, the SCHED_FIFO policy and locked memory.
//!
//! Sleeping until `t0 + k · period` with `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` keeps
//! the loop's rate exact however long each tick takes: a relative sleep would add every tick's
//! compute time and every wake-up delay to the period. SCHED_FIFO puts the loop above every
//! normal process; `mlockall` keeps page faults (a page swapped out, a stack page touched for the
//! first time) out of the loop. Both need privileges (root, or `CAP_SYS_NICE` and a raised
//! `RLIMIT_MEMLOCK`); they are options, and a refusal is reported, not ignored.

// A no_std crate: this std module names its prelude and macros itself.
#[allow(unused_imports)]
use std::io;

use nix::sys::mman::{MlockAllFlags, mlockall};
use nix::sys::time::TimeSpec;
use nix::time::{ClockId, ClockNanosleepFlags, clock_gettime, clock_nanosleep};

/// The monotonic clock, µs since an arbitrary origin (boot).
pub fn monotonic_us() -> io::Result<u64> {
    let t = clock_gettime(ClockId::CLOCK_MONOTONIC).map_err(io::Error::from)?;
    Ok(t.tv_sec() as u64 * 1_000_000 + t.tv_nsec() as u64 / 1_000)
}

/// Sleeps until the monotonic clock reads `deadline_us`; at once if it has passed. An
/// interruption by a signal resumes the same absolute sleep unless `interrupted()` says stop.
pub fn sleep_until_us(deadline_us: u64, mut interrupted: impl FnMut() -> bool) -> io::Result<()> {
    let request = TimeSpec::new(
        (deadline_us / 1_000_000) as _,
        ((deadline_us % 1_000_000) * 1_000) as _,
    );
    loop {
        match clock_nanosleep(
            ClockId::CLOCK_MONOTONIC,
            ClockNanosleepFlags::TIMER_ABSTIME,
            &request,
        ) {
            Ok(_) => return Ok(()),
            Err(nix::errno::Errno::EINTR) if !interrupted() => continue,
            Err(nix::errno::Errno::EINTR) => return Ok(()),
            Err(e) => return Err(e.into()),
        }
    }
}

/// Puts the calling thread under SCHED_FIFO at `priority` (1..=99).
pub fn set_fifo_priority(priority: i32) -> io::Result<()> {
    if !(1..=99).contains(&priority) {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("SCHED_FIFO priority {priority}: must be 1..=99"),
        ));
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // nix and rustix have no wrapper for sched_setscheduler(2); libc's binding is the call.
    #[allow(unsafe_code)]
    // SAFETY: `param` is a valid, initialised sched_param that outlives the call; pid 0 is the
    // calling thread; the call reads nothing else.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Locks every present and future page of the process in memory.
pub fn lock_memory() -> io::Result<()> {
    mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE).map_err(io::Error::from)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_absolute_sleep_wakes_at_or_after_its_deadline() {
        let start = monotonic_us().unwrap();
        let deadline = start + 2_000;
        sleep_until_us(deadline, || false).unwrap();
        assert!(monotonic_us().unwrap() >= deadline);
        // A deadline in the past returns at once (well under a second here).
        sleep_until_us(start, || false).unwrap();
    }

    #[test]
    fn an_impossible_priority_is_refused_before_the_system_call() {
        let e = set_fifo_priority(0).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidInput);
    }
}
