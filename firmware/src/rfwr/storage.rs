//! Where an RFWR keeps its fields' learned state: every field of the grid ([`DenseFields`]), or
//! only the fields that learned, from a fixed pool ([`SparseFields`]).
//!
//! The maths of [`super::RfwrWith`] asks its storage three things: the local model `w` of grid
//! field k if it is trained ([`FieldStorage::trained_weights`], by reference: every prediction
//! reads it, and neither storage copies it), to run an update on field k's state
//! ([`FieldStorage::learn`]), and to forget everything ([`FieldStorage::clear`]). A whole field
//! is handed out by value ([`FieldStorage::trained`]): a packed pool has no `Field` to lend. An
//! untrained field is one the maths treats as `w = 0` that starts from `P = p_init · I`; whether
//! it has bytes of its own or none makes no difference to any prediction or update.
//!
//! ## The sparse pool
//!
//! [`SparseFields<NA, M, K, P, L>`] holds a table of `K` u16 entries, one per grid field (0: not
//! stored, else the pool slot + 1), and a pool of `P` packed fields: `w` whole and the upper
//! triangle of the RLS matrix, its `L = NA·(NA + 1)/2` entries (checked at compile time), and no
//! trained flag, as every stored field is trained. The RLS matrix is symmetric to the bit after
//! every update: eq. (20)'s symmetrisation `(P + Pᵀ)/2` computes entries (i, j) and (j, i) from
//! the same two values in either order (IEEE addition is commutative), and the anti-windup
//! scales every entry by one factor; so the lower triangle is a copy and unpacking restores `P`
//! exactly. An update unpacks its field into a `Field`, runs, and packs the result. A lookup is
//! one table read, never a search. A field takes the next free slot the first time an update of
//! it succeeds; a field whose update is rejected (a non-finite result) takes none, so the pool
//! holds exactly the trained fields. While the pool lasts, every prediction and update equals the
//! dense map's bit for bit: the same field state goes through the same arithmetic.
//!
//! **When the pool is full**, a field that is not stored yet stays untrained: its update is
//! skipped, counted in [`crate::rfwr::UpdateStats::fields_unstored`] and in the running total
//! [`PoolUsage::unstored_updates`]; fields already stored go on learning. Nothing is evicted:
//! what was learned stays, a sample in new territory is learned by the stored fields around it
//! only, and the model there predicts as an untrained map does, which the learner already has to
//! handle at the start of every run (docs/choices.md, "A sparse map: its pool full").
//!
//! **Loading a trained field** ([`FieldStorage::store`]) whose `P` is not symmetric to the bit is
//! refused ([`StoreError::AsymmetricP`]): keeping its upper triangle would change the field
//! silently (docs/choices.md, "A sparse map: the packed field").
//!
//! Memory: `2·K + P·(2 + 4·(NA·M + L))` bytes and a few words; for the Poincaré map
//! (K = 8,000, NA = 4, M = 2, L = 10: a packed field of 72 bytes) `16,000 + 74·P` bytes.

use bytemuck::Zeroable;
use nalgebra::SMatrix;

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
    /// The field is trained and its RLS matrix `P` is not symmetric to the bit, and the storage
    /// keeps `P`'s upper triangle only ([`SparseFields`]): storing it would change the field.
    /// Every `P` an RFWR update leaves is symmetric (eq. 20 symmetrises it), so such a field
    /// was not learned by one; symmetrise it, or load it into a [`DenseFields`].
    AsymmetricP,
}

impl core::fmt::Display for StoreError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::NoRoom => "the storage has no room for another field",
            Self::OutOfGrid => "no such field in the grid",
            Self::AsymmetricP => {
                "the field's RLS matrix P is not symmetric bit for bit and this storage keeps \
                 its upper triangle only: symmetrise P (as eq. 20's update does) or load the \
                 field into a dense storage"
            }
        })
    }
}

impl core::error::Error for StoreError {}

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

    /// The local model `w` of field `k` if it is trained, by reference (what predictions read);
    /// `None` while untrained or for `k ≥ K`.
    fn trained_weights(&self, k: usize) -> Option<&SMatrix<f32, NA, M>>;

    /// The learned state of field `k` if it is trained, by value; `None` while untrained or for
    /// `k ≥ K`.
    fn trained(&self, k: usize) -> Option<Field<NA, M>>;

    /// Runs `update` on field `k`'s state (a never-stored field as [`Field::zeroed`], untrained)
    /// and keeps the result if `update` returns true. `update` must leave the field as it was
    /// when it returns false, and a kept field trained with `P` symmetric to the bit (what
    /// eq. 20's update leaves): a storage may keep `P`'s upper triangle only.
    fn learn(&mut self, k: usize, update: impl FnOnce(&mut Field<NA, M>) -> bool) -> Learned;

    /// Field `k`'s state as stored, trained or not (a dense storage keeps every field, a sparse
    /// one its trained fields only): what a blob that lists every field writes for `k`.
    /// `None`: not stored, an untrained field.
    fn stored_field(&self, k: usize) -> Option<Field<NA, M>> {
        self.trained(k)
    }

    /// Whether [`FieldStorage::store`] could keep `field` as it is, room and grid aside:
    /// [`StoreError::AsymmetricP`] for a trained field whose `P` is not symmetric to the bit
    /// where the storage keeps its upper triangle only. Lets a loader check every field before
    /// it writes any.
    fn check_field(_field: &Field<NA, M>) -> Result<(), StoreError> {
        Ok(())
    }

    /// Sets field `k`'s state to `field` (loading a saved state); an untrained `field` makes
    /// field `k` untrained. On error nothing changed.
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
    fn trained_weights(&self, k: usize) -> Option<&SMatrix<f32, NA, M>> {
        self.fields.get(k).filter(|f| f.trained).map(|f| &f.w)
    }

    fn trained(&self, k: usize) -> Option<Field<NA, M>> {
        self.fields.get(k).filter(|f| f.trained).copied()
    }

    #[inline(always)]
    fn learn(&mut self, k: usize, update: impl FnOnce(&mut Field<NA, M>) -> bool) -> Learned {
        match self.fields.get_mut(k).map(update) {
            Some(true) => Learned::Updated,
            Some(false) => Learned::Rejected,
            None => Learned::OutOfGrid,
        }
    }

    fn stored_field(&self, k: usize) -> Option<Field<NA, M>> {
        self.fields.get(k).copied()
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

/// A trained field as the pool keeps it: `w` whole and the upper triangle of `P`, column by
/// column (`(0,0), (0,1), (1,1), (0,2), …`), `L = NA·(NA + 1)/2` values.
#[derive(Clone, Copy, Zeroable)]
struct PackedField<const NA: usize, const M: usize, const L: usize> {
    w: SMatrix<f32, NA, M>,
    p_upper: [f32; L],
}

impl<const NA: usize, const M: usize, const L: usize> PackedField<NA, M, L> {
    const TRIANGLE: () = assert!(
        L == NA * (NA + 1) / 2,
        "SparseFields<NA, M, K, P, L>: L must be NA·(NA + 1)/2, the upper triangle of P"
    );

    // Whether `p` equals its transpose bit for bit, so that its upper triangle is all of it.
    fn symmetric(p: &SMatrix<f32, NA, NA>) -> bool {
        (0..NA).all(|j| (0..j).all(|i| p[(i, j)].to_bits() == p[(j, i)].to_bits()))
    }

    // The upper triangle of `field.p`; the caller has checked that it is symmetric.
    fn pack(field: &Field<NA, M>) -> Self {
        let () = Self::TRIANGLE;
        debug_assert!(Self::symmetric(&field.p), "packing an asymmetric P");
        let mut p_upper = [0.0; L];
        let mut n = 0;
        for j in 0..NA {
            for i in 0..=j {
                p_upper[n] = field.p[(i, j)];
                n += 1;
            }
        }
        Self {
            w: field.w,
            p_upper,
        }
    }

    // The trained field, `P` mirrored from its upper triangle.
    fn unpack(&self) -> Field<NA, M> {
        let () = Self::TRIANGLE;
        let mut p = SMatrix::<f32, NA, NA>::zeros();
        let mut n = 0;
        for j in 0..NA {
            for i in 0..=j {
                p[(i, j)] = self.p_upper[n];
                p[(j, i)] = self.p_upper[n];
                n += 1;
            }
        }
        Field {
            w: self.w,
            p,
            trained: true,
        }
    }
}

/// The trained fields of a grid of `K`, at most `P`, from a fixed pool of packed fields (`w` and
/// the upper triangle of the RLS matrix, `L = NA·(NA + 1)/2` values), looked up through a table
/// of `K` u16 slot numbers (module doc). `K ≤ 65,536` and `P ≤ 65,534`; a wrong `L` does not
/// compile.
///
/// All-zero bytes are a valid, empty storage, so a large one lives in a zeroed static or
/// `bytemuck::zeroed_box()`.
#[derive(Clone, Zeroable)]
pub struct SparseFields<
    const NA: usize,
    const M: usize,
    const K: usize,
    const P: usize,
    const L: usize,
> {
    // The pool slot + 1 of grid field k; 0: not stored.
    slot_of: [u16; K],
    // The grid field in each used slot.
    field_of: [u16; P],
    // Slots 0..used hold trained fields; slots from `used` on are all zeros.
    pool: [PackedField<NA, M, L>; P],
    used: usize,
    unstored_updates: u32,
}

impl<const NA: usize, const M: usize, const K: usize, const P: usize, const L: usize>
    SparseFields<NA, M, K, P, L>
{
    const FITS: () = {
        assert!(
            K <= u16::MAX as usize + 1 && P < u16::MAX as usize,
            "SparseFields<NA, M, K, P, L>: grid indices and slot numbers are u16 \
             (K ≤ 65,536, P ≤ 65,534)"
        );
        PackedField::<NA, M, L>::TRIANGLE
    };

    /// The bytes this storage takes.
    pub const BYTES: usize = core::mem::size_of::<Self>();

    /// The bytes one pool field takes: `4·(NA·M + L)`.
    pub const FIELD_BYTES: usize = core::mem::size_of::<PackedField<NA, M, L>>();

    /// The stored fields with their grid index, in the order they were first trained.
    pub fn stored(&self) -> impl Iterator<Item = (usize, Field<NA, M>)> + '_ {
        self.field_of[..self.used]
            .iter()
            .zip(&self.pool[..self.used])
            .map(|(&k, field)| (usize::from(k), field.unpack()))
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
        self.pool[last] = PackedField::zeroed();
        self.field_of[last] = 0;
        self.slot_of[k] = 0;
        self.used = last;
    }
}

impl<const NA: usize, const M: usize, const K: usize, const P: usize, const L: usize>
    FieldStorage<NA, M> for SparseFields<NA, M, K, P, L>
{
    const GRID_FIELDS: usize = K;

    #[inline(always)]
    fn trained_weights(&self, k: usize) -> Option<&SMatrix<f32, NA, M>> {
        let () = Self::FITS;
        // Every stored field is trained.
        self.slot(k).map(|slot| &self.pool[slot].w)
    }

    fn trained(&self, k: usize) -> Option<Field<NA, M>> {
        self.slot(k).map(|slot| self.pool[slot].unpack())
    }

    fn learn(&mut self, k: usize, update: impl FnOnce(&mut Field<NA, M>) -> bool) -> Learned {
        let () = Self::FITS;
        if k >= K {
            return Learned::OutOfGrid;
        }
        if let Some(slot) = self.slot(k) {
            let mut field = self.pool[slot].unpack();
            return if update(&mut field) {
                self.pool[slot] = PackedField::pack(&field);
                Learned::Updated
            } else {
                Learned::Rejected
            };
        }
        if self.used >= P {
            self.unstored_updates = self.unstored_updates.saturating_add(1);
            return Learned::NoRoom;
        }
        // The never-trained field the dense map would hold.
        let mut fresh = Field::zeroed();
        if update(&mut fresh) && fresh.trained {
            self.pool[self.used] = PackedField::pack(&fresh);
            self.commit(k);
            Learned::Updated
        } else {
            Learned::Rejected
        }
    }

    fn check_field(field: &Field<NA, M>) -> Result<(), StoreError> {
        if field.trained && !PackedField::<NA, M, L>::symmetric(&field.p) {
            Err(StoreError::AsymmetricP)
        } else {
            Ok(())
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
        Self::check_field(field)?;
        if let Some(slot) = self.slot(k) {
            self.pool[slot] = PackedField::pack(field);
            return Ok(());
        }
        if self.used >= P {
            return Err(StoreError::NoRoom);
        }
        self.pool[self.used] = PackedField::pack(field);
        self.commit(k);
        Ok(())
    }

    fn clear(&mut self) {
        let () = Self::FITS;
        self.slot_of.fill(0);
        self.field_of.fill(0);
        self.pool.fill(PackedField::zeroed());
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
