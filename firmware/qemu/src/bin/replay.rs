//! Replays the fixture through the policy-only and the learning controller; prints
//! `case policy`, one line per tick, `case learner`, one line per tick, `end`.
//!
//! With the `an500` feature (the Cortex-M7 build, QEMU `mps2-an500`) the learner keeps its map
//! in a pool of `replay::MAP_POOL` fields (`replay::SparseReplayModels`) and learns over
//! `replay::LEARNER_TRIALS` trials, the log replayed in each: `case learner trial <n>` before
//! each trial's lines, and the learned state (`replay::write_state`) before `end`.
#![no_std]
#![no_main]

use core::ptr::addr_of_mut;

use cortex_m_rt::entry;
use cortex_m_semihosting::hio;
use footfall_qemu::replay::{self, LINE_MAX, Log};
use footfall_qemu::{POLICY, SENSOR_LOG, exit};

#[cfg(not(feature = "an500"))]
type ReplayModels = footfall_firmware::learner::Models;
#[cfg(feature = "an500")]
type ReplayModels = replay::SparseReplayModels;

// All zeros is a valid, never-configured `Models` (its doc); 0.8 MB dense, 0.4 MB sparse,
// zeroed with .bss.
#[allow(unsafe_code, reason = "a zeroed static too large for the stack")]
static mut MODELS: ReplayModels = unsafe { core::mem::zeroed() };

#[entry]
fn main() -> ! {
    #[allow(unsafe_code, reason = "the only reference to MODELS, taken once")]
    let models: &'static mut ReplayModels = unsafe { &mut *addr_of_mut!(MODELS) };
    let Ok(mut out) = hio::hstdout() else {
        exit(false)
    };
    let Ok(log) = Log::parse(SENSOR_LOG) else {
        let _ = out.write_all(b"bad sensor log\n");
        exit(false)
    };
    let mut line = [0u8; LINE_MAX];

    let _ = out.write_all(b"case policy\n");
    if replay::load_policy(POLICY, &mut models.policy).is_err() {
        let _ = out.write_all(b"bad policy blob\n");
        exit(false)
    }
    replay::replay(
        &log,
        &mut replay::policy_controller(&models.policy),
        |i, o| {
            let n = replay::format_line(i, o, &mut line);
            let _ = out.write_all(&line[..n]);
        },
    );

    let Ok(mut controller) = replay::learner_controller(&mut *models) else {
        exit(false)
    };
    #[cfg(not(feature = "an500"))]
    {
        let _ = out.write_all(b"case learner\n");
        replay::replay(&log, &mut controller, |i, o| {
            let n = replay::format_line(i, o, &mut line);
            let _ = out.write_all(&line[..n]);
        });
    }
    #[cfg(feature = "an500")]
    {
        use core::fmt::Write;
        for trial in 1..=replay::LEARNER_TRIALS {
            let _ = writeln!(out, "case learner trial {trial}");
            replay::replay(&log, &mut controller, |i, o| {
                let n = replay::format_line(i, o, &mut line);
                let _ = out.write_all(&line[..n]);
            });
        }
        let _ = replay::write_state(&mut out, controller.placement().models());
    }
    let _ = out.write_all(b"end\n");
    exit(true)
}
