//! The sparse storage against the dense one: bit for bit while the pool lasts, and an
//! independent account of what a full pool skips.
use super::*;
use nalgebra::{Vector1, Vector2, Vector3};
use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::boxed::Box;
use std::collections::BTreeSet;
use std::vec::Vec;

type Map = Rfwr<3, 4, 2, 8000>;
type SparseMap<const P: usize> = SparseRfwr<3, 4, 2, 8000, P, 10>;

fn rng(seed: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(seed)
}

fn uniform(rng: &mut Xoshiro256PlusPlus, lo: f32, hi: f32) -> f32 {
    let u = (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
    lo + (hi - lo) * u
}

// A point of the grid's box widened by `margin` of each span: some fall outside the grid.
fn point<const N: usize>(
    rng: &mut Xoshiro256PlusPlus,
    config: &RfwrConfig<N>,
    margin: f32,
) -> SVector<f32, N> {
    SVector::from_fn(|i, _| {
        let a = &config.axes[i];
        let span = a.max - a.min;
        uniform(rng, a.min - margin * span, a.max + margin * span)
    })
}

fn bits<const R: usize, const C: usize>(m: &SMatrix<f32, R, C>) -> Vec<u32> {
    m.iter().map(|v| v.to_bits()).collect()
}

fn field_bits<const NA: usize, const M: usize>(f: &Field<NA, M>) -> Vec<u32> {
    let mut v = bits(&f.w);
    v.extend(bits(&f.p));
    v
}

// Every output of the two approximators at x, as bits: eq. (16) checked and not, with the
// Jacobian, and the full scan.
fn outputs<const N: usize, const NA: usize, const M: usize, S: FieldStorage<NA, M>>(
    model: &RfwrWith<N, NA, M, S>,
    x: &SVector<f32, N>,
) -> Vec<u32> {
    let mut v = Vec::new();
    match model.predict_checked(x) {
        Some(y) => v.extend(bits(&y)),
        None => v.push(0xdead),
    }
    let (y, j) = model.predict_with_jacobian(x);
    v.extend(bits(&y));
    v.extend(bits(&j));
    v.extend(bits(&model.predict_full_scan(x)));
    v
}

// The trained fields of both, compared field by field over the whole grid.
fn assert_same_fields<const N: usize, const NA: usize, const M: usize, const K: usize, S>(
    dense: &Rfwr<N, NA, M, K>,
    sparse: &RfwrWith<N, NA, M, S>,
) where
    S: FieldStorage<NA, M>,
{
    for k in 0..K {
        let d = dense.fields()[k];
        match sparse.trained_field(k) {
            Some(s) => {
                assert!(d.trained, "field {k} trained in the sparse map only");
                assert_eq!(field_bits(&s), field_bits(&d), "field {k}");
            }
            None => assert!(!d.trained, "field {k} trained in the dense map only"),
        }
    }
    assert_eq!(sparse.trained_count(), dense.trained_count());
}

#[test]
fn the_sparse_map_equals_the_dense_map_bit_for_bit_while_its_pool_lasts() {
    let config = RfwrConfig::paper_poincare_map();
    let mut dense: Box<Map> = bytemuck::zeroed_box();
    dense.reset(config).unwrap();
    let mut sparse: Box<SparseMap<3000>> = bytemuck::zeroed_box();
    sparse.reset(config).unwrap();
    let mut r = rng(17);
    // Before any update a never-stored field predicts as the dense map's untrained one.
    for _ in 0..50 {
        let x = point(&mut r, &config, 0.1);
        assert_eq!(outputs(&*sparse, &x), outputs(&*dense, &x));
    }
    for n in 0..600 {
        // Samples crowd a band of the grid, as walking does, with some far outside it.
        let x = Vector3::new(
            uniform(&mut r, -0.05, 0.08),
            uniform(&mut r, -0.6, -0.1),
            uniform(&mut r, -0.3, 0.3),
        );
        let y = Vector2::new(uniform(&mut r, -1.0, 1.0), uniform(&mut r, -2.0, 2.0));
        if n % 3 == 0 {
            assert_eq!(sparse.update(&x, &y), dense.update(&x, &y));
        } else {
            // Deferred slices, as the learner spreads an update over ticks.
            let take = 1 + (r.next_u32() % 20) as usize;
            let mut slice = FieldSlice { skip: 0, take };
            loop {
                let a = sparse.update_slice(&x, &y, slice);
                let b = dense.update_slice(&x, &y, slice);
                assert_eq!(a, b, "sample {n}");
                assert_eq!(a.fields_unstored, 0);
                if !slice.has_more(a.fields_active) {
                    break;
                }
                slice.skip += take;
            }
        }
        let probe = point(&mut r, &config, 0.05);
        assert_eq!(outputs(&*sparse, &probe), outputs(&*dense, &probe));
        assert_eq!(outputs(&*sparse, &x), outputs(&*dense, &x));
    }
    assert_same_fields(&dense, &*sparse);
    let usage = sparse.usage();
    assert!(usage.stored > 500 && !usage.is_full(), "{usage:?}");
    assert_eq!(usage.unstored_updates, 0);
    assert_eq!(dense.usage().capacity, 8000);
    // Non-finite samples and far points: nothing stored, as nothing changes in the dense map.
    let far = Vector3::new(5.0, 0.0, 0.0);
    assert_eq!(
        sparse.update(&far, &Vector2::new(1.0, 1.0)),
        dense.update(&far, &Vector2::new(1.0, 1.0))
    );
    let nan = Vector3::new(f32::NAN, 0.0, 0.0);
    assert_eq!(
        sparse.update(&nan, &Vector2::new(1.0, 1.0)),
        dense.update(&nan, &Vector2::new(1.0, 1.0))
    );
    assert_eq!(sparse.usage(), usage);
    // Reset forgets, in both.
    sparse.reset(config).unwrap();
    assert_eq!(sparse.usage().stored, 0);
    assert!(sparse.storage().stored().next().is_none());
}

#[test]
fn a_full_pool_trains_no_new_field_and_counts_each_update_it_skips() {
    // A 6 × 5 grid; the pool holds 7 of its 30 fields.
    const P: usize = 7;
    let mut config = RfwrConfig::paper_state_space();
    config.axes[0].count = 6;
    config.axes[1].count = 5;
    config.metric_diag = config.axes.map(|a| 1.0 / (a.spacing() * a.spacing()));
    let mut sparse = SparseRfwr::<2, 3, 1, 30, P, 6>::new(config).unwrap();
    // The expectation, from the dense map alone: the first P fields an update reaches (in the
    // order the neighbourhood visits them) are the pool's; every other field's update is
    // skipped, so after each dense update those fields are put back to untrained.
    let mut reference = Rfwr::<2, 3, 1, 30>::new(config).unwrap();
    let mut pooled = BTreeSet::new();
    let mut skipped_total = 0u32;
    let mut r = rng(23);
    for n in 0..300 {
        let x = point(&mut r, &config, 0.05);
        let y = Vector1::new(uniform(&mut r, -1.0, 1.0));
        let mut skipped = 0;
        reference.for_each_active(&x, |k, _| {
            if !pooled.contains(&k) && pooled.len() < P {
                pooled.insert(k);
            }
            if !pooled.contains(&k) {
                skipped += 1;
            }
        });
        let want = reference.update(&x, &y);
        assert_eq!(want.fields_rejected, 0);
        for (k, field) in reference.fields_mut().iter_mut().enumerate() {
            if !pooled.contains(&k) {
                *field = Field::zeroed();
            }
        }
        skipped_total += skipped as u32;
        let got = sparse.update(&x, &y);
        assert_eq!(got.fields_unstored, skipped, "sample {n}");
        assert_eq!(
            got.fields_updated,
            want.fields_updated - skipped,
            "sample {n}"
        );
        assert_eq!(got.fields_active, want.fields_active);
        assert_eq!(got.activation_sum.to_bits(), want.activation_sum.to_bits());
        let probe = point(&mut r, &config, 0.05);
        assert_eq!(outputs(&sparse, &probe), outputs(&reference, &probe));
    }
    assert_same_fields(&reference, &sparse);
    let usage = sparse.usage();
    assert_eq!(
        usage,
        PoolUsage {
            stored: P,
            capacity: P,
            unstored_updates: skipped_total
        }
    );
    assert!(usage.is_full() && skipped_total > 1000, "{usage:?}");
    let stored: BTreeSet<usize> = sparse.storage().stored().map(|(k, _)| k).collect();
    assert_eq!(stored, pooled);
}

#[test]
fn stored_fields_load_into_either_storage_and_predict_alike() {
    let config = RfwrConfig::paper_state_space();
    let mut dense = Rfwr::<2, 3, 1, 400>::new(config).unwrap();
    let mut r = rng(31);
    for _ in 0..300 {
        let x = Vector2::new(uniform(&mut r, -0.1, 0.1), uniform(&mut r, -0.6, 0.0));
        dense.update(&x, &Vector1::new(x[0] * 3.0 - x[1]));
    }
    let trained = dense.trained_count();
    assert!(trained > 50 && trained < 200, "{trained}");
    // Loading the dense map's fields, untrained ones included, stores the trained ones only.
    let mut sparse = SparseRfwr::<2, 3, 1, 400, 200, 6>::new(config).unwrap();
    for (k, field) in dense.fields().iter().enumerate() {
        sparse.store_field(k, field).unwrap();
    }
    assert_eq!(sparse.usage().stored, trained);
    for _ in 0..200 {
        let x = point(&mut r, &config, 0.1);
        assert_eq!(outputs(&sparse, &x), outputs(&dense, &x));
    }
    assert_same_fields(&dense, &sparse);
    // Untraining a stored field frees its slot; the others keep theirs.
    let (k0, _) = sparse.storage().stored().next().unwrap();
    sparse.store_field(k0, &Field::zeroed()).unwrap();
    dense.fields_mut()[k0] = Field::zeroed();
    assert_same_fields(&dense, &sparse);
    assert_eq!(sparse.usage().stored, trained - 1);
    // Too small a pool refuses the field that does not fit, and says so.
    let mut small = SparseRfwr::<2, 3, 1, 400, 10, 6>::new(config).unwrap();
    let results: Vec<_> = dense
        .fields()
        .iter()
        .enumerate()
        .map(|(k, field)| small.store_field(k, field))
        .collect();
    assert_eq!(
        results
            .iter()
            .filter(|r| **r == Err(StoreError::NoRoom))
            .count(),
        trained - 1 - 10
    );
    assert_eq!(
        small.store_field(400, &dense.fields()[k0]),
        Err(StoreError::OutOfGrid)
    );
}

#[test]
fn a_zeroed_sparse_map_is_unconfigured_and_its_bytes_are_stated() {
    let mut sparse: Box<SparseMap<2500>> = bytemuck::zeroed_box();
    let x = Vector3::new(0.0, -0.3, 0.1);
    assert!(!sparse.is_configured());
    assert_eq!(sparse.predict_checked(&x), None);
    assert_eq!(
        sparse.update(&x, &Vector2::new(1.0, 0.0)).status,
        UpdateStatus::NotConfigured
    );
    assert_eq!(sparse.usage().stored, 0);
    // The doc's figure: 2·K + P·(2 + 72) bytes and a few words; a pool field is w (8 values)
    // and P's upper triangle (10), against a whole field's 100 bytes.
    assert_eq!(core::mem::size_of::<Field<4, 2>>(), 100);
    assert_eq!(SparseFields::<4, 2, 8000, 2500, 10>::FIELD_BYTES, 72);
    let bytes = SparseFields::<4, 2, 8000, 2500, 10>::BYTES;
    assert!((16_000 + 74 * 2500..=16_000 + 74 * 2500 + 16).contains(&bytes));
    sparse.reset(RfwrConfig::paper_poincare_map()).unwrap();
    assert_eq!(
        sparse.update(&x, &Vector2::new(1.0, 0.0)).status,
        UpdateStatus::Updated
    );
}

#[test]
fn every_update_leaves_p_symmetric_to_the_bit_so_its_upper_triangle_is_all_of_it() {
    // The dense map keeps P whole: after updates of every kind (deferred slices, far and
    // clustered samples, the anti-windup's rescaling with λ < 1) each trained field's P equals
    // its transpose bit for bit, which is what lets the pool keep the upper triangle only.
    let config = RfwrConfig::paper_poincare_map();
    let mut dense: Box<Map> = bytemuck::zeroed_box();
    dense.reset(config).unwrap();
    let mut r = rng(41);
    for _ in 0..400 {
        let x = point(&mut r, &config, 0.05);
        let y = Vector2::new(uniform(&mut r, -1.0, 1.0), uniform(&mut r, -2.0, 2.0));
        dense.update(&x, &y);
    }
    let mut trained = 0;
    for field in dense.fields().iter().filter(|f| f.trained) {
        trained += 1;
        assert_eq!(bits(&field.p), bits(&field.p.transpose()));
    }
    assert!(trained > 1000, "{trained}");
}

#[test]
fn a_stored_field_comes_back_bit_for_bit_and_an_asymmetric_p_is_refused() {
    let config = RfwrConfig::paper_poincare_map();
    let mut sparse: Box<SparseMap<20>> = bytemuck::zeroed_box();
    sparse.reset(config).unwrap();
    let mut r = rng(43);
    let mut field = Field::<4, 2>::zeroed();
    field.trained = true;
    field.w = SMatrix::from_fn(|_, _| uniform(&mut r, -1.0, 1.0));
    let a = SMatrix::<f32, 4, 4>::from_fn(|_, _| uniform(&mut r, -1.0, 1.0));
    // Symmetric by construction, with a negative zero and a subnormal to keep.
    field.p = (a + a.transpose()) * 0.5;
    field.p[(0, 3)] = -0.0;
    field.p[(3, 0)] = -0.0;
    field.p[(1, 2)] = f32::MIN_POSITIVE / 4.0;
    field.p[(2, 1)] = f32::MIN_POSITIVE / 4.0;
    sparse.store_field(7, &field).unwrap();
    let back = sparse.trained_field(7).unwrap();
    assert_eq!(field_bits(&back), field_bits(&field));
    assert_eq!(back, field);
    assert_eq!(sparse.storage().stored().next(), Some((7, field)));
    // One bit off in the lower triangle: refused, nothing changed, stored or not.
    let mut skew = field;
    skew.p[(3, 1)] = f32::from_bits(skew.p[(3, 1)].to_bits() ^ 1);
    assert_eq!(sparse.store_field(7, &skew), Err(StoreError::AsymmetricP));
    assert_eq!(sparse.store_field(8, &skew), Err(StoreError::AsymmetricP));
    assert_eq!(sparse.trained_field(7), Some(field));
    assert_eq!(sparse.trained_field(8), None);
    assert_eq!(sparse.usage().stored, 1);
    let message = std::format!("{}", StoreError::AsymmetricP);
    assert!(message.contains("not symmetric") && message.contains("symmetrise"));
    // An untrained field's P is never read: any bytes untrain the field.
    skew.trained = false;
    assert_eq!(sparse.store_field(7, &skew), Ok(()));
    assert_eq!(sparse.usage().stored, 0);
    // The dense storage keeps whatever it is given.
    let mut dense: Box<Map> = bytemuck::zeroed_box();
    skew.trained = true;
    assert_eq!(dense.store_field(7, &skew), Ok(()));
    assert_eq!(dense.trained_field(7), Some(skew));
}
