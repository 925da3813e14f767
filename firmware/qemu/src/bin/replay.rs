//! Replays the fixture through the policy-only and the learning controller; prints
//! `case policy`, one line per tick, `case learner`, one line per tick, `end`.
#![no_std]
#![no_main]

use core::ptr::addr_of_mut;

use cortex_m_rt::entry;
use cortex_m_semihosting::hio;
use footfall_firmware::learner::Models;
use footfall_qemu::replay::{self, LINE_MAX, Log};
use footfall_qemu::{POLICY, SENSOR_LOG, exit};

// All zeros is a valid, never-configured `Models` (its doc); 0.8 MB, zeroed with .bss.
#[allow(unsafe_code, reason = "a zeroed static too large for the stack")]
static mut MODELS: Models = unsafe { core::mem::zeroed() };

#[entry]
fn main() -> ! {
    #[allow(unsafe_code, reason = "the only reference to MODELS, taken once")]
    let models: &'static mut Models = unsafe { &mut *addr_of_mut!(MODELS) };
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

    let _ = out.write_all(b"case learner\n");
    let Ok(mut controller) = replay::learner_controller(&mut *models) else {
        exit(false)
    };
    replay::replay(&log, &mut controller, |i, o| {
        let n = replay::format_line(i, o, &mut line);
        let _ = out.write_all(&line[..n]);
    });
    let _ = out.write_all(b"end\n");
    exit(true)
}
