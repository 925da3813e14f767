//! The learner's models in the AXI SRAM, and the handle through which the learner and the
//! save between trials (persist.rs) reach them.

use core::borrow::{Borrow, BorrowMut};
use core::ptr::addr_of_mut;

use footfall_board::h743::BoardModels;

use super::MODELS;

/// The models, reached through a pointer to their static. The learner (in the tick) borrows
/// them only while it updates or decides: during a trial, and at its end to finish the updates.
/// The save between trials reads them from thread mode while the tick holds no trial
/// (persist.rs: the tick starts none, and a learner with no updates under way touches no
/// model, until the save is over), so a shared reference never meets a mutable one.
pub struct ModelsHandle(*mut BoardModels);

// SAFETY (for Send): the handle moves once, from main into the TIM2 handler's state.
#[allow(unsafe_code, reason = "a pointer to a static, handed to one interrupt")]
unsafe impl Send for ModelsHandle {}

impl Borrow<BoardModels> for ModelsHandle {
    fn borrow(&self) -> &BoardModels {
        #[allow(unsafe_code, reason = "the models' static, zeroed in `take`")]
        // SAFETY: the pointer is to MODELS, initialised (zeroed) by `take` before the handle
        // exists; only shared references are made while the save reads (type doc).
        unsafe {
            &*self.0
        }
    }
}

impl BorrowMut<BoardModels> for ModelsHandle {
    fn borrow_mut(&mut self) -> &mut BoardModels {
        #[allow(unsafe_code, reason = "the models' static, zeroed in `take`")]
        // SAFETY: as `borrow`; a mutable reference is made only while no save runs (type
        // doc), and lives no longer than the learner's call.
        unsafe {
            &mut *self.0
        }
    }
}

/// Zeroes the models' static (a NOLOAD section that nothing initialised) and returns the one
/// handle to it. Called once, in main.
pub fn take() -> ModelsHandle {
    #[allow(unsafe_code, reason = "the models' NOLOAD static, zeroed once")]
    // SAFETY: called once, before any reference to MODELS exists; all-zero bytes are a valid
    // `Models` (its doc: `Zeroable`).
    unsafe {
        let p = addr_of_mut!(MODELS);
        p.cast::<u8>()
            .write_bytes(0, core::mem::size_of::<BoardModels>());
        ModelsHandle(p.cast::<BoardModels>())
    }
}

/// The models for reading, in thread mode while no trial runs (persist.rs).
///
/// # Safety
/// The tick must not borrow the models mutably while the reference lives.
#[allow(unsafe_code, reason = "a shared reference to the models' static")]
pub unsafe fn shared() -> &'static BoardModels {
    // SAFETY: MODELS was zeroed by `take` (the caller runs after main's start-up); the caller
    // keeps the tick from borrowing them mutably meanwhile.
    unsafe { &*addr_of_mut!(MODELS).cast::<BoardModels>() }
}
