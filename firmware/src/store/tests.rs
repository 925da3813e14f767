//! The store on a host model of NOR flash: power cuts at every operation of a save, wear,
//! random corruption.
use super::*;
use crate::learner::{FootPlacement, Learner, LearnerConfig, Models, Policy, TrialEnd, state};
use crate::oscillator::OscillatorState;
use crate::params::{Contents, Snapshot};
use embedded_storage::nor_flash::{ErrorType, ReadNorFlash};
use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::boxed::Box;
use std::vec;
use std::vec::Vec;

/// Why the model refused an operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SimError {
    NotAligned,
    OutOfBounds,
    // The power went before this operation.
    PowerCut,
}

impl NorFlashError for SimError {
    fn kind(&self) -> NorFlashErrorKind {
        match self {
            Self::NotAligned => NorFlashErrorKind::NotAligned,
            Self::OutOfBounds => NorFlashErrorKind::OutOfBounds,
            Self::PowerCut => NorFlashErrorKind::Other,
        }
    }
}

/// NOR flash of `SECTORS` sectors of `ERASE` bytes, programmed in words of `WRITE` bytes:
/// erasing sets 0xFF, programming ANDs (clears bits only), a word is programmed at most once
/// between erases. Each sector erase and each word programmed is one operation; with a budget
/// of n, the (n+1)-th is cut: an erase leaves its sector in random bytes, a program leaves its
/// word half-programmed, and every operation after fails.
#[derive(Clone)]
struct SimFlash<const WRITE: usize, const ERASE: usize> {
    data: Vec<u8>,
    programmed: Vec<bool>,
    erases: Vec<u32>,
    budget: Option<usize>,
    ops: usize,
    rng: u64,
}

impl<const WRITE: usize, const ERASE: usize> SimFlash<WRITE, ERASE> {
    fn new(sectors: usize) -> Self {
        SimFlash {
            data: vec![0xFF; sectors * ERASE],
            programmed: vec![false; sectors * ERASE / WRITE],
            erases: vec![0; sectors],
            budget: None,
            ops: 0,
            rng: 0x9E37_79B9_7F4A_7C15,
        }
    }

    fn noise(&mut self) -> u8 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        self.rng as u8
    }

    // Counts an operation; false: the power is gone.
    fn operate(&mut self) -> bool {
        if self.budget.is_some_and(|b| self.ops >= b) {
            self.ops += 1;
            return false;
        }
        self.ops += 1;
        true
    }
}

impl<const WRITE: usize, const ERASE: usize> ErrorType for SimFlash<WRITE, ERASE> {
    type Error = SimError;
}

impl<const WRITE: usize, const ERASE: usize> ReadNorFlash for SimFlash<WRITE, ERASE> {
    const READ_SIZE: usize = 1;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), SimError> {
        let at = offset as usize;
        let src = self
            .data
            .get(at..at + bytes.len())
            .ok_or(SimError::OutOfBounds)?;
        bytes.copy_from_slice(src);
        Ok(())
    }

    fn capacity(&self) -> usize {
        self.data.len()
    }
}

impl<const WRITE: usize, const ERASE: usize> NorFlash for SimFlash<WRITE, ERASE> {
    const WRITE_SIZE: usize = WRITE;
    const ERASE_SIZE: usize = ERASE;

    fn erase(&mut self, from: u32, to: u32) -> Result<(), SimError> {
        let (from, to) = (from as usize, to as usize);
        if from % ERASE != 0 || to % ERASE != 0 || from > to {
            return Err(SimError::NotAligned);
        }
        if to > self.data.len() {
            return Err(SimError::OutOfBounds);
        }
        for sector in from / ERASE..to / ERASE {
            let bytes = sector * ERASE..(sector + 1) * ERASE;
            if !self.operate() {
                if self.ops == self.budget.unwrap_or(0) + 1 {
                    for i in bytes {
                        self.data[i] = self.noise();
                    }
                }
                return Err(SimError::PowerCut);
            }
            self.data[bytes].fill(0xFF);
            self.programmed[sector * ERASE / WRITE..(sector + 1) * ERASE / WRITE].fill(false);
            self.erases[sector] += 1;
        }
        Ok(())
    }

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), SimError> {
        let at = offset as usize;
        if !at.is_multiple_of(WRITE) || !bytes.len().is_multiple_of(WRITE) {
            return Err(SimError::NotAligned);
        }
        if at + bytes.len() > self.data.len() {
            return Err(SimError::OutOfBounds);
        }
        for (w, word) in bytes.chunks(WRITE).enumerate() {
            let start = at + w * WRITE;
            assert!(
                !self.programmed[start / WRITE],
                "word at {start} programmed twice without an erase"
            );
            if !self.operate() {
                if self.ops == self.budget.unwrap_or(0) + 1 {
                    // Half the word programmed.
                    for (i, b) in word.iter().enumerate().take(WRITE / 2 + 1) {
                        self.data[start + i] &= b;
                    }
                }
                return Err(SimError::PowerCut);
            }
            for (i, b) in word.iter().enumerate() {
                self.data[start + i] &= b;
            }
            self.programmed[start / WRITE] = true;
        }
        Ok(())
    }
}

const LAYOUT: Layout = Layout {
    base: 1024,
    slots: 3,
    sectors_per_slot: 2,
};

type Flash = SimFlash<8, 1024>;

fn payload(seed: u64, len: usize) -> Vec<u8> {
    let mut r = Xoshiro256PlusPlus::seed_from_u64(seed);
    (0..len).map(|_| r.next_u32() as u8).collect()
}

fn load(flash: &Flash) -> Option<Vec<u8>> {
    let mut store = FlashStore::new(flash.clone(), LAYOUT).unwrap();
    let mut buf = vec![0u8; 4096];
    store.load(&mut buf).unwrap().map(<[u8]>::to_vec)
}

#[test]
fn saved_payloads_load_back_newest_first() {
    let mut store = FlashStore::new(Flash::new(8), LAYOUT).unwrap();
    let mut buf = vec![0u8; 4096];
    assert_eq!(store.load(&mut buf).unwrap(), None);
    assert_eq!(store.capacity(), 2 * 1024 - 24);
    for n in 1..=7u32 {
        // Lengths that end mid-word and on a word.
        let p = payload(u64::from(n), 300 + 37 * n as usize);
        let record = store.save(&p).unwrap();
        assert_eq!(record.sequence, n);
        assert_eq!(record.slot, (n - 1) % 3);
        assert_eq!(store.load(&mut buf).unwrap(), Some(&p[..]));
    }
    let too_big = vec![0u8; store.capacity() + 1];
    assert!(matches!(
        store.save(&too_big),
        Err(StoreError::TooLarge { .. })
    ));
    let mut small = [0u8; 10];
    assert!(matches!(
        store.load(&mut small),
        Err(StoreError::BufferTooSmall { .. })
    ));
    // Layouts that do not fit are refused.
    for bad in [
        Layout { slots: 1, ..LAYOUT },
        Layout {
            sectors_per_slot: 0,
            ..LAYOUT
        },
        Layout {
            base: 100,
            ..LAYOUT
        },
        Layout { slots: 4, ..LAYOUT },
    ] {
        assert!(matches!(
            FlashStore::new(Flash::new(8), bad),
            Err(StoreError::BadLayout)
        ));
    }
}

// Saves `next` over a flash holding `before` (`None`: empty), cut after each of its n
// operations in turn, for every n until a save completes; after each cut a reboot must load
// `before` or `next`, and `before` whenever the header was not programmed in full.
fn cut_at_every_operation(flash: &Flash, before: Option<&[u8]>, next: &[u8]) -> usize {
    for n in 0.. {
        let mut cut = flash.clone();
        cut.budget = Some(cut.ops + n);
        let mut store = FlashStore::new(cut, LAYOUT).unwrap();
        let result = store.save(next);
        let mut cut = store.into_inner();
        cut.budget = None;
        let loaded = load(&cut);
        if result.is_ok() {
            assert_eq!(loaded.as_deref(), Some(next), "a complete save, n = {n}");
            return n;
        }
        assert!(
            loaded.as_deref() == before || loaded.as_deref() == Some(next),
            "cut after {n} operations: loaded {:?} bytes",
            loaded.map(|l| l.len())
        );
        // Only the header's last word completes a save.
        if loaded.as_deref() == Some(next) {
            assert_ne!(loaded.as_deref(), before);
        }
        // A save after the cut goes on from what loads.
        let mut store = FlashStore::new(cut, LAYOUT).unwrap();
        let again = payload(999, 123);
        store.save(&again).unwrap();
        assert_eq!(load(&store.into_inner()).as_deref(), Some(&again[..]));
    }
    unreachable!()
}

#[test]
fn a_power_cut_at_any_step_of_a_save_loses_that_save_only() {
    let mut flash = Flash::new(8);
    let mut before: Option<Vec<u8>> = None;
    // From an empty flash, then with the ring at every position and beyond a wrap.
    for n in 0..7u64 {
        let next = payload(100 + n, 500 + 13 * n as usize);
        let ops = cut_at_every_operation(&flash, before.as_deref(), &next);
        // Two sectors erased, the payload's words, the header's three words.
        assert_eq!(ops, 2 + next.len().div_ceil(8) + 3);
        let mut store = FlashStore::new(flash, LAYOUT).unwrap();
        store.save(&next).unwrap();
        flash = store.into_inner();
        before = Some(next);
    }
}

#[test]
fn the_ring_wears_every_sector_evenly() {
    let mut store = FlashStore::new(Flash::new(8), LAYOUT).unwrap();
    let saves = 1000u32;
    for n in 0..saves {
        store.save(&payload(u64::from(n), 200)).unwrap();
    }
    let flash = store.into_inner();
    // Sector 0 is outside the region; the region's six sectors share the erases.
    assert_eq!(flash.erases[0], 0);
    assert_eq!(flash.erases[7], 0);
    let region = &flash.erases[1..7];
    assert_eq!(region.iter().sum::<u32>(), 2 * saves);
    // Each save erases one slot's two sectors, slot after slot: the counts differ by at most
    // one, ⌈saves / slots⌉ at most.
    let (lo, hi) = (region.iter().min().unwrap(), region.iter().max().unwrap());
    assert!(hi - lo <= 1, "{region:?}");
    assert_eq!(*hi, saves.div_ceil(LAYOUT.slots));
}

#[test]
fn corrupt_flash_never_panics_and_never_loads_what_was_not_saved() {
    let mut r = Xoshiro256PlusPlus::seed_from_u64(5);
    let saved: Vec<Vec<u8>> = (0..5).map(|n| payload(200 + n, 700)).collect();
    let mut clean = FlashStore::new(Flash::new(8), LAYOUT).unwrap();
    for p in &saved {
        clean.save(p).unwrap();
    }
    let clean = clean.into_inner();
    for case in 0..400 {
        let mut flash = clean.clone();
        // Flip bytes anywhere in the region: a few, or many (a rotten sector).
        let flips = if case % 4 == 0 { 500 } else { 1 + case % 5 };
        for _ in 0..flips {
            let at = 1024 + (r.next_u32() as usize) % (6 * 1024);
            flash.data[at] ^= 1 << (r.next_u32() % 8);
        }
        if case % 7 == 0 {
            // A header's length field set beyond the slot.
            flash.data[1024 + 8..1024 + 12].copy_from_slice(&u32::MAX.to_le_bytes());
        }
        match load(&flash) {
            Some(p) => assert!(saved.contains(&p), "case {case}: loaded bytes never saved"),
            // Only when every one of the three slots was hit.
            None => assert!(
                flips + usize::from(case % 7 == 0) >= 3,
                "case {case}: nothing loaded after {flips} flips"
            ),
        }
        // A save over any damage works and loads.
        let mut store = FlashStore::new(flash, LAYOUT).unwrap();
        let next = payload(7, 321);
        store.save(&next).unwrap();
        assert_eq!(load(&store.into_inner()), Some(next));
    }
}

// A learner that has learned a few trials, as a board saves it between trials.
fn learned() -> Learner<Box<Models>> {
    let mut l = Learner::new(
        LearnerConfig::default(),
        Models::new_boxed(&LearnerConfig::default()).unwrap(),
    )
    .unwrap();
    for trial in 0..5 {
        l.start_trial();
        for i in 0..6 {
            let x = state(0.01 * (i % 4) as f32 - 0.02, -0.3 - 0.02 * trial as f32);
            l.section(x, (i > 0).then_some(0.1));
        }
        l.end_trial(TrialEnd::Fell { reward: -1.0 });
    }
    l
}

fn blob(models: &Models, contents: Contents, trials: u32) -> Vec<u8> {
    let mut out = vec![0u8; params::max_encoded_len(contents)];
    let len = params::encode(
        &Snapshot {
            models,
            contents,
            oscillator: OscillatorState {
                phase_rad: 0.5,
                omega_hat_rad_s: 6.0,
                phi_bar_rad: [0.1, 3.2],
            },
            trials,
            fingerprint: 0xF00D,
        },
        &mut out,
    )
    .unwrap();
    out.truncate(len);
    out
}

#[test]
fn the_learners_state_goes_through_flash_with_the_blobs_checks() {
    let l = learned();
    let whole = blob(l.models(), Contents::ALL, 5);
    // The whole state (every model) in slots of 1 MiB, on flash of 128 KiB sectors.
    type Big = SimFlash<32, { 128 * 1024 }>;
    let layout = Layout {
        base: 0,
        slots: 2,
        sectors_per_slot: 8,
    };
    let mut store = FlashStore::new(Big::new(16), layout).unwrap();
    store.save(&whole).unwrap();
    let mut buf = vec![0u8; whole.len()];
    let mut models = Models::new_boxed(&LearnerConfig::default()).unwrap();
    let (record, loaded) = store
        .load_blob(&mut buf, 0xF00D, Target::Models(&mut models))
        .unwrap()
        .unwrap();
    assert_eq!((record.sequence, loaded.trials), (1, 5));
    assert!(models.map.fields() == l.models().map.fields());
    assert!(models.value.fields() == l.models().value.fields());
    // Another robot's blob (fingerprint) is refused and nothing is loaded.
    let mut untouched = Models::new_boxed(&LearnerConfig::default()).unwrap();
    assert!(matches!(
        store.load_blob(&mut buf, 0xBEEF, Target::Models(&mut untouched)),
        Err(StoreError::Blob(ParamsError::FingerprintMismatch { .. }))
    ));
    assert_eq!(untouched.map.trained_count(), 0);

    // Policy blobs on the small flash: a newer record whose blob fails its checks (sound in
    // the store, damaged before it was saved) is passed over for the one before it.
    let policy = blob(l.models(), Contents::POLICY, 5);
    let mut store = FlashStore::new(
        SimFlash::<8, 8192>::new(16),
        Layout {
            base: 0,
            slots: 2,
            sectors_per_slot: 4,
        },
    )
    .unwrap();
    store.save(&policy).unwrap();
    let mut damaged = policy.clone();
    damaged[100] ^= 0x40;
    store.save(&damaged).unwrap();
    let mut buf = vec![0u8; policy.len()];
    let mut p: Box<Policy> = bytemuck::zeroed_box();
    let (record, _) = store
        .load_blob(&mut buf, 0xF00D, Target::Policy(&mut p))
        .unwrap()
        .unwrap();
    assert_eq!(record.sequence, 1);
    assert!(p.fields() == l.models().policy.fields());
    assert!(l.models().policy.trained_count() > 0);
}

#[test]
fn a_streamed_save_is_the_saved_payload_in_any_pieces() {
    let data = payload(7, 1500);
    let mut whole = FlashStore::new(Flash::new(8), LAYOUT).unwrap();
    whole.save(&data).unwrap();
    // Pieces of 1, 3, 5, … bytes: words cross every piece's edge.
    let mut streamed = FlashStore::new(Flash::new(8), LAYOUT).unwrap();
    let record = streamed
        .save_with(|w| {
            let (mut at, mut n) = (0, 1);
            while at < data.len() {
                let end = (at + n).min(data.len());
                w.write(&data[at..end])?;
                (at, n) = (end, n + 2);
            }
            Ok::<(), StoreError>(())
        })
        .unwrap();
    assert_eq!(record.len, data.len());
    assert_eq!(streamed.into_inner().data, whole.into_inner().data);
    // Longer than a slot: an error, and no record.
    let mut store = FlashStore::new(Flash::new(8), LAYOUT).unwrap();
    let capacity = store.capacity();
    let too_long = payload(8, capacity + 1);
    assert!(matches!(
        store.save_with(|w| w.write(&too_long)),
        Err(StoreError::TooLarge { .. })
    ));
    assert_eq!(store.newest().unwrap(), None);
    // A fill that fails commits nothing.
    assert_eq!(
        store.save_with(|w| {
            w.write(&data[..100])?;
            Err(StoreError::BadLayout)
        }),
        Err(StoreError::BadLayout)
    );
    assert_eq!(store.newest().unwrap(), None);
}

#[test]
fn a_sparse_learners_compact_blob_streams_into_flash_and_loads_in_place() {
    use crate::learner::SparseModels;
    let l = learned();
    let mut sparse: Box<SparseModels<1000>> =
        SparseModels::<1000>::boxed(&LearnerConfig::default()).unwrap();
    let dense_blob = blob(l.models(), Contents::ALL, 5);
    params::decode_models(&dense_blob, 0xF00D, &mut *sparse).unwrap();
    let snapshot = Snapshot {
        models: &*sparse,
        contents: Contents::ALL_COMPACT,
        oscillator: OscillatorState {
            phase_rad: 0.5,
            omega_hat_rad_s: 6.0,
            phi_bar_rad: [0.1, 3.2],
        },
        trials: 5,
        fingerprint: 0xF00D,
    };
    type Big = SimFlash<32, { 128 * 1024 }>;
    let layout = Layout {
        base: 0,
        slots: 2,
        sectors_per_slot: 1,
    };
    let mut store = FlashStore::new(Big::new(2), layout).unwrap();
    let record = store
        .save_with(|w| params::encode_into(&snapshot, |b| w.write(b)).map(|_| ()))
        .unwrap();
    let mut records = [None; 2];
    assert_eq!(store.sound_records(&mut records).unwrap(), 1);
    assert_eq!(records[0], Some(record));
    // The payload where it lies in the flash, decoded into a fresh sparse learner and a dense one.
    let at = store.payload_offset(&record) as usize;
    let flash = store.into_inner();
    let in_place = &flash.data[at..at + record.len];
    let mut back = SparseModels::<1000>::boxed(&LearnerConfig::default()).unwrap();
    let loaded = params::decode_models(in_place, 0xF00D, &mut *back).unwrap();
    assert_eq!(loaded.trials, 5);
    assert_eq!(back.map.trained_count(), l.models().map.trained_count());
    let mut dense = Models::new_boxed(&LearnerConfig::default()).unwrap();
    params::decode(in_place, 0xF00D, Target::Models(&mut dense)).unwrap();
    assert!(dense.map.fields() == l.models().map.fields());
    assert!(dense.policy.fields() == l.models().policy.fields());
}
