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
//!               trained flag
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
use crate::learner::{LearnerConfig, MAP_FIELDS, Models, Policy, STATE_FIELDS};
use crate::oscillator::OscillatorState;
use crate::rfwr::{Field, Rfwr, RfwrConfig};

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

    /// From the flag byte, if it is a combination this format defines (the policy always).
    pub const fn from_bits(bits: u8) -> Option<Contents> {
        match bits {
            1 | 3 | 7 => Some(Contents(bits)),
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

    /// Whether the Poincaré map is included.
    pub const fn has_map(self) -> bool {
        self.0 & 4 != 0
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
    /// A value is NaN or infinite, or the oscillator state is invalid.
    InvalidValue,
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

fn sections_len(contents: Contents) -> usize {
    POLICY_LEN
        + if contents.has_value() { VALUE_LEN } else { 0 }
        + if contents.has_map() { MAP_LEN } else { 0 }
}

/// The size of a blob with `contents`, at most (the header's varints may be shorter), bytes.
pub fn max_encoded_len(contents: Contents) -> usize {
    MAGIC.len() + HEADER_MAX + sections_len(contents) + CRC_LEN
}

/// What to save.
#[derive(Clone, Copy)]
pub struct Snapshot<'a> {
    /// The models; only those in `contents` are written.
    pub models: &'a Models,
    /// Which models.
    pub contents: Contents,
    /// The oscillator's state.
    pub oscillator: OscillatorState,
    /// Trials run.
    pub trials: u32,
    /// [`fingerprint`] of the configuration the models were learned with.
    pub fingerprint: u32,
}

fn write_section<const N: usize, const NA: usize, const M: usize, const K: usize>(
    rfwr: &Rfwr<N, NA, M, K>,
    out: &mut [u8],
    mut at: usize,
) -> Result<usize, ParamsError> {
    for field in rfwr.fields() {
        let used = postcard::to_slice(&FieldRef(field), &mut out[at..])
            .map_err(|_| ParamsError::BufferTooSmall { needed: at })?
            .len();
        at += used;
    }
    Ok(at)
}

/// Writes the blob into `out`; returns its length. Allocation-free, for boards and hosts alike.
pub fn encode(snapshot: &Snapshot<'_>, out: &mut [u8]) -> Result<usize, ParamsError> {
    let needed = max_encoded_len(snapshot.contents);
    if out.len() < needed {
        return Err(ParamsError::BufferTooSmall { needed });
    }
    out[..4].copy_from_slice(&MAGIC);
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
    let mut at = 4 + postcard::to_slice(&header, &mut out[4..])
        .map_err(|_| ParamsError::BufferTooSmall { needed })?
        .len();
    at = write_section(&snapshot.models.policy, out, at)?;
    if snapshot.contents.has_value() {
        at = write_section(&snapshot.models.value, out, at)?;
    }
    if snapshot.contents.has_map() {
        at = write_section(&snapshot.models.map, out, at)?;
    }
    let crc = CRC.checksum(&out[..at]);
    out[at..at + CRC_LEN].copy_from_slice(&crc.to_le_bytes());
    Ok(at + CRC_LEN)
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

// Reads (and in the second pass writes) one section; returns the offset after it.
fn read_section<const N: usize, const NA: usize, const M: usize, const K: usize>(
    blob: &[u8],
    at: usize,
    mut sink: Option<&mut Rfwr<N, NA, M, K>>,
) -> Result<usize, ParamsError> {
    let mut rest = &blob[at..];
    for k in 0..K {
        let (FieldOwned(field), tail) = postcard::take_from_bytes::<FieldOwned<NA, M>>(rest)
            .map_err(|e| match e {
                postcard::Error::DeserializeUnexpectedEnd => ParamsError::Malformed,
                postcard::Error::SerdeDeCustom => ParamsError::InvalidValue,
                _ => ParamsError::Malformed,
            })?;
        if let Some(rfwr) = sink.as_deref_mut() {
            rfwr.fields_mut()[k] = field;
        }
        rest = tail;
    }
    Ok(blob.len() - rest.len())
}

/// Checks `blob` against `expected_fingerprint` and, if every check passes, loads it into
/// `target`. On any error nothing in `target` has changed.
pub fn decode(
    blob: &[u8],
    expected_fingerprint: u32,
    mut target: Target<'_>,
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
    if let Some(c) = contents {
        let expected = header_len + sections_len(c) + CRC_LEN;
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
    let expected = header_len + sections_len(contents) + CRC_LEN;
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
    if matches!(target, Target::Models(_)) && !contents.has_map() {
        // Loading models to learn on needs them all; a policy-only blob goes to Target::Policy.
        return Err(ParamsError::MissingModel("Poincaré map and value function"));
    }

    // Pass 1 checks every field; pass 2 writes. Only a blob that passed pass 1 is written.
    for write in [false, true] {
        if write && matches!(target, Target::None) {
            break;
        }
        let body = &blob[..blob.len() - CRC_LEN];
        let (policy, models) = match (&mut target, write) {
            (Target::Policy(p), true) => (Some(&mut **p), None),
            (Target::Models(m), true) => (None, Some(&mut **m)),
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
            at = read_section(body, at, map)?;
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
mod tests {
    use super::*;
    use crate::learner::{FootPlacement, Learner, TrialEnd, state};
    use proptest::prelude::*;
    use std::boxed::Box;
    use std::vec;
    use std::vec::Vec;

    fn trained_learner() -> Learner<Box<Models>> {
        let mut l = Learner::new(LearnerConfig::default(), bytemuck::zeroed_box()).unwrap();
        for trial in 0..5 {
            l.start_trial();
            let mut x = state(0.02 * trial as f32 - 0.04, -0.3);
            for _ in 0..8 {
                let d = l.section(x, Some(0.1));
                x = state(0.5 * x[0] + 0.05 * d.theta_act_rad, 0.8 * x[1] - 0.05);
            }
            l.end_trial(TrialEnd::Fell { reward: -1.0 });
        }
        l
    }

    fn fp() -> u32 {
        fingerprint(&ControllerConfig::five_link(), &LearnerConfig::default())
    }

    fn osc() -> OscillatorState {
        OscillatorState {
            phase_rad: 1.0,
            omega_hat_rad_s: 8.3,
            phi_bar_rad: [3.1, 0.1],
        }
    }

    fn encode_vec(models: &Models, contents: Contents) -> Vec<u8> {
        let mut buf = vec![0u8; max_encoded_len(contents)];
        let n = encode(
            &Snapshot {
                models,
                contents,
                oscillator: osc(),
                trials: 5,
                fingerprint: fp(),
            },
            &mut buf,
        )
        .unwrap();
        buf.truncate(n);
        buf
    }

    fn fields_equal<const N: usize, const NA: usize, const M: usize, const K: usize>(
        a: &Rfwr<N, NA, M, K>,
        b: &Rfwr<N, NA, M, K>,
    ) -> bool {
        // Bit equality: the round trip must be exact.
        a.fields().iter().zip(b.fields()).all(|(x, y)| {
            x.trained == y.trained
                && x.w
                    .iter()
                    .zip(y.w.iter())
                    .all(|(p, q)| p.to_bits() == q.to_bits())
                && x.p
                    .iter()
                    .zip(y.p.iter())
                    .all(|(p, q)| p.to_bits() == q.to_bits())
        })
    }

    #[test]
    fn a_full_blob_round_trips_exactly() {
        let l = trained_learner();
        let blob = encode_vec(l.models(), Contents::ALL);
        let mut fresh = Models::new_boxed(&LearnerConfig::default()).unwrap();
        let loaded = decode(&blob, fp(), Target::Models(&mut fresh)).unwrap();
        assert_eq!(loaded.trials, 5);
        assert_eq!(loaded.oscillator, osc());
        assert_eq!(loaded.contents, Contents::ALL);
        assert!(fields_equal(&l.models().policy, &fresh.policy));
        assert!(fields_equal(&l.models().value, &fresh.value));
        assert!(fields_equal(&l.models().map, &fresh.map));
        assert!(
            l.models().map.trained_count() > 0,
            "the test must carry learned fields"
        );
        // Predictions agree bit for bit.
        let x = state(0.01, -0.3);
        assert_eq!(
            l.models().policy.predict(&x)[0].to_bits(),
            fresh.policy.predict(&x)[0].to_bits()
        );
    }

    #[test]
    fn a_policy_blob_loads_into_a_policy_only_target() {
        let l = trained_learner();
        let blob = encode_vec(l.models(), Contents::POLICY);
        assert!(blob.len() < 20_000, "policy blob {} bytes", blob.len());
        let mut policy = Policy::new(LearnerConfig::default().state_grid).unwrap();
        decode(&blob, fp(), Target::Policy(&mut policy)).unwrap();
        assert!(fields_equal(&l.models().policy, &policy));
        // A full blob feeds a policy-only target too.
        let full = encode_vec(l.models(), Contents::ALL);
        let mut policy2 = Policy::new(LearnerConfig::default().state_grid).unwrap();
        decode(&full, fp(), Target::Policy(&mut policy2)).unwrap();
        assert!(fields_equal(&l.models().policy, &policy2));
        // A policy-only blob cannot restart learning.
        let mut models = Models::new_boxed(&LearnerConfig::default()).unwrap();
        assert_eq!(
            decode(&blob, fp(), Target::Models(&mut models)).err(),
            Some(ParamsError::MissingModel("Poincaré map and value function"))
        );
    }

    #[test]
    fn a_blob_for_another_configuration_is_refused() {
        let l = trained_learner();
        let blob = encode_vec(l.models(), Contents::POLICY);
        let other = fingerprint(&ControllerConfig::three_link(), &LearnerConfig::default());
        assert_ne!(other, fp());
        let mut policy = Policy::new(LearnerConfig::default().state_grid).unwrap();
        let before = policy.clone();
        assert_eq!(
            decode(&blob, other, Target::Policy(&mut policy)).err(),
            Some(ParamsError::FingerprintMismatch {
                blob: fp(),
                expected: other
            })
        );
        assert!(fields_equal(&before, &policy));
        let mut grid = LearnerConfig::default();
        grid.state_grid.metric_diag[0] = 2000.0;
        assert_ne!(fingerprint(&ControllerConfig::five_link(), &grid), fp());
        // Learned at other servo gains: the same robot, another Poincaré map.
        let mut stiffer = ControllerConfig::five_link();
        stiffer.servo = stiffer.servo.with_gains_scaled(5.0);
        assert_ne!(fingerprint(&stiffer, &LearnerConfig::default()), fp());
        // Learned under other torque limits: they bind at push-off and shape the map too.
        let mut limited = ControllerConfig::five_link();
        limited.servo.torque_limit_nm = [1.0; 4];
        assert_ne!(fingerprint(&limited, &LearnerConfig::default()), fp());
    }

    #[test]
    fn a_non_finite_value_is_refused_even_with_a_valid_crc() {
        let mut l = trained_learner();
        l.models_mut().policy.fields_mut()[399].w[(0, 0)] = f32::NAN;
        let blob = encode_vec(l.models(), Contents::POLICY);
        let mut policy = Policy::new(LearnerConfig::default().state_grid).unwrap();
        let before = policy.clone();
        assert_eq!(
            decode(&blob, fp(), Target::Policy(&mut policy)).err(),
            Some(ParamsError::InvalidValue)
        );
        // The first 399 fields were valid, yet nothing was written.
        assert!(fields_equal(&before, &policy));
    }

    fn policy_blob() -> Vec<u8> {
        use std::sync::OnceLock;
        static BLOB: OnceLock<Vec<u8>> = OnceLock::new();
        BLOB.get_or_init(|| encode_vec(trained_learner().models(), Contents::POLICY))
            .clone()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn every_single_byte_corruption_is_refused(pos in 0usize..POLICY_LEN + 40, flip in 1u8..=255) {
            let mut blob = policy_blob();
            let pos = pos % blob.len();
            blob[pos] ^= flip;
            let mut policy = Policy::new(LearnerConfig::default().state_grid).unwrap();
            let before = policy.clone();
            prop_assert!(decode(&blob, fp(), Target::Policy(&mut policy)).is_err());
            prop_assert!(fields_equal(&before, &policy));
        }

        #[test]
        fn every_truncation_is_refused(len in 0usize..POLICY_LEN + 40) {
            let blob = policy_blob();
            let len = len % blob.len();
            let mut policy = Policy::new(LearnerConfig::default().state_grid).unwrap();
            let before = policy.clone();
            prop_assert!(decode(&blob[..len], fp(), Target::Policy(&mut policy)).is_err());
            prop_assert!(fields_equal(&before, &policy));
        }
    }

    #[test]
    fn every_truncation_and_every_byte_flip_of_a_small_region_is_refused() {
        // Exhaustive over the framing: magic, header and the first field, and the CRC.
        let blob = policy_blob();
        let n = blob.len();
        for len in 0..n {
            assert!(
                decode(&blob[..len], fp(), Target::None).is_err(),
                "len {len}"
            );
        }
        for pos in (0..80).chain(n - 8..n) {
            for flip in [0x01u8, 0x80, 0xff] {
                let mut b = blob.clone();
                b[pos] ^= flip;
                assert!(
                    decode(&b, fp(), Target::None).is_err(),
                    "pos {pos} flip {flip}"
                );
            }
        }
        assert!(decode(&blob, fp(), Target::None).is_ok());
        let mut longer = blob.clone();
        longer.push(0);
        assert!(decode(&longer, fp(), Target::None).is_err());
    }

    #[test]
    fn errors_say_what_is_wrong() {
        let blob = policy_blob();
        assert_eq!(
            decode(&blob[..100], fp(), Target::None).err(),
            Some(ParamsError::Truncated {
                len: 100,
                needed: blob.len()
            })
        );
        let mut bad = blob.clone();
        bad[0] = b'X';
        assert_eq!(
            decode(&bad, fp(), Target::None).err(),
            Some(ParamsError::BadMagic)
        );
        let mut bad = blob.clone();
        let mid = bad.len() / 2;
        bad[mid] ^= 0x10;
        assert!(matches!(
            decode(&bad, fp(), Target::None).err(),
            Some(ParamsError::ChecksumMismatch { .. })
        ));
        let msg = std::format!(
            "{}",
            ParamsError::FingerprintMismatch {
                blob: 1,
                expected: 2
            }
        );
        assert!(msg.contains("another configuration"), "{msg}");
    }
}
