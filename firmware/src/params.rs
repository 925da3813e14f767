//! The learned state as a blob: policy, value, Poincaré map, oscillator and trial count.
//!
//! A policy learned in simulation is saved to a file, sent over the bus, embedded in a board's
//! flash, and loaded by a running controller; each of those can truncate or corrupt it, or hand
//! it to a robot it was not learned on. So the blob says what it is and checks itself:
//!
//! ```text
//! offset  size  field
//! 0       4     magic "FFLP"
//! 4       …     header (postcard): format version u16, fingerprint u32, contents u8, trials u32,
//!               oscillator state (φ, ω̂, φ̄ₗ, φ̄ᵣ as f32)
//! …       …     sections in order policy, value, map, as flagged in `contents`; each section is
//!               its fields in grid order, each field (postcard) w (row-major), P (row-major),
//!               trained flag; the map compact instead (contents flag 8): a u16 count, then
//!               that many (grid index u16, field), the trained fields in grid order
//! len−4   4     CRC-32 (ISO-HDLC, as zlib), little-endian, of every byte before it
//! ```
//!
//! The fingerprint is a CRC-32 of the configuration that gives the learned numbers their
//! meaning (robot topology and geometry, walking frequency, servo, grids, learner: the whole
//! [`crate::profile::Profile`]): a blob learned for another robot, grid or profile is refused. Loading checks length, magic, CRC, version, fingerprint
//! and every value *before* it writes anything, so a refused blob leaves the running
//! controller exactly as it was.

use core::fmt;

use footfall_hal::types::Topology;
use serde::de::{self, SeqAccess, Visitor};
use serde::ser::SerializeTuple;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::controller::ControllerConfig;
use crate::learner::{DenseMapFields, LearnerConfig, MAP_FIELDS, Models, Policy, STATE_FIELDS};
use crate::oscillator::OscillatorState;
use crate::rfwr::{Field, FieldStorage, Rfwr, RfwrConfig, StoreError};

/// The first four bytes of every blob.
pub const MAGIC: [u8; 4] = *b"FFLP";
/// The format this code writes and reads.
pub const FORMAT_VERSION: u16 = 1;

const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);
const CRC_LEN: usize = 4;
// Upper bound of the postcard header: u16, u32, u8, u32 as varints, five f32.
const HEADER_MAX: usize = 3 + 5 + 1 + 5 + 5 * 4;

/// Which models a blob holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Contents(u8);

impl Contents {
    /// The policy mean A(x).
    pub const POLICY: Contents = Contents(1);
    /// The policy and the value function.
    pub const POLICY_VALUE: Contents = Contents(1 | 2);
    /// Everything: policy, value and map (to go on learning).
    pub const ALL: Contents = Contents(1 | 2 | 4);
    /// Everything, the map compact: only its trained fields, each with its grid index (a
    /// sparse map's state, [`crate::learner::SparseModels`]; 2 + 99 bytes a field).
    pub const ALL_COMPACT: Contents = Contents(1 | 2 | 8);

    /// From the flag byte, if it is a combination this format defines (the policy always).
    pub const fn from_bits(bits: u8) -> Option<Contents> {
        match bits {
            1 | 3 | 7 | 11 => Some(Contents(bits)),
            _ => None,
        }
    }

    /// The flag byte.
    pub const fn bits(self) -> u8 {
        self.0
    }

    /// Whether the value function is included.
    pub const fn has_value(self) -> bool {
        self.0 & 2 != 0
    }

    /// Whether the Poincaré map is included (every field, or compact).
    pub const fn has_map(self) -> bool {
        self.0 & (4 | 8) != 0
    }

    /// Whether the map is compact: its trained fields only, with their grid indices.
    pub const fn map_compact(self) -> bool {
        self.0 & 8 != 0
    }
}

/// Why a blob was refused. Nothing was changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ParamsError {
    /// The output buffer is too small; `needed` bytes are.
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
    },
    /// The blob is shorter than its header says it must be.
    Truncated {
        /// Bytes given.
        len: usize,
        /// Bytes the header implies.
        needed: usize,
    },
    /// The blob is longer than its header says.
    TrailingBytes {
        /// Bytes given.
        len: usize,
        /// Bytes the header implies.
        expected: usize,
    },
    /// The first four bytes are not "FFLP": not a Footfall parameter blob.
    BadMagic,
    /// The CRC does not match: the blob was corrupted.
    ChecksumMismatch {
        /// CRC stored in the blob.
        stored: u32,
        /// CRC of the bytes.
        computed: u32,
    },
    /// A format version this code does not read.
    UnsupportedVersion {
        /// The blob's version.
        found: u16,
    },
    /// Learned for another robot, frequency or grid.
    FingerprintMismatch {
        /// The blob's fingerprint.
        blob: u32,
        /// This controller's.
        expected: u32,
    },
    /// An unknown `contents` flag combination.
    UnknownContents(u8),
    /// The blob lacks a model the caller needs.
    MissingModel(&'static str),
    /// A field could not be decoded.
    Malformed,
    /// A value is NaN or infinite, the oscillator state is invalid, or a trained map field's
    /// RLS matrix is not symmetric bit for bit and the target's map keeps its upper triangle
    /// only (a sparse map, [`crate::rfwr::StoreError::AsymmetricP`]).
    InvalidValue,
    /// The blob's map has more trained fields than the target's sparse map holds.
    PoolTooSmall {
        /// Trained fields in the blob.
        fields: usize,
        /// Fields the target holds.
        capacity: usize,
    },
}

impl fmt::Display for ParamsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::BufferTooSmall { needed } => {
                write!(f, "output buffer too small: {needed} bytes needed")
            }
            Self::Truncated { len, needed } => {
                write!(f, "blob truncated: {len} bytes, {needed} needed")
            }
            Self::TrailingBytes { len, expected } => {
                write!(
                    f,
                    "blob has trailing bytes: {len} bytes, {expected} expected"
                )
            }
            Self::BadMagic => f.write_str("not a Footfall parameter blob (bad magic)"),
            Self::ChecksumMismatch { stored, computed } => write!(
                f,
                "blob corrupted: CRC {stored:#010x} stored, {computed:#010x} computed"
            ),
            Self::UnsupportedVersion { found } => write!(
                f,
                "blob format version {found} not supported (this build reads {FORMAT_VERSION})"
            ),
            Self::FingerprintMismatch { blob, expected } => write!(
                f,
                "blob learned for another configuration (robot geometry, ω, servo, grids or learner settings): fingerprint {blob:#010x}, this controller {expected:#010x}"
            ),
            Self::UnknownContents(bits) => write!(f, "unknown contents flags {bits:#04x}"),
            Self::MissingModel(name) => write!(f, "blob does not contain the {name}"),
            Self::Malformed => f.write_str("blob malformed"),
            Self::InvalidValue => f.write_str("blob holds a non-finite or invalid value"),
            Self::PoolTooSmall { fields, capacity } => write!(
                f,
                "blob's map has {fields} trained fields, the target's pool holds {capacity}"
            ),
        }
    }
}

impl core::error::Error for ParamsError {}

/// The header after the magic.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct Header {
    version: u16,
    fingerprint: u32,
    contents: u8,
    trials: u32,
    oscillator: [f32; 4],
}

/// What a blob held besides the models.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Loaded {
    /// Which models were in it (and were loaded, if the caller wanted them).
    pub contents: Contents,
    /// Trials run when it was saved.
    pub trials: u32,
    /// The oscillator's state when it was saved.
    pub oscillator: OscillatorState,
}

fn digest_grid<const N: usize>(digest: &mut crc::Digest<'_, u32>, grid: &RfwrConfig<N>) {
    for (axis, metric) in grid.axes.iter().zip(grid.metric_diag) {
        digest.update(&axis.min.to_le_bytes());
        digest.update(&axis.max.to_le_bytes());
        digest.update(&(axis.count as u32).to_le_bytes());
        digest.update(&metric.to_le_bytes());
    }
    digest.update(&grid.forgetting.to_le_bytes());
    digest.update(&grid.p_init.to_le_bytes());
    digest.update(&grid.min_activation.to_le_bytes());
}

/// The fingerprint of a controller and learner configuration: a CRC-32 over the little-endian
/// bytes of everything that gives the learned numbers their meaning or shaped them: robot
/// topology and geometry, walking frequency, servo gains and torque limits, the state
/// estimator, the grids with their
/// metrics and priors, γ, α, β and the exploration schedule ([`crate::profile::Profile`]). The
/// seed is a run's, not the configuration's, and stays out.
pub fn fingerprint(controller: &ControllerConfig, learner: &LearnerConfig) -> u32 {
    let mut digest = CRC.digest();
    digest.update(&[match controller.topology {
        Topology::HipsOnly => 1,
        Topology::HipsAndKnees => 2,
    }]);
    digest.update(&controller.geometry.thigh_m.to_le_bytes());
    digest.update(&controller.geometry.shin_m.to_le_bytes());
    digest.update(&controller.oscillator.omega_init_rad_s.to_le_bytes());
    // The servo shapes the Poincaré map the numbers were learned on: a policy learned at one
    // stiffness, or under another torque limit, places the feet elsewhere at another.
    let servo = &controller.servo;
    for gains in [servo.hip, servo.swing_knee, servo.stance_knee] {
        digest.update(&gains.k_nm_per_rad.to_le_bytes());
        digest.update(&gains.b_nm_s_per_rad.to_le_bytes());
    }
    for limit in servo.torque_limit_nm {
        digest.update(&limit.to_le_bytes());
    }
    // The estimator shapes the states the map was learned between, and the servo's damping.
    let e = &controller.estimator;
    digest.update(&[match e.estimation {
        crate::estimator::Estimation::Extrapolate => 1,
        crate::estimator::Estimation::Kalman => 2,
    }]);
    for x in [
        e.reading_delay_s,
        e.angle_noise_rad,
        e.velocity_noise_rad_s,
        e.jerk_rad_s3,
        e.hip_acceleration_m_s2,
        e.hip_noise_m,
        e.age_time_constant_s,
    ] {
        digest.update(&x.to_le_bytes());
    }
    digest.update(&[e.max_extra_periods]);
    digest_grid(&mut digest, &learner.state_grid);
    digest_grid(&mut digest, &learner.map_grid);
    for x in [learner.gamma, learner.beta, learner.alpha] {
        digest.update(&x.to_le_bytes());
    }
    let e = &learner.exploration;
    digest.update(&e.decay_trials.to_le_bytes());
    digest.update(&e.decay_std_rad.to_le_bytes());
    digest.update(&e.min_std_rad.to_le_bytes());
    digest.finalize()
}

// A field as a postcard tuple: w row-major, P row-major, trained.
struct FieldRef<'a, const NA: usize, const M: usize>(&'a Field<NA, M>);

impl<const NA: usize, const M: usize> Serialize for FieldRef<'_, NA, M> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(NA * M + NA * NA + 1)?;
        for r in 0..NA {
            for c in 0..M {
                t.serialize_element(&self.0.w[(r, c)])?;
            }
        }
        for r in 0..NA {
            for c in 0..NA {
                t.serialize_element(&self.0.p[(r, c)])?;
            }
        }
        t.serialize_element(&self.0.trained)?;
        t.end()
    }
}

struct FieldOwned<const NA: usize, const M: usize>(Field<NA, M>);

impl<'de, const NA: usize, const M: usize> Deserialize<'de> for FieldOwned<NA, M> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<const NA: usize, const M: usize>;
        impl<'de, const NA: usize, const M: usize> Visitor<'de> for V<NA, M> {
            type Value = FieldOwned<NA, M>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a receptive field")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut field: Field<NA, M> = bytemuck::Zeroable::zeroed();
                let next = |seq: &mut A| -> Result<f32, A::Error> {
                    let v: f32 = seq
                        .next_element()?
                        .ok_or_else(|| de::Error::custom("short field"))?;
                    if v.is_finite() {
                        Ok(v)
                    } else {
                        Err(de::Error::custom("non-finite value"))
                    }
                };
                for r in 0..NA {
                    for c in 0..M {
                        field.w[(r, c)] = next(&mut seq)?;
                    }
                }
                for r in 0..NA {
                    for c in 0..NA {
                        field.p[(r, c)] = next(&mut seq)?;
                    }
                }
                field.trained = seq
                    .next_element()?
                    .ok_or_else(|| de::Error::custom("short field"))?;
                Ok(FieldOwned(field))
            }
        }
        d.deserialize_tuple(NA * M + NA * NA + 1, V::<NA, M>)
    }
}

// Bytes one field takes: every f32 is 4 bytes in postcard, the flag 1.
const fn field_len(na: usize, m: usize) -> usize {
    4 * (na * m + na * na) + 1
}

const POLICY_LEN: usize = STATE_FIELDS * field_len(3, 1);
const VALUE_LEN: usize = STATE_FIELDS * field_len(3, 1);
const MAP_LEN: usize = MAP_FIELDS * field_len(4, 2);

// Bytes of a compact map section of `fields` fields: the count, then index and field each.
const fn compact_map_len(fields: usize) -> usize {
    2 + fields * (2 + field_len(4, 2))
}

// Bytes of the sections with `contents`; a compact map of `map_fields` fields.
fn sections_len(contents: Contents, map_fields: usize) -> usize {
    POLICY_LEN
        + if contents.has_value() { VALUE_LEN } else { 0 }
        + match (contents.has_map(), contents.map_compact()) {
            (false, _) => 0,
            (true, false) => MAP_LEN,
            (true, true) => compact_map_len(map_fields),
        }
}

/// The size of a blob with `contents`, at most (the header's varints may be shorter; a compact
/// map with every field trained), bytes.
pub fn max_encoded_len(contents: Contents) -> usize {
    max_encoded_len_fields(contents, MAP_FIELDS)
}

/// The size of a blob with `contents` whose map has at most `map_fields` trained fields, at
/// most, bytes: for a compact map, what a sparse map of that pool saves to.
pub const fn max_encoded_len_fields(contents: Contents, map_fields: usize) -> usize {
    let map = if !contents.has_map() {
        0
    } else if contents.map_compact() {
        compact_map_len(if map_fields < MAP_FIELDS {
            map_fields
        } else {
            MAP_FIELDS
        })
    } else {
        MAP_LEN
    };
    MAGIC.len()
        + HEADER_MAX
        + POLICY_LEN
        + if contents.has_value() { VALUE_LEN } else { 0 }
        + map
        + CRC_LEN
}

/// What to save: models with the map's fields in `S` (the dense map by default).
pub struct Snapshot<'a, S = DenseMapFields> {
    /// The models; only those in `contents` are written.
    pub models: &'a Models<S>,
    /// Which models.
    pub contents: Contents,
    /// The oscillator's state.
    pub oscillator: OscillatorState,
    /// Trials run.
    pub trials: u32,
    /// [`fingerprint`] of the configuration the models were learned with.
    pub fingerprint: u32,
}

impl<S> Clone for Snapshot<'_, S> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<S> Copy for Snapshot<'_, S> {}

// Serialises one field (with its grid index first, for a compact section) into `sink`.
fn put_field<const NA: usize, const M: usize, E: From<ParamsError>>(
    field: &Field<NA, M>,
    index: Option<u16>,
    sink: &mut impl FnMut(&[u8]) -> Result<(), E>,
) -> Result<usize, E> {
    let mut buf = [0u8; 2 + field_len(4, 4)];
    let at = match index {
        Some(k) => {
            buf[..2].copy_from_slice(&k.to_le_bytes());
            2
        }
        None => 0,
    };
    let used = postcard::to_slice(&FieldRef(field), &mut buf[at..])
        .map_err(|_| ParamsError::BufferTooSmall {
            needed: 2 + field_len(NA, M),
        })?
        .len();
    sink(&buf[..at + used])?;
    Ok(at + used)
}

fn put_section<const N: usize, const NA: usize, const M: usize, S: FieldStorage<NA, M>, E>(
    rfwr: &crate::rfwr::RfwrWith<N, NA, M, S>,
    compact: bool,
    sink: &mut impl FnMut(&[u8]) -> Result<(), E>,
) -> Result<usize, E>
where
    E: From<ParamsError>,
{
    let untrained: Field<NA, M> = bytemuck::Zeroable::zeroed();
    let mut len = 0;
    if compact {
        let count = rfwr.trained_count().min(u16::MAX as usize) as u16;
        sink(&count.to_le_bytes())?;
        len += 2;
        let mut written = 0u16;
        for k in 0..S::GRID_FIELDS {
            if let Some(field) = rfwr.trained_field(k)
                && written < count
            {
                len += put_field(&field, Some(k as u16), sink)?;
                written += 1;
            }
        }
        if written != count {
            return Err(ParamsError::Malformed.into());
        }
    } else {
        for k in 0..S::GRID_FIELDS {
            let field = rfwr.storage().stored_field(k).unwrap_or(untrained);
            len += put_field(&field, None, sink)?;
        }
    }
    Ok(len)
}

/// Writes the blob into `out`; returns its length. Allocation-free, for boards and hosts alike.
pub fn encode<S: FieldStorage<4, 2>>(
    snapshot: &Snapshot<'_, S>,
    out: &mut [u8],
) -> Result<usize, ParamsError> {
    let needed = max_encoded_len_fields(snapshot.contents, snapshot.models.map.trained_count());
    if out.len() < needed {
        return Err(ParamsError::BufferTooSmall { needed });
    }
    let mut at = 0;
    encode_into(snapshot, |bytes: &[u8]| {
        let to = out
            .get_mut(at..at + bytes.len())
            .ok_or(ParamsError::BufferTooSmall { needed })?;
        to.copy_from_slice(bytes);
        at += bytes.len();
        Ok::<(), ParamsError>(())
    })
}

/// Writes the blob into `sink`, a few bytes at a time (at most a field with its index, 101
/// bytes), in order; returns its length. The same bytes as [`encode`], for a blob larger than
/// any buffer: a board streams it into flash ([`crate::store::FlashStore::save_with`]).
pub fn encode_into<S: FieldStorage<4, 2>, E: From<ParamsError>>(
    snapshot: &Snapshot<'_, S>,
    mut sink: impl FnMut(&[u8]) -> Result<(), E>,
) -> Result<usize, E> {
    let mut digest = CRC.digest();
    let mut out = |bytes: &[u8]| {
        digest.update(bytes);
        sink(bytes)
    };
    out(&MAGIC)?;
    let o = snapshot.oscillator;
    let header = Header {
        version: FORMAT_VERSION,
        fingerprint: snapshot.fingerprint,
        contents: snapshot.contents.bits(),
        trials: snapshot.trials,
        oscillator: [
            o.phase_rad,
            o.omega_hat_rad_s,
            o.phi_bar_rad[0],
            o.phi_bar_rad[1],
        ],
    };
    let mut buf = [0u8; HEADER_MAX];
    let header = postcard::to_slice(&header, &mut buf)
        .map_err(|_| ParamsError::BufferTooSmall { needed: HEADER_MAX })?;
    out(header)?;
    let mut len = MAGIC.len() + header.len();
    let models = snapshot.models;
    len += put_section(&models.policy, false, &mut out)?;
    if snapshot.contents.has_value() {
        len += put_section(&models.value, false, &mut out)?;
    }
    if snapshot.contents.has_map() {
        len += put_section(&models.map, snapshot.contents.map_compact(), &mut out)?;
    }
    let crc = digest.finalize();
    sink(&crc.to_le_bytes())?;
    Ok(len + CRC_LEN)
}

/// Where a decoded blob goes.
pub enum Target<'a> {
    /// Check the blob only.
    None,
    /// The policy only (a policy-only board); other models in the blob are skipped.
    Policy(&'a mut Policy),
    /// Every model in the blob; models it lacks are left as they are.
    Models(&'a mut Models),
}

// A decoded blob's destination, for any storage of the map.
enum Sink<'a, S> {
    None,
    Policy(&'a mut Policy),
    Models(&'a mut Models<S>),
}

fn decode_error(e: postcard::Error) -> ParamsError {
    match e {
        postcard::Error::DeserializeUnexpectedEnd => ParamsError::Malformed,
        postcard::Error::SerdeDeCustom => ParamsError::InvalidValue,
        _ => ParamsError::Malformed,
    }
}

// Reads (and in the second pass writes) one section; returns the offset after it.
fn read_section<const N: usize, const NA: usize, const M: usize, const K: usize>(
    blob: &[u8],
    at: usize,
    mut sink: Option<&mut Rfwr<N, NA, M, K>>,
) -> Result<usize, ParamsError> {
    let mut rest = blob.get(at..).ok_or(ParamsError::Malformed)?;
    for k in 0..K {
        let (FieldOwned(field), tail) =
            postcard::take_from_bytes::<FieldOwned<NA, M>>(rest).map_err(decode_error)?;
        if let Some(rfwr) = sink.as_deref_mut() {
            rfwr.fields_mut()[k] = field;
        }
        rest = tail;
    }
    Ok(blob.len() - rest.len())
}

// The map section, every field or compact, checked (and in the second pass written) into a
// map of any storage: the map forgets what it held, then takes the blob's trained fields.
// Returns the offset after it and the trained fields it holds.
fn read_map<S: FieldStorage<4, 2>>(
    blob: &[u8],
    at: usize,
    compact: bool,
    mut sink: Option<&mut crate::rfwr::RfwrWith<3, 4, 2, S>>,
) -> Result<(usize, usize), ParamsError> {
    let mut rest = blob.get(at..).ok_or(ParamsError::Malformed)?;
    if let Some(map) = sink.as_deref_mut() {
        map.reset(*map.config())
            .map_err(|_| ParamsError::MissingModel("configured Poincaré map"))?;
    }
    let count = if compact {
        let (count, tail) = rest
            .split_first_chunk::<2>()
            .ok_or(ParamsError::Malformed)?;
        rest = tail;
        usize::from(u16::from_le_bytes(*count))
    } else {
        MAP_FIELDS
    };
    let mut trained = 0;
    let mut next_index = 0;
    for n in 0..count {
        let k = if compact {
            let (index, tail) = rest
                .split_first_chunk::<2>()
                .ok_or(ParamsError::Malformed)?;
            rest = tail;
            let k = usize::from(u16::from_le_bytes(*index));
            // Strictly increasing, inside the grid: no field twice.
            if k < next_index || k >= MAP_FIELDS {
                return Err(ParamsError::Malformed);
            }
            k
        } else {
            n
        };
        next_index = k + 1;
        let (FieldOwned(field), tail) =
            postcard::take_from_bytes::<FieldOwned<4, 2>>(rest).map_err(decode_error)?;
        rest = tail;
        if compact && !field.trained {
            return Err(ParamsError::InvalidValue);
        }
        if field.trained {
            trained += 1;
        }
        // What the target's storage cannot keep as it is (a sparse map: an asymmetric P),
        // refused in the pass that checks, before anything is written.
        S::check_field(&field).map_err(|_| ParamsError::InvalidValue)?;
        if let Some(map) = sink.as_deref_mut() {
            map.store_field(k, &field).map_err(|e| match e {
                StoreError::NoRoom => ParamsError::PoolTooSmall {
                    fields: trained,
                    capacity: map.usage().capacity,
                },
                StoreError::OutOfGrid | StoreError::AsymmetricP => ParamsError::InvalidValue,
            })?;
        }
    }
    Ok((blob.len() - rest.len(), trained))
}

/// Checks `blob` against `expected_fingerprint` and, if every check passes, loads it into
/// `target`. On any error nothing in `target` has changed.
pub fn decode(
    blob: &[u8],
    expected_fingerprint: u32,
    target: Target<'_>,
) -> Result<Loaded, ParamsError> {
    let sink: Sink<'_, DenseMapFields> = match target {
        Target::None => Sink::None,
        Target::Policy(p) => Sink::Policy(p),
        Target::Models(m) => Sink::Models(m),
    };
    decode_into(blob, expected_fingerprint, sink)
}

/// Checks `blob` as [`decode`] does and loads every model into `models`, whose map keeps its
/// fields in any storage (a sparse map: [`crate::learner::SparseModels`]); a blob with more
/// trained map fields than the pool holds is refused ([`ParamsError::PoolTooSmall`]). On any
/// error nothing in `models` has changed. A blob without the map is refused.
pub fn decode_models<S: FieldStorage<4, 2>>(
    blob: &[u8],
    expected_fingerprint: u32,
    models: &mut Models<S>,
) -> Result<Loaded, ParamsError> {
    decode_into(blob, expected_fingerprint, Sink::Models(models))
}

fn decode_into<S: FieldStorage<4, 2>>(
    blob: &[u8],
    expected_fingerprint: u32,
    mut target: Sink<'_, S>,
) -> Result<Loaded, ParamsError> {
    // Framing: magic, CRC over everything, then the header.
    if blob.len() < MAGIC.len() + CRC_LEN + 1 {
        return Err(ParamsError::Truncated {
            len: blob.len(),
            needed: MAGIC.len() + CRC_LEN + 1,
        });
    }
    if blob[..4] != MAGIC {
        return Err(ParamsError::BadMagic);
    }
    let (body, crc_bytes) = blob.split_at(blob.len() - CRC_LEN);
    let stored = u32::from_le_bytes([crc_bytes[0], crc_bytes[1], crc_bytes[2], crc_bytes[3]]);
    let computed = CRC.checksum(body);
    let (header, rest) =
        postcard::take_from_bytes::<Header>(&body[4..]).map_err(|_| ParamsError::Malformed)?;
    // A truncated blob fails the CRC too; say "truncated" when the length shows it.
    let header_len = body.len() - rest.len();
    let contents = Contents::from_bits(header.contents);
    // A compact map's field count, where the blob holds it (0 where it is cut short before).
    let map_fields = |c: Contents| {
        let at = header_len + sections_len(c, 0) - 2;
        body.get(at..at + 2)
            .map_or(0, |b| usize::from(u16::from_le_bytes([b[0], b[1]])))
    };
    if let Some(c) = contents {
        let expected = header_len + sections_len(c, map_fields(c)) + CRC_LEN;
        if stored != computed && blob.len() < expected {
            return Err(ParamsError::Truncated {
                len: blob.len(),
                needed: expected,
            });
        }
    }
    if stored != computed {
        return Err(ParamsError::ChecksumMismatch { stored, computed });
    }
    if header.version != FORMAT_VERSION {
        return Err(ParamsError::UnsupportedVersion {
            found: header.version,
        });
    }
    if header.fingerprint != expected_fingerprint {
        return Err(ParamsError::FingerprintMismatch {
            blob: header.fingerprint,
            expected: expected_fingerprint,
        });
    }
    let contents = contents.ok_or(ParamsError::UnknownContents(header.contents))?;
    let expected = header_len + sections_len(contents, map_fields(contents)) + CRC_LEN;
    if blob.len() < expected {
        return Err(ParamsError::Truncated {
            len: blob.len(),
            needed: expected,
        });
    }
    if blob.len() > expected {
        return Err(ParamsError::TrailingBytes {
            len: blob.len(),
            expected,
        });
    }
    let [phase_rad, omega_hat_rad_s, phi_l, phi_r] = header.oscillator;
    let oscillator = OscillatorState {
        phase_rad,
        omega_hat_rad_s,
        phi_bar_rad: [phi_l, phi_r],
    };
    if !(header.oscillator.iter().all(|v| v.is_finite()) && omega_hat_rad_s > 0.0) {
        return Err(ParamsError::InvalidValue);
    }
    if matches!(target, Sink::Models(_)) && !contents.has_map() {
        // Loading models to learn on needs them all; a policy-only blob goes to Target::Policy.
        return Err(ParamsError::MissingModel("Poincaré map and value function"));
    }
    // Pass 1 checks every field; pass 2 writes. Only a blob that passed pass 1 is written.
    for write in [false, true] {
        if write && matches!(target, Sink::None) {
            break;
        }
        let body = &blob[..blob.len() - CRC_LEN];
        let (policy, models) = match (&mut target, write) {
            (Sink::Policy(p), true) => (Some(&mut **p), None),
            (Sink::Models(m), true) => (None, Some(&mut **m)),
            _ => (None, None),
        };
        let (policy, value, map) = match models {
            Some(m) => (Some(&mut m.policy), Some(&mut m.value), Some(&mut m.map)),
            None => (policy, None, None),
        };
        let mut at = read_section(body, header_len, policy)?;
        if contents.has_value() {
            at = read_section(body, at, value)?;
        }
        if contents.has_map() {
            let trained;
            (at, trained) = read_map(body, at, contents.map_compact(), map)?;
            // The map's trained fields must fit the target's storage: checked before anything
            // is written.
            if let Sink::Models(m) = &target
                && trained > m.map.usage().capacity
            {
                return Err(ParamsError::PoolTooSmall {
                    fields: trained,
                    capacity: m.map.usage().capacity,
                });
            }
        }
        if at != body.len() {
            return Err(ParamsError::Malformed);
        }
    }
    Ok(Loaded {
        contents,
        trials: header.trials,
        oscillator,
    })
}

#[cfg(test)]
mod tests;
