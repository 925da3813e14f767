//! # footfall-qemu
//!
//! The portable controller (`footfall-firmware`) on a Cortex-M4F: QEMU's `mps2-an386`, with
//! output over semihosting. Two programs:
//!
//! - `footfall-qemu-replay` replays [`SENSOR_LOG`], a sensor log recorded from the simulator
//!   (`host-sim/examples/fixtures/record_sensor_log.rs`), through the policy-only controller
//!   ([`POLICY`]) and through the learning controller (fresh models, 0.8 MB, in this machine's
//!   4 MiB of data RAM), and prints every tick's torques as bits ([`replay::format_line`]).
//!   `tests/tests/qemu_replay.rs` replays the same log on the host and checks that the two
//!   agree bit for bit.
//! - `footfall-qemu-count` runs the same ticks between calls of [`footfall_marker`], so that
//!   `count.sh` can count the instructions of each tick in QEMU's execution log; and a third
//!   time as the board runs them, the policy-only controller behind footfall-hal's bus client
//!   over an in-memory CAN ([`memory_can`]) fed the log's readings as drive and boom frames.
//!
//! With the `an500` feature both are built for QEMU's `mps2-an500` (Cortex-M7, the same memory
//! map: `memory-an500.x`), the learner's map sparse ([`replay::SparseReplayModels`]); the
//! replay then learns over [`replay::LEARNER_TRIALS`] trials and prints the learned state.
//!
//! ```text
//! fixtures/sensor_log.ffsl ─► replay::Log ─► Controller::tick (policy only | learner) ─► torques
//! ../boards/…/default.fflp ─► params::decode ─┘                                          │
//!                                                  semihosting stdout ◄─ format_line ◄───┘
//! ```
#![no_std]

use cortex_m_semihosting::debug;

pub mod memory_can;
#[path = "replay.rs"]
pub mod replay;

/// The sensor log (format in [`replay`]).
pub static SENSOR_LOG: &[u8] = include_bytes!("../fixtures/sensor_log.ffsl");
/// The policy the policy-only case runs: the board's default, the policy `footfall-sim learn`
/// wrote (an FFLP blob, policy only; `firmware/boards/nucleo-f446re/README.md`).
pub static POLICY: &[u8] = include_bytes!("../../boards/nucleo-f446re/policy/default.fflp");

/// Marks a point in the execution log: `count.sh` finds this function's address and counts
/// the instructions between its calls. Not inlined, and with an instruction the optimiser must
/// keep (a `nop` in inline assembly), so that its calls are neither removed nor merged.
#[allow(
    unsafe_code,
    reason = "no_mangle: count.sh looks the symbol up by name"
)]
#[unsafe(no_mangle)]
#[inline(never)]
pub extern "C" fn footfall_marker(id: u32) {
    core::hint::black_box(id);
    cortex_m::asm::nop();
}

/// Ends the program with QEMU's exit status: success or failure.
pub fn exit(success: bool) -> ! {
    debug::exit(if success {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    // Not under a debugger or QEMU: stay here.
    loop {
        cortex_m::asm::wfi();
    }
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo<'_>) -> ! {
    cortex_m_semihosting::hprintln!("panic: {}", info);
    exit(false)
}

/// Stack depth by painting: fill the free stack below the caller with a pattern, run, and find
/// the deepest word overwritten.
pub mod stack {
    const PAINT: u32 = 0x5afe_57ac;
    /// Bytes below the caller's stack pointer painted (the target has MiBs; a tick needs KiBs).
    const DEPTH: usize = 64 * 1024;
    // Left alone just below the stack pointer: paint's own frame.
    const GAP: usize = 256;

    /// Paints the stack below the current stack pointer; returns that stack pointer.
    #[inline(never)]
    pub fn paint() -> usize {
        let sp = cortex_m::register::msp::read() as usize;
        for addr in (sp - DEPTH..sp - GAP).step_by(4) {
            #[allow(unsafe_code, reason = "free stack below sp, word aligned, in data RAM")]
            unsafe {
                core::ptr::write_volatile(addr as *mut u32, PAINT)
            };
        }
        sp
    }

    /// Bytes of stack below `sp` (from [`paint`]) that have been written since.
    #[inline(never)]
    pub fn used(sp: usize) -> usize {
        for addr in (sp - DEPTH..sp - GAP).step_by(4) {
            #[allow(unsafe_code, reason = "the region paint() wrote")]
            if unsafe { core::ptr::read_volatile(addr as *const u32) } != PAINT {
                return sp - addr;
            }
        }
        0
    }
}
