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

#[test]
fn a_compact_map_round_trips_between_dense_and_sparse_maps() {
    use crate::learner::SparseModels;
    let l = trained_learner();
    let trained = l.models().map.trained_count();
    assert!(trained > 0);
    let compact = encode_vec(l.models(), Contents::ALL_COMPACT);
    assert_eq!(
        compact.len(),
        encode_vec(l.models(), Contents::POLICY_VALUE).len() + 2 + 99 * trained
    );
    // Streamed in pieces: the same bytes.
    let mut streamed = Vec::new();
    let snapshot = Snapshot {
        models: l.models(),
        contents: Contents::ALL_COMPACT,
        oscillator: osc(),
        trials: 5,
        fingerprint: fp(),
    };
    let n = encode_into(&snapshot, |b: &[u8]| {
        streamed.extend_from_slice(b);
        Ok::<(), ParamsError>(())
    })
    .unwrap();
    assert_eq!((n, &streamed), (compact.len(), &compact));
    // Into a dense map: the same fields, bit for bit.
    let mut dense = Models::new_boxed(&LearnerConfig::default()).unwrap();
    decode(&compact, fp(), Target::Models(&mut dense)).unwrap();
    assert!(fields_equal(&dense.map, &l.models().map));
    // Into a sparse map, from the compact blob and from the full one; it saves what the dense
    // map saves.
    let full = encode_vec(l.models(), Contents::ALL);
    for blob in [&compact, &full] {
        let mut sparse = SparseModels::<2000>::boxed(&LearnerConfig::default()).unwrap();
        decode_models(blob, fp(), &mut *sparse).unwrap();
        assert_eq!(sparse.map.trained_count(), trained);
        let mut out = vec![0u8; max_encoded_len(Contents::ALL_COMPACT)];
        let n = encode(
            &Snapshot {
                models: &*sparse,
                contents: Contents::ALL_COMPACT,
                oscillator: osc(),
                trials: 5,
                fingerprint: fp(),
            },
            &mut out,
        )
        .unwrap();
        assert_eq!(&out[..n], &compact[..]);
    }
    // A pool too small is refused before anything is written.
    let mut small = SparseModels::<4>::boxed(&LearnerConfig::default()).unwrap();
    assert_eq!(
        decode_models(&compact, fp(), &mut *small).err(),
        Some(ParamsError::PoolTooSmall {
            fields: trained,
            capacity: 4
        })
    );
    assert_eq!(small.map.trained_count(), 0);
    assert_eq!(small.policy.trained_count(), 0);
    // Every truncation and every single-bit flip of the compact blob is refused, never a panic.
    for len in [0, 10, compact.len() / 2, compact.len() - 1] {
        assert!(decode(&compact[..len], fp(), Target::None).is_err());
    }
    for i in (0..compact.len()).step_by(97) {
        let mut bad = compact.clone();
        bad[i] ^= 0x10;
        assert!(decode_models(&bad, fp(), &mut *small).is_err());
    }
}

#[test]
fn a_map_field_with_an_asymmetric_p_loads_into_a_dense_map_and_is_refused_by_a_sparse_one() {
    use crate::learner::SparseModels;
    let l = trained_learner();
    let mut models = Models::new_boxed(&LearnerConfig::default()).unwrap();
    decode(
        &encode_vec(l.models(), Contents::ALL),
        fp(),
        Target::Models(&mut models),
    )
    .unwrap();
    let k = (0..MAP_FIELDS)
        .find(|&k| models.map.fields()[k].trained)
        .unwrap();
    // One bit off in P's lower triangle: no RFWR update leaves such a P.
    let p = &mut models.map.fields_mut()[k].p;
    p[(3, 1)] = f32::from_bits(p[(3, 1)].to_bits() ^ 1);
    let blob = encode_vec(&models, Contents::ALL_COMPACT);
    let mut dense = Models::new_boxed(&LearnerConfig::default()).unwrap();
    decode(&blob, fp(), Target::Models(&mut dense)).unwrap();
    assert!(fields_equal(&dense.map, &models.map));
    // The sparse map keeps P's upper triangle only: refused before anything is written.
    let mut sparse = SparseModels::<2000>::boxed(&LearnerConfig::default()).unwrap();
    assert_eq!(
        decode_models(&blob, fp(), &mut *sparse).err(),
        Some(ParamsError::InvalidValue)
    );
    assert_eq!(sparse.map.trained_count(), 0);
    assert_eq!(sparse.value.trained_count(), 0);
    assert_eq!(sparse.policy.trained_count(), 0);
}
