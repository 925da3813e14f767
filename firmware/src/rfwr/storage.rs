//! Where an RFWR keeps its fields' learned state: every field of the grid ([`DenseFields`]), or
//! only the fields that learned, from a fixed pool ([`SparseFields`]).
//!
//! The maths of [`super::RfwrWith`] asks its storage three things: the learned state of grid
//! field k if it is trained ([`FieldStorage::trained`]), to run an update on field k's state
//! ([`FieldStorage::learn`]), and to forget everything ([`FieldStorage::clear`]). An untrained
//! field is one the maths treats as `w = 0` that starts from `P = p_init · I`; whether it has
//! bytes of its own or none makes no difference to any prediction or update.
//!
//! ## The sparse pool
//!
//! [`SparseFields<NA, M, K, P>`] holds a table of `K` u16 entries, one per grid field (0: not
//! stored, else the pool slot + 1), and a pool of `P` fields. A lookup is one table read, never
//! a search. A field takes the next free slot the first time an update of it succeeds; a field
//! whose update is rejected (a non-finite result) takes none, so the pool holds exactly the
//! trained fields. While the pool lasts, every prediction and update equals the dense map's bit
//! for bit: the same field state goes through the same arithmetic.
//!
//! **When the pool is full**, a field that is not stored yet stays untrained: its update is
//! skipped, counted in [`crate::rfwr::UpdateStats::fields_unstored`] and in the running total
//! [`PoolUsage::unstored_updates`]; fields already stored go on learning. Nothing is evicted:
//! what was learned stays, a sample in new territory is learned by the stored fields around it
//! only, and the model there predicts as an untrained map does, which the learner already has to
//! handle at the start of every run (docs/choices.md, "A sparse map: its pool full").
//!
//! Memory: `2·K + P·(2 + size_of::<Field<NA, M>>())` bytes and a few words; for the Poincaré
//! map (K = 8,000, a field of 100 bytes) `16,000 + 102·P` bytes.

use bytemuck::Zeroable;

use super::Field;

/// What [`FieldStorage::learn`] did with a field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Learned {
    /// The update was kept.
    Updated,
    /// The update was rejected (its result not finite); the field is as it was.
    Rejected,
    /// The field is not stored and the storage has no room for it: nothing changed.
    NoRoom,
    /// No such field: `k ≥ K`.
    OutOfGrid,
}

/// Why [`FieldStorage::store`] could not keep a field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StoreError {
    /// The field is not stored and the storage has no room for it.
    NoRoom,
    /// No such field: `k ≥ K`.
    OutOfGrid,
}

/// How full a storage is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PoolUsage {
    /// Fields stored (trained), of `capacity`.
    pub stored: usize,
    /// Fields the storage can hold: K for [`DenseFields`], P for [`SparseFields`].
    pub capacity: usize,
    /// Field updates skipped since the last clear because the storage had no room for the field
    /// (saturating; always 0 for [`DenseFields`]).
    pub unstored_updates: u32,
}

impl PoolUsage {
    /// Whether no new field can be stored.
    pub const fn is_full(&self) -> bool {
        self.stored >= self.capacity
    }
}

/// Storage of the learned state of the `GRID_FIELDS` fields of an RFWR grid.
pub trait FieldStorage<const NA: usize, const M: usize> {
    /// Fields of the grid this storage is for, K.
    const GRID_FIELDS: usize;

    /// The learned state of field `k` if it is trained; `None` while untrained or for `k ≥ K`.
    fn trained(&self, k: usize) -> Option<&Field<NA, M>>;

    /// Runs `update` on field `k`'s state (a never-stored field as [`Field::zeroed`], untrained)
    /// and keeps the result if `update` returns true. `update` must leave the field as it was
    /// when it returns false.
    fn learn(&mut self, k: usize, update: impl FnOnce(&mut Field<NA, M>) -> bool) -> Learned;

    /// Field `k`'s state as stored, trained or not (a dense storage keeps every field, a sparse
    /// one its trained fields only): what a blob that lists every field writes for `k`.
    /// `None`: not stored, an untrained field.
    fn stored_field(&self, k: usize) -> Option<&Field<NA, M>> {
        self.trained(k)
    }

    /// Sets field `k`'s state to `field` (loading a saved state); an untrained `field` makes
    /// field `k` untrained.
    fn store(&mut self, k: usize, field: &Field<NA, M>) -> Result<(), StoreError>;

    /// Forgets every field.
    fn clear(&mut self);

    /// Fields trained.
    fn trained_count(&self) -> usize;

    /// Fields stored, of how many, and the updates skipped for lack of room.
    fn usage(&self) -> PoolUsage;

    /// Fields the storage can hold.
    fn capacity(&self) -> usize {
        self.usage().capacity
    }
}

/// Every field of a grid of `K`, inline, in field order: `K · size_of::<Field<NA, M>>()` bytes.
#[derive(Clone, Zeroable)]
pub struct DenseFields<const NA: usize, const M: usize, const K: usize> {
    fields: [Field<NA, M>; K],
}

impl<const NA: usize, const M: usize, const K: usize> DenseFields<NA, M, K> {
    /// Every field, in field order.
    pub fn fields(&self) -> &[Field<NA, M>] {
        &self.fields
    }

    /// Every field, in field order, mutably.
    pub fn fields_mut(&mut self) -> &mut [Field<NA, M>] {
        &mut self.fields
    }
}

impl<const NA: usize, const M: usize, const K: usize> FieldStorage<NA, M>
    for DenseFields<NA, M, K>
{
    const GRID_FIELDS: usize = K;

    #[inline(always)]
    fn trained(&self, k: usize) -> Option<&Field<NA, M>> {
        self.fields.get(k).filter(|f| f.trained)
    }

    #[inline(always)]
    fn learn(&mut self, k: usize, update: impl FnOnce(&mut Field<NA, M>) -> bool) -> Learned {
        match self.fields.get_mut(k).map(update) {
            Some(true) => Learned::Updated,
            Some(false) => Learned::Rejected,
            None => Learned::OutOfGrid,
        }
    }

    fn stored_field(&self, k: usize) -> Option<&Field<NA, M>> {
        self.fields.get(k)
    }

    fn store(&mut self, k: usize, field: &Field<NA, M>) -> Result<(), StoreError> {
        let slot = self.fields.get_mut(k).ok_or(StoreError::OutOfGrid)?;
        *slot = *field;
        Ok(())
    }

    fn clear(&mut self) {
        self.fields.fill(Field::zeroed());
    }

    fn trained_count(&self) -> usize {
        self.fields.iter().filter(|f| f.trained).count()
    }

    fn usage(&self) -> PoolUsage {
        PoolUsage {
            stored: self.trained_count(),
            capacity: K,
            unstored_updates: 0,
        }
    }
}

/// The trained fields of a grid of `K`, at most `P`, from a fixed pool, looked up through a
/// table of `K` u16 slot numbers (module doc). `K ≤ 65,536` and `P ≤ 65,534`.
///
/// All-zero bytes are a valid, empty storage, so a large one lives in a zeroed static or
/// `bytemuck::zeroed_box()`.
#[derive(Clone, Zeroable)]
pub struct SparseFields<const NA: usize, const M: usize, const K: usize, const P: usize> {
    // The pool slot + 1 of grid field k; 0: not stored.
    slot_of: [u16; K],
    // The grid field in each used slot.
    field_of: [u16; P],
    // Slots 0..used hold trained fields; slots from `used` on are all zeros.
    pool: [Field<NA, M>; P],
    used: usize,
    unstored_updates: u32,
}

impl<const NA: usize, const M: usize, const K: usize, const P: usize> SparseFields<NA, M, K, P> {
    const FITS: () = assert!(
        K <= u16::MAX as usize + 1 && P < u16::MAX as usize,
        "SparseFields<NA, M, K, P>: grid indices and slot numbers are u16 (K ≤ 65,536, P ≤ 65,534)"
    );

    /// The bytes this storage takes.
    pub const BYTES: usize = core::mem::size_of::<Self>();

    /// The stored fields with their grid index, in the order they were first trained.
    pub fn stored(&self) -> impl Iterator<Item = (usize, &Field<NA, M>)> {
        self.field_of[..self.used]
            .iter()
            .zip(&self.pool[..self.used])
            .map(|(&k, field)| (usize::from(k), field))
    }

    // The pool slot of field k, if it is stored.
    #[inline(always)]
    fn slot(&self, k: usize) -> Option<usize> {
        match self.slot_of.get(k) {
            Some(&entry) if entry != 0 => Some(usize::from(entry) - 1),
            _ => None,
        }
    }

    // Field k into slot `used`, which the caller has filled.
    fn commit(&mut self, k: usize) {
        let slot = self.used;
        self.slot_of[k] = (slot + 1) as u16;
        self.field_of[slot] = k as u16;
        self.used += 1;
    }

    // Frees field k's slot: the last used slot moves into it, so slots 0..used stay dense.
    fn remove(&mut self, k: usize) {
        let Some(slot) = self.slot(k) else {
            return;
        };
        let last = self.used - 1;
        if slot != last {
            self.pool[slot] = self.pool[last];
            let moved = self.field_of[last];
            self.field_of[slot] = moved;
            self.slot_of[usize::from(moved)] = (slot + 1) as u16;
        }
        self.pool[last] = Field::zeroed();
        self.field_of[last] = 0;
        self.slot_of[k] = 0;
        self.used = last;
    }
}

impl<const NA: usize, const M: usize, const K: usize, const P: usize> FieldStorage<NA, M>
    for SparseFields<NA, M, K, P>
{
    const GRID_FIELDS: usize = K;

    #[inline(always)]
    fn trained(&self, k: usize) -> Option<&Field<NA, M>> {
        // Every stored field is trained.
        self.slot(k).map(|slot| &self.pool[slot])
    }

    fn learn(&mut self, k: usize, update: impl FnOnce(&mut Field<NA, M>) -> bool) -> Learned {
        let () = Self::FITS;
        if k >= K {
            return Learned::OutOfGrid;
        }
        if let Some(slot) = self.slot(k) {
            return if update(&mut self.pool[slot]) {
                Learned::Updated
            } else {
                Learned::Rejected
            };
        }
        if self.used >= P {
            self.unstored_updates = self.unstored_updates.saturating_add(1);
            return Learned::NoRoom;
        }
        // The free slot is all zeros: the never-trained field the dense map would hold.
        let fresh = &mut self.pool[self.used];
        *fresh = Field::zeroed();
        if update(fresh) && fresh.trained {
            self.commit(k);
            Learned::Updated
        } else {
            *fresh = Field::zeroed();
            Learned::Rejected
        }
    }

    fn store(&mut self, k: usize, field: &Field<NA, M>) -> Result<(), StoreError> {
        let () = Self::FITS;
        if k >= K {
            return Err(StoreError::OutOfGrid);
        }
        if !field.trained {
            // Untrained fields behave alike, whatever their bytes: none is kept.
            self.remove(k);
            return Ok(());
        }
        if let Some(slot) = self.slot(k) {
            self.pool[slot] = *field;
            return Ok(());
        }
        if self.used >= P {
            return Err(StoreError::NoRoom);
        }
        self.pool[self.used] = *field;
        self.commit(k);
        Ok(())
    }

    fn clear(&mut self) {
        let () = Self::FITS;
        self.slot_of.fill(0);
        self.field_of.fill(0);
        self.pool.fill(Field::zeroed());
        self.used = 0;
        self.unstored_updates = 0;
    }

    fn trained_count(&self) -> usize {
        self.used
    }

    fn usage(&self) -> PoolUsage {
        PoolUsage {
            stored: self.used,
            capacity: P,
            unstored_updates: self.unstored_updates,
        }
    }
}
