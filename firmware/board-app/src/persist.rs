//! The learner's state in a [`FlashStore`]: saved between trials, the newest sound record
//! loaded at power-up.
//!
//! The payload is the learner's blob with the map compact ([`Contents::ALL_COMPACT`]),
//! streamed into flash as it is encoded (no buffer holds it). Loading decodes the record where
//! it lies: the flash is read memory-mapped ([`MappedFlash`]), so no buffer holds it either.

use embedded_storage::nor_flash::NorFlash;
use footfall_firmware::learner::Models;
use footfall_firmware::oscillator::OscillatorState;
use footfall_firmware::params::{self, Contents, Snapshot};
use footfall_firmware::rfwr::FieldStorage;
use footfall_firmware::store::{FlashStore, Record, StoreError};

use crate::log::{debug2, error, info, warning};

/// The most slots a store's ring may have for [`load`] to look at every one.
pub const MAX_SLOTS: usize = 8;

/// A flash whose bytes the core reads where they lie (memory-mapped).
pub trait MappedFlash {
    /// The flash's bytes, from offset 0.
    fn mapped(&self) -> &[u8];
}

/// The largest blob [`save`] writes for a map of `fields` fields (every one trained).
pub const fn max_blob(fields: usize) -> usize {
    params::max_encoded_len_fields(Contents::ALL_COMPACT, fields)
}

/// Saves `models`, the oscillator's state and the trial count as the store's newest record,
/// with the configuration's `fingerprint`.
pub fn save<F: NorFlash, S: FieldStorage<4, 2>>(
    store: &mut FlashStore<F>,
    models: &Models<S>,
    oscillator: OscillatorState,
    trials: u32,
    fingerprint: u32,
) -> Result<Record, StoreError> {
    let snapshot = Snapshot {
        models,
        contents: Contents::ALL_COMPACT,
        oscillator,
        trials,
        fingerprint,
    };
    store.save_with(|w| params::encode_into(&snapshot, |b| w.write(b)).map(|_| ()))
}

/// At power-up: the newest record whose blob passes every check (fingerprint, CRC, values,
/// the map's size) into `models`, read where it lies in flash; returns its trial count.
/// `None`: no record loads, and `models` are as they were.
pub fn load<F: NorFlash + MappedFlash, S: FieldStorage<4, 2>>(
    store: &mut FlashStore<F>,
    fingerprint: u32,
    models: &mut Models<S>,
) -> Option<u32> {
    let mut records = [None; MAX_SLOTS];
    let slots = (store.layout().slots as usize).min(MAX_SLOTS);
    let n = match store.sound_records(&mut records[..slots]) {
        Ok(n) => n,
        Err(e) => {
            error!("flash unreadable ({}): a fresh learner", debug2(&e));
            return None;
        }
    };
    for record in records[..n].iter().flatten() {
        let at = store.payload_offset(record) as usize;
        let Some(blob) = store.flash().mapped().get(at..at + record.len) else {
            continue;
        };
        match params::decode_models(blob, fingerprint, models) {
            Ok(loaded) => {
                info!(
                    "learner loaded from flash: record {}, {} trials, {} map fields",
                    record.sequence,
                    loaded.trials,
                    models.map.trained_count()
                );
                return Some(loaded.trials);
            }
            Err(e) => warning!(
                "record {} in flash refused ({})",
                record.sequence,
                debug2(&e)
            ),
        }
    }
    info!("no learner state in flash loads: a fresh learner");
    None
}
