//! The learner's state in flash bank 2: loaded at power-up, saved between trials.
//!
//! Layout (bank 2, eight sectors of 128 KiB): [`footfall_board::h743::LAYOUT`], a ring of two
//! slots of three sectors each (sectors 0–2 and 3–5; sectors 6 and 7 unused), `FlashStore`'s
//! records. The payload is the learner's blob with the map compact (`Contents::ALL_COMPACT`):
//! at most `h743::MAX_BLOB` bytes for the pool, which a slot holds. Encoding and decoding are
//! `footfall_board::persist` (the host's tests save and load with the same code); this module
//! hands the save to thread mode.
//!
//! The save runs in thread mode (`main`'s loop): erasing three sectors takes seconds, which the
//! tick (TIM2) cannot wait. The tick asks for a save with the trial count and the oscillator's
//! state once a trial has ended and the learner's updates are finished ([`request`]); until the
//! result is back ([`take_result`]) it starts no trial and the learner touches no model, so the
//! save reads the models while nothing writes them (models.rs). The encoder streams the blob
//! into flash word by word: no buffer holds it.

use core::cell::RefCell;
use core::sync::atomic::{AtomicU8, Ordering};

use critical_section::Mutex;
use footfall_board::h743::BoardModels;
use footfall_firmware::oscillator::OscillatorState;
use footfall_firmware::store::{FlashStore, Record, StoreError};

use crate::flash::Bank2;
use crate::models;

const IDLE: u8 = 0;
const REQUESTED: u8 = 1;
const SAVING: u8 = 2;
const DONE: u8 = 3;

static STATE: AtomicU8 = AtomicU8::new(IDLE);
static JOB: Mutex<RefCell<Option<(u32, OscillatorState)>>> = Mutex::new(RefCell::new(None));
static RESULT: Mutex<RefCell<Option<Result<Record, StoreError>>>> = Mutex::new(RefCell::new(None));

/// Whether a save is asked for or under way (the tick starts no trial and loads no blob).
pub fn busy() -> bool {
    STATE.load(Ordering::Acquire) != IDLE
}

/// Asks thread mode to save the learner as it is after `trials` trials; false if a save is
/// under way already.
pub fn request(trials: u32, oscillator: OscillatorState) -> bool {
    if STATE.load(Ordering::Acquire) != IDLE {
        return false;
    }
    critical_section::with(|cs| JOB.borrow(cs).replace(Some((trials, oscillator))));
    STATE.store(REQUESTED, Ordering::Release);
    true
}

/// The finished save's result, once (the state goes back to idle).
pub fn take_result() -> Option<Result<Record, StoreError>> {
    if STATE.load(Ordering::Acquire) != DONE {
        return None;
    }
    let result = critical_section::with(|cs| RESULT.borrow(cs).take());
    STATE.store(IDLE, Ordering::Release);
    result
}

/// Thread mode: runs a requested save, if there is one.
pub fn run(store: &mut FlashStore<Bank2>, fingerprint: u32) {
    if STATE.load(Ordering::Acquire) != REQUESTED {
        return;
    }
    STATE.store(SAVING, Ordering::Release);
    let job = critical_section::with(|cs| JOB.borrow(cs).take());
    let result = match job {
        None => Err(StoreError::BadLayout),
        Some((trials, oscillator)) => {
            #[allow(
                unsafe_code,
                reason = "the models read while the tick leaves them alone"
            )]
            // SAFETY: the state is SAVING: the tick starts no trial and, its learner having no
            // update under way, borrows no model until the state is DONE (module doc).
            let models: &BoardModels = unsafe { models::shared() };
            footfall_board::persist::save(store, models, oscillator, trials, fingerprint)
        }
    };
    critical_section::with(|cs| RESULT.borrow(cs).replace(Some(result)));
    STATE.store(DONE, Ordering::Release);
}
