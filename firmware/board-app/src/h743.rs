//! The NUCLEO-H743ZI2's learner, its store and its trials' times: here, so that the host runs
//! the configuration the board runs (tests/tests/board_learns_as_learn.rs).

use footfall_firmware::learner::{SparseMapFields, SparseModels};
use footfall_firmware::store::Layout;

use crate::Timing;

/// Fields the sparse Poincaré map holds: the most any of `learn`'s 20 default seeds trained
/// in 150 trials, with which all 20 learn as the dense map does, bit for bit
/// (docs/measurements.md, "A sparse map"). A full pool stores no new field and counts the
/// updates it skips ([`footfall_firmware::rfwr::PoolUsage`]).
pub const POOL: usize = 3_524;
/// The learner's models with the sparse map.
pub type BoardModels = SparseModels<POOL>;
/// The map's fields in the models.
pub type BoardFields = SparseMapFields<POOL>;
/// Bytes of a sector of flash bank 2.
pub const SECTOR_BYTES: usize = 128 * 1024;
/// Bytes of a flash word, the unit of programming.
pub const WORD_BYTES: usize = 32;
/// Bytes of flash bank 2.
pub const BANK_BYTES: usize = 8 * SECTOR_BYTES;
/// The ring in bank 2: two slots of three sectors each (384 KiB, sectors 0–2 and 3–5;
/// sectors 6 and 7 unused).
pub const LAYOUT: Layout = Layout {
    base: 0,
    slots: 2,
    sectors_per_slot: 3,
};
/// The largest blob the learner saves: every pool field trained.
pub const MAX_BLOB: usize = crate::persist::max_blob(POOL);
const _: () = assert!(
    MAX_BLOB + 32 <= LAYOUT.sectors_per_slot as usize * SECTOR_BYTES,
    "a slot holds the largest blob of the pool (and its header)"
);
/// The trials' times: 2 s of rest, at most 60 s a trial.
pub const TIMING: Timing = Timing::LEARNING;
/// The learning run the board's exploration draws from (`LearnerConfig::with_run_seed`):
/// `learn`'s seed 1, so that the board learns as `footfall-sim learn --seeds 1` does.
pub const RUN_SEED: u64 = 1;
