use super::*;
use nalgebra::{Vector1, Vector2, Vector3};
use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::boxed::Box;
use std::vec::Vec;

type Map = Rfwr<3, 4, 2, 8000>;
type StateFn = Rfwr<2, 3, 1, 400>;

fn rng(seed: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(seed)
}

fn uniform(rng: &mut Xoshiro256PlusPlus, lo: f32, hi: f32) -> f32 {
    let u = (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
    lo + (hi - lo) * u
}

// A point drawn uniformly from the grid's box widened by `margin` of each axis' span.
fn random_point<const N: usize>(
    rng: &mut Xoshiro256PlusPlus,
    config: &RfwrConfig<N>,
    margin: f32,
) -> SVector<f32, N> {
    SVector::from_fn(|i, _| {
        let axis = &config.axes[i];
        let span = axis.max - axis.min;
        uniform(rng, axis.min - margin * span, axis.max + margin * span)
    })
}

// A grid over `ranges` whose metric makes one grid step one standard deviation.
fn unit_step_config<const N: usize>(ranges: [(f32, f32, usize); N]) -> RfwrConfig<N> {
    let axes = ranges.map(|(min, max, count)| GridAxis { min, max, count });
    let metric_diag = axes.map(|a| {
        let h = a.spacing();
        1.0 / (h * h)
    });
    RfwrConfig {
        axes,
        metric_diag,
        forgetting: PAPER_FORGETTING,
        p_init: DEFAULT_P_INIT,
        min_activation: DEFAULT_MIN_ACTIVATION,
    }
}

fn sin_cos(x: &Vector2<f32>) -> f32 {
    use core::f32::consts::PI;
    libm::sinf(PI * x[0] / 0.2) * libm::cosf(PI * x[1] / 1.0)
}

// A smooth two-output function of (d, ḋ, θ) over the map's ranges.
fn map_like(x: &Vector3<f32>) -> Vector2<f32> {
    Vector2::new(
        0.5 * x[0] + 0.05 * libm::sinf(4.0 * x[1]) + 0.03 * x[2] * x[2],
        libm::cosf(8.0 * x[0]) * x[1] + 0.4 * libm::sinf(2.0 * x[2]),
    )
}

fn trained_state_fn(samples: usize, seed: u64) -> StateFn {
    let mut model = StateFn::new(RfwrConfig::paper_state_space()).unwrap();
    let mut r = rng(seed);
    for _ in 0..samples {
        let x = random_point(&mut r, model.config(), 0.0);
        model.update(&x, &Vector1::new(sin_cos(&x)));
    }
    model
}

fn trained_map(samples: usize, seed: u64) -> Box<Map> {
    let mut map: Box<Map> = bytemuck::zeroed_box();
    map.reset(RfwrConfig::paper_poincare_map()).unwrap();
    let mut r = rng(seed);
    for _ in 0..samples {
        let x = random_point(&mut r, map.config(), 0.0);
        map.update(&x, &map_like(&x));
    }
    map
}

/// Independent f64 evaluation of eq. (16) from the configuration and the stored weights,
/// with centres at `min + i (max − min)/(count − 1)` and row-major field numbering.
struct Reference {
    value: Vec<f64>,
    active: Vec<(usize, f64)>,
}

fn reference<const N: usize, const NA: usize, const M: usize, const K: usize>(
    model: &Rfwr<N, NA, M, K>,
    x: &[f64; N],
) -> Reference {
    let config = model.config();
    let cutoff = f64::from(config.min_activation);
    let mut sum_a = 0.0;
    let mut sum_ah = [0.0f64; M];
    let mut active = Vec::new();
    for k in 0..K {
        let mut rest = k;
        let mut delta = [0.0f64; N];
        let mut q = 0.0;
        for i in (0..N).rev() {
            let axis = &config.axes[i];
            let index = rest % axis.count;
            rest /= axis.count;
            let (min, max) = (f64::from(axis.min), f64::from(axis.max));
            let centre = min + index as f64 * (max - min) / (axis.count - 1) as f64;
            delta[i] = x[i] - centre;
            q += f64::from(config.metric_diag[i]) * delta[i] * delta[i];
        }
        let a = (-0.5 * q).exp();
        if a < cutoff {
            continue;
        }
        active.push((k, a));
        sum_a += a;
        let field = &model.fields()[k];
        if field.trained {
            for (m, acc) in sum_ah.iter_mut().enumerate() {
                let mut h = f64::from(field.w[(N, m)]);
                for (i, d) in delta.iter().enumerate() {
                    h += f64::from(field.w[(i, m)]) * d;
                }
                *acc += a * h;
            }
        }
    }
    let value = if sum_a > 0.0 {
        sum_ah.iter().map(|v| v / sum_a).collect()
    } else {
        std::vec![0.0; M]
    };
    Reference { value, active }
}

fn to_f64<const N: usize>(x: &SVector<f32, N>) -> [f64; N] {
    core::array::from_fn(|i| f64::from(x[i]))
}

// Single field: the f64 batch solution of the (exponentially) weighted normal equations
// (λⁿ P₀⁻¹ + Σ λ^(n−i) a_i x̃x̃ᵀ) w = Σ λ^(n−i) a_i x̃ yᵀ, with `weight(a)` the sample weight.
fn batch_solution(
    samples: &[(Vector2<f32>, Vector2<f32>)],
    centre: &Vector2<f32>,
    config: &RfwrConfig<2>,
    weight: impl Fn(f64) -> f64,
) -> (SMatrix<f64, 3, 2>, SMatrix<f64, 3, 3>) {
    let lambda = f64::from(config.forgetting);
    let n = samples.len() as i32;
    let mut r = SMatrix::<f64, 3, 3>::identity() * (lambda.powi(n) / f64::from(config.p_init));
    let mut b = SMatrix::<f64, 3, 2>::zeros();
    for (i, (x, y)) in samples.iter().enumerate() {
        let d0 = f64::from(x[0]) - f64::from(centre[0]);
        let d1 = f64::from(x[1]) - f64::from(centre[1]);
        let q =
            f64::from(config.metric_diag[0]) * d0 * d0 + f64::from(config.metric_diag[1]) * d1 * d1;
        let a = (-0.5 * q).exp();
        let forget = lambda.powi(n - 1 - i as i32);
        let xt = nalgebra::Vector3::new(d0, d1, 1.0);
        let yt = nalgebra::Vector2::new(f64::from(y[0]), f64::from(y[1]));
        r += xt * xt.transpose() * (forget * weight(a));
        b += xt * yt.transpose() * (forget * weight(a));
    }
    let p = r.try_inverse().unwrap();
    (p * b, p)
}

fn noisy_samples(seed: u64, n: usize, config: &RfwrConfig<2>) -> Vec<(Vector2<f32>, Vector2<f32>)> {
    let mut r = rng(seed);
    (0..n)
        .map(|_| {
            let x = random_point(&mut r, config, 0.0);
            let y = Vector2::new(
                libm::sinf(3.0 * x[0]) + 0.1 * uniform(&mut r, -1.0, 1.0),
                x[0] * x[1] - 2.0 + 0.1 * uniform(&mut r, -1.0, 1.0),
            );
            (x, y)
        })
        .collect()
}

fn max_rel_err<const R: usize, const C: usize>(
    got: &SMatrix<f32, R, C>,
    want: &SMatrix<f64, R, C>,
) -> f64 {
    let scale = want.amax().max(1e-12);
    got.cast::<f64>().zip_map(want, |g, w| (g - w).abs()).amax() / scale
}

#[test]
fn rls_with_unit_forgetting_equals_batch_weighted_least_squares() {
    // 3 × 3 grid over [-1, 1]², one step = σ: every sample is above a 1e-6 cutoff for
    // every field, so each field sees the whole stream. A strong prior (p_init = 10) makes
    // the prior term count; the default one checks f32 cancellation in the first updates.
    for p_init in [10.0, DEFAULT_P_INIT] {
        let mut config = unit_step_config([(-1.0, 1.0, 3), (-1.0, 1.0, 3)]);
        config.forgetting = 1.0;
        config.p_init = p_init;
        config.min_activation = 1e-6;
        let mut model = Rfwr::<2, 3, 2, 9>::new(config).unwrap();
        let samples = noisy_samples(11, 300, &config);
        for (x, y) in &samples {
            assert_eq!(model.update(x, y).fields_updated, 9);
        }
        for k in [0, 4, 8] {
            let centre = model.centre(k).unwrap();
            let (w_batch, p_batch) = batch_solution(&samples, &centre, &config, |a| a);
            let field = &model.fields()[k];
            let w_err = max_rel_err(&field.w, &w_batch);
            let p_err = max_rel_err(&field.p, &p_batch);
            // f32 RLS over 300 steps against an f64 direct solve; measured ≤ 8e-6.
            assert!(
                w_err < 5e-5,
                "p_init {p_init}, field {k}: w rel. error {w_err:e}"
            );
            assert!(
                p_err < 5e-5,
                "p_init {p_init}, field {k}: P rel. error {p_err:e}"
            );
        }
    }
}

#[test]
fn rls_with_forgetting_matches_exponentially_weighted_least_squares() {
    let mut config = unit_step_config([(-1.0, 1.0, 3), (-1.0, 1.0, 3)]);
    config.forgetting = 0.95;
    config.p_init = 10.0;
    config.min_activation = 1e-6;
    let mut model = Rfwr::<2, 3, 2, 9>::new(config).unwrap();
    let samples = noisy_samples(12, 80, &config);
    for (x, y) in &samples {
        model.update(x, y);
    }
    for k in [0, 4, 7] {
        let centre = model.centre(k).unwrap();
        let (w_batch, _) = batch_solution(&samples, &centre, &config, |a| a);
        // What the paper's printed a/λ denominator would amount to: sample weight λ²/a.
        let lambda = f64::from(config.forgetting);
        let (w_printed, _) = batch_solution(&samples, &centre, &config, |a| lambda * lambda / a);
        let field = &model.fields()[k];
        let err = max_rel_err(&field.w, &w_batch);
        let printed_vs_batch = max_rel_err(&w_printed.cast::<f32>(), &w_batch);
        // Measured ≤ 1e-7; the printed form is off by 9e-2 or more.
        assert!(err < 1e-5, "field {k}: w rel. error {err:e}");
        assert!(
            printed_vs_batch > 1e-2,
            "field {k}: the test cannot tell λ/a from a/λ ({printed_vs_batch:e})"
        );
    }
}

#[test]
fn learns_sin_cos_on_the_paper_grid_to_stated_rmse() {
    let model = trained_state_fn(40_000, 21);
    let mut r = rng(22);
    let n = 2000;
    let mut sq = 0.0f64;
    for _ in 0..n {
        let x = random_point(&mut r, model.config(), 0.0);
        let e = f64::from(model.predict(&x)[0] - sin_cos(&x));
        sq += e * e;
    }
    let rmse = (sq / n as f64).sqrt();
    std::println!("sin·cos RMSE on held-out points: {rmse:.4} (amplitude 1)");
    // Measured 0.013 for this seed; the bound leaves margin for other seeds.
    assert!(rmse < 0.02, "RMSE {rmse}");
}

fn check_jacobian_against_central_differences<
    const N: usize,
    const NA: usize,
    const M: usize,
    const K: usize,
>(
    model: &Rfwr<N, NA, M, K>,
    seed: u64,
    points: usize,
) -> usize {
    let mut r = rng(seed);
    let mut checked = 0;
    for _ in 0..points {
        let x = random_point(&mut r, model.config(), 0.05);
        let (y, jac) = model.predict_with_jacobian(&x);
        let here = reference(model, &to_f64(&x));
        if here.active.is_empty() {
            continue;
        }
        for m in 0..M {
            assert!((f64::from(y[m]) - here.value[m]).abs() < 1e-5);
        }
        let mut fd = SMatrix::<f64, M, N>::zeros();
        let mut same_fields = true;
        for i in 0..N {
            let step = 1e-5 * f64::from(model.config().axes[i].spacing());
            let (mut plus, mut minus) = (to_f64(&x), to_f64(&x));
            plus[i] += step;
            minus[i] -= step;
            let (p, q) = (reference(model, &plus), reference(model, &minus));
            let keys = |v: &Reference| v.active.iter().map(|f| f.0).collect::<Vec<_>>();
            same_fields &= keys(&p) == keys(&here) && keys(&q) == keys(&here);
            for m in 0..M {
                fd[(m, i)] = (p.value[m] - q.value[m]) / (2.0 * step);
            }
        }
        // Skip the rare point whose stencil crosses a cutoff (ŷ jumps there).
        if !same_fields {
            continue;
        }
        // Compare in output units per grid step; measured ≤ 1.5e-6 relative.
        for i in 0..N {
            let h = f64::from(model.config().axes[i].spacing());
            for m in 0..M {
                let (got, want) = (f64::from(jac[(m, i)]) * h, fd[(m, i)] * h);
                assert!(
                    (got - want).abs() < 1e-5 + 1e-4 * want.abs(),
                    "x = {x:?}, ∂y{m}/∂x{i}: analytic {got} vs FD {want} per step"
                );
            }
        }
        checked += 1;
    }
    checked
}

#[test]
fn jacobian_matches_central_differences_in_two_and_three_inputs() {
    let state_fn = trained_state_fn(20_000, 31);
    assert!(check_jacobian_against_central_differences(&state_fn, 32, 300) > 250);
    let config = unit_step_config([(-0.2, 0.2, 8), (-1.0, 1.0, 8), (-0.7, 0.7, 8)]);
    let mut map = Rfwr::<3, 4, 2, 512>::new(config).unwrap();
    let mut r = rng(33);
    for _ in 0..20_000 {
        let x = random_point(&mut r, &config, 0.0);
        map.update(&x, &map_like(&x));
    }
    assert!(check_jacobian_against_central_differences(&map, 34, 200) > 150);
}

fn edge_points<const N: usize>(
    config: &RfwrConfig<N>,
    r: &mut Xoshiro256PlusPlus,
    n: usize,
) -> Vec<SVector<f32, N>> {
    let mut points = Vec::new();
    for j in 0..n {
        let mut x = random_point(r, config, 0.0);
        // Pin one axis on, just inside, or just outside an edge, or far beyond it.
        let axis = j % N;
        let a = &config.axes[axis];
        let h = a.spacing();
        let offsets = [
            0.0,
            0.3 * h,
            -0.3 * h,
            -2.0 * h,
            -2.9 * h,
            -3.1 * h,
            -10.0 * h,
        ];
        let off = offsets[(j / N) % offsets.len()];
        x[axis] = if j % 2 == 0 { a.min + off } else { a.max - off };
        points.push(x);
    }
    points
}

fn check_neighbourhood_equals_full_scan<
    const N: usize,
    const NA: usize,
    const M: usize,
    const K: usize,
>(
    model: &Rfwr<N, NA, M, K>,
    seed: u64,
) {
    let mut r = rng(seed);
    let mut points: Vec<_> = (0..500)
        .map(|_| random_point(&mut r, model.config(), 0.3))
        .collect();
    points.extend(edge_points(model.config(), &mut r, 300));
    let mut outside = 0;
    for x in &points {
        let local = model.predict(x);
        let full = model.predict_full_scan(x);
        for m in 0..M {
            assert!(
                (local[m] - full[m]).abs() <= 1e-6,
                "x = {x:?}: neighbourhood {local:?} vs full scan {full:?}"
            );
        }
        let mut count = 0;
        let mut sum_a = 0.0;
        model.for_each_active(x, |_, a| {
            count += 1;
            sum_a += a;
        });
        let reference = reference(model, &to_f64(x));
        assert_eq!(count, reference.active.len(), "x = {x:?}");
        if count == 0 {
            outside += 1;
            assert_eq!(model.predict_checked(x), None);
        }
    }
    // The sample must include points with no field above the cutoff.
    assert!(outside > 10, "only {outside} points outside");
}

#[test]
fn neighbourhood_evaluation_equals_full_scan_inside_at_edges_and_outside() {
    check_neighbourhood_equals_full_scan(&trained_state_fn(5_000, 41), 42);
    check_neighbourhood_equals_full_scan(&*trained_map(5_000, 43), 44);
}

fn check_update_touches_only_active_fields<
    const N: usize,
    const NA: usize,
    const M: usize,
    const K: usize,
>(
    model: &mut Rfwr<N, NA, M, K>,
    target: &SVector<f32, M>,
    seed: u64,
) {
    let mut r = rng(seed);
    let cutoff = f64::from(model.config().min_activation);
    for _ in 0..30 {
        let x = random_point(&mut r, model.config(), 0.1);
        let before = model.fields().to_vec();
        let expected = reference(model, &to_f64(&x)).active;
        let stats = model.update(&x, target);
        let changed: Vec<usize> = (0..K).filter(|&k| model.fields()[k] != before[k]).collect();
        let expected_keys: Vec<usize> = expected.iter().map(|f| f.0).collect();
        // A field exactly on the cutoff could go either way in f32; none is that close here.
        assert!(expected.iter().all(|f| (f.1 - cutoff).abs() > 1e-6));
        assert_eq!(changed, expected_keys, "x = {x:?}");
        assert_eq!(stats.fields_updated, expected.len());
        let sum: f64 = expected.iter().map(|f| f.1).sum();
        assert!((f64::from(stats.activation_sum) - sum).abs() < 1e-5 * sum.max(1.0));
    }
}

#[test]
fn update_changes_exactly_the_fields_above_the_cutoff() {
    let mut state_fn = trained_state_fn(2_000, 51);
    check_update_touches_only_active_fields(&mut state_fn, &Vector1::new(0.5), 52);
    let mut map = trained_map(2_000, 53);
    check_update_touches_only_active_fields(&mut *map, &Vector2::new(0.1, -0.2), 54);
}

#[test]
fn zeroed_instances_predict_zero_and_ignore_updates_until_reset() {
    let mut small: StateFn = Zeroable::zeroed();
    let x = Vector2::new(0.01, 0.2);
    assert!(!small.is_configured());
    assert_eq!(small.predict(&x), Vector1::zeros());
    assert_eq!(small.predict_checked(&x), None);
    assert_eq!(
        small.predict_with_jacobian(&x),
        (Vector1::zeros(), SMatrix::zeros())
    );
    assert_eq!(small.predict_full_scan(&x), Vector1::zeros());
    assert_eq!(small.centre(3), None);
    assert_eq!(small.for_each_active(&x, |_, _| {}), 0);
    let stats = small.update(&x, &Vector1::new(1.0));
    assert_eq!(stats.status, UpdateStatus::NotConfigured);
    assert_eq!(small.trained_count(), 0);
    small.reset(RfwrConfig::paper_state_space()).unwrap();
    assert_eq!(
        small.update(&x, &Vector1::new(1.0)).status,
        UpdateStatus::Updated
    );

    let mut map: Box<Map> = bytemuck::zeroed_box();
    let u = Vector3::new(0.0, 0.1, -0.3);
    assert_eq!(map.predict(&u), Vector2::zeros());
    assert_eq!(
        map.update(&u, &Vector2::new(1.0, 2.0)).status,
        UpdateStatus::NotConfigured
    );
    map.reset(RfwrConfig::paper_poincare_map()).unwrap();
    let stats = map.update(&u, &Vector2::new(1.0, 2.0));
    assert_eq!(stats.status, UpdateStatus::Updated);
    assert_eq!(map.trained_count(), stats.fields_updated);
    // Reset forgets.
    map.reset(RfwrConfig::paper_poincare_map()).unwrap();
    assert_eq!(map.trained_count(), 0);
    assert_eq!(map.predict(&u), Vector2::zeros());
}

#[test]
fn an_update_in_slices_equals_one_update_bit_for_bit() {
    let mut whole: Box<Map> = bytemuck::zeroed_box();
    whole.reset(RfwrConfig::paper_poincare_map()).unwrap();
    let mut sliced: Box<Map> = bytemuck::zeroed_box();
    sliced.reset(RfwrConfig::paper_poincare_map()).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
    let mut unit = || (rng.next_u32() as f32 / u32::MAX as f32) * 2.0 - 1.0;
    for n in 0..40 {
        let x = Vector3::new(0.15 * unit(), 0.8 * unit(), 0.6 * unit());
        let y = Vector2::new(unit(), unit());
        let full = whole.update(&x, &y);
        // Slices of 1 to 17 fields, the sizes rotating with the sample.
        let take = 1 + n % 17;
        let mut slice = FieldSlice { skip: 0, take };
        let mut updated = 0;
        loop {
            let stats = sliced.update_slice(&x, &y, slice);
            assert_eq!(stats.fields_active, full.fields_active);
            updated += stats.fields_updated;
            if !slice.has_more(stats.fields_active) {
                break;
            }
            slice.skip += take;
        }
        assert_eq!(updated, full.fields_updated, "sample {n}");
    }
    for (k, (a, b)) in whole.fields().iter().zip(sliced.fields()).enumerate() {
        assert_eq!(a.trained, b.trained, "field {k}");
        let bits = |f: &Field<4, 2>| {
            let mut v: Vec<u32> = f.w.iter().map(|x| x.to_bits()).collect();
            v.extend(f.p.iter().map(|x| x.to_bits()));
            v
        };
        assert_eq!(bits(a), bits(b), "field {k}");
    }
    assert!(whole.trained_count() > 100);
}

#[test]
fn first_update_of_a_field_is_the_rls_step_from_the_prior() {
    let config = RfwrConfig::paper_state_space();
    let mut model = StateFn::new(config).unwrap();
    let x = Vector2::new(0.013, -0.41);
    let y = 0.7f32;
    model.update(&x, &Vector1::new(y));
    // From w = 0, P = p·I: w = a p x̃ y / (λ + a p |x̃|²) (Sherman–Morrison, f64).
    let p = f64::from(config.p_init);
    let lambda = f64::from(config.forgetting);
    let mut checked = 0;
    for (k, field) in model.fields().iter().enumerate() {
        if !field.trained {
            continue;
        }
        let c = model.centre(k).unwrap();
        let d = [f64::from(x[0] - c[0]), f64::from(x[1] - c[1])];
        let a = (-0.5 * (2256.0 * d[0] * d[0] + 90.0 * d[1] * d[1])).exp();
        let xt = [d[0], d[1], 1.0];
        let norm2: f64 = xt.iter().map(|v| v * v).sum();
        for (i, v) in xt.iter().enumerate() {
            let want = a * p * v * f64::from(y) / (lambda + a * p * norm2);
            assert!((f64::from(field.w[(i, 0)]) - want).abs() < 1e-5 * (1.0 + want.abs()));
        }
        checked += 1;
    }
    assert!(checked > 20);
}

#[test]
fn non_finite_inputs_are_ignored() {
    let mut model = trained_state_fn(500, 61);
    let before = model.fields().to_vec();
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let stats = model.update(&Vector2::new(bad, 0.0), &Vector1::new(1.0));
        assert_eq!(stats.status, UpdateStatus::NonFiniteInput);
        let stats = model.update(&Vector2::new(0.0, 0.0), &Vector1::new(bad));
        assert_eq!(stats.status, UpdateStatus::NonFiniteInput);
        assert_eq!(model.predict(&Vector2::new(0.0, bad)), Vector1::zeros());
        assert_eq!(model.predict_checked(&Vector2::new(bad, 0.0)), None);
        assert_eq!(
            model.predict_with_jacobian(&Vector2::new(bad, 0.0)).1,
            SMatrix::<f32, 1, 2>::zeros()
        );
    }
    assert!(model.fields() == &before[..]);
}

#[test]
fn far_outside_the_grid_predicts_zero_and_learns_nothing() {
    let mut model = trained_state_fn(2_000, 71);
    let before = model.fields().to_vec();
    for x in [
        Vector2::new(0.5, 0.0),
        Vector2::new(0.0, -2.0),
        Vector2::new(1e30, -1e30),
    ] {
        assert_eq!(model.predict_checked(&x), None);
        assert_eq!(
            model.predict_with_jacobian(&x),
            (Vector1::zeros(), SMatrix::zeros())
        );
        assert_eq!(
            model.update(&x, &Vector1::new(3.0)).status,
            UpdateStatus::NoActiveField
        );
    }
    assert!(model.fields() == &before[..]);
    // Just beyond the last centre the edge fields still answer (local-model extrapolation).
    let near = Vector2::new(0.21, 0.0);
    assert!(model.predict_checked(&near).is_some());
}

#[test]
fn config_validation_rejects_each_bad_setting() {
    let good = RfwrConfig::paper_state_space();
    assert_eq!(good.validate(400), Ok(()));
    type Spoil = fn(&mut RfwrConfig<2>);
    let cases: [(Spoil, ConfigError); 8] = [
        (
            |c| c.axes[1].count = 1,
            ConfigError::TooFewCentres { axis: 1 },
        ),
        (
            |c| c.axes[0].max = c.axes[0].min,
            ConfigError::EmptyRange { axis: 0 },
        ),
        (
            |c| c.axes[1].min = f32::NAN,
            ConfigError::EmptyRange { axis: 1 },
        ),
        (
            |c| c.metric_diag[1] = 0.0,
            ConfigError::NonPositiveMetric { axis: 1 },
        ),
        (|c| c.forgetting = 1.01, ConfigError::ForgettingOutOfRange),
        (|c| c.p_init = -1.0, ConfigError::NonPositivePInit),
        (|c| c.min_activation = 1.0, ConfigError::CutoffOutOfRange),
        (
            |c| c.axes[0].count = 21,
            ConfigError::FieldCountMismatch {
                storage: 400,
                grid: Some(420),
            },
        ),
    ];
    for (spoil, want) in cases {
        let mut config = good;
        spoil(&mut config);
        assert_eq!(StateFn::new(config).err(), Some(want));
        assert!(!std::format!("{want}").is_empty());
    }
    let mut huge = RfwrConfig::<3>::paper_poincare_map();
    huge.axes = [GridAxis {
        min: 0.0,
        max: 1.0,
        count: usize::MAX / 2,
    }; 3];
    assert_eq!(
        huge.validate(8000),
        Err(ConfigError::FieldCountMismatch {
            storage: 8000,
            grid: None
        })
    );
    // A refused reset leaves the running approximator unchanged.
    let mut model = trained_state_fn(100, 81);
    let before = model.fields().to_vec();
    let mut bad = good;
    bad.forgetting = 0.0;
    assert!(model.reset(bad).is_err());
    assert_eq!(model.config(), &good);
    assert!(model.fields() == &before[..]);
}

// Counts fields per call over interior points and compares with the volume of the cutoff
// ellipsoid in grid steps (lattice-point counting), the figure quoted in the module doc.
fn mean_neighbourhood<const N: usize, const NA: usize, const M: usize, const K: usize>(
    model: &Rfwr<N, NA, M, K>,
    seed: u64,
) -> (f64, usize, f64) {
    let mut r = rng(seed);
    let config = model.config();
    let (mut total, mut max) = (0usize, 0usize);
    let n = 2000;
    for _ in 0..n {
        // Keep three steps from every edge so no part of the ellipsoid is clipped.
        let x = SVector::<f32, N>::from_fn(|i, _| {
            let a = &config.axes[i];
            let h = a.spacing();
            uniform(&mut r, a.min + 3.5 * h, a.max - 3.5 * h)
        });
        let count = model.for_each_active(&x, |_, _| {});
        total += count;
        max = max.max(count);
    }
    let q_cut = -2.0 * f64::from(config.min_activation).ln();
    let mut volume = match N {
        2 => core::f64::consts::PI * q_cut,
        3 => 4.0 / 3.0 * core::f64::consts::PI * q_cut.powf(1.5),
        _ => unreachable!(),
    };
    for i in 0..N {
        let h = f64::from(config.axes[i].spacing());
        volume /= f64::from(config.metric_diag[i]).sqrt() * h;
    }
    (total as f64 / n as f64, max, volume)
}

#[test]
fn paper_grids_evaluate_the_cutoff_ellipsoid_only() {
    let state_fn = StateFn::new(RfwrConfig::paper_state_space()).unwrap();
    let (mean, max, volume) = mean_neighbourhood(&state_fn, 91);
    std::println!("20x20 grid: {mean:.1} fields per call (max {max}), ellipse area {volume:.1}");
    assert!((mean - volume).abs() < 0.05 * volume);
    assert!(max <= 49);
    let mut map: Box<Map> = bytemuck::zeroed_box();
    map.reset(RfwrConfig::paper_poincare_map()).unwrap();
    let (mean, max, volume) = mean_neighbourhood(&*map, 92);
    std::println!("20x20x20 grid: {mean:.1} fields per call (max {max}), ellipsoid {volume:.1}");
    assert!((mean - volume).abs() < 0.05 * volume);
    assert!(max <= 343);
}

mod properties {
    use super::*;
    use proptest::prelude::*;

    fn small_config() -> RfwrConfig<2> {
        unit_step_config([(-0.2, 0.2, 6), (-1.0, 1.0, 5)])
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn prediction_is_a_convex_combination_of_local_models(
            seed in any::<u64>(),
            x0 in -0.3f32..0.3,
            x1 in -1.4f32..1.4,
        ) {
            let mut model = Rfwr::<2, 3, 1, 30>::new(small_config()).unwrap();
            let mut r = rng(seed);
            for field in model.fields_mut() {
                field.w = SMatrix::from_fn(|_, _| uniform(&mut r, -5.0, 5.0));
                field.trained = true;
            }
            let x = Vector2::new(x0, x1);
            let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
            model.for_each_active(&x, |k, _| {
                let c = model.centre(k).unwrap();
                let w = model.weights(k).unwrap();
                let h = w[(0, 0)] * (x[0] - c[0]) + w[(1, 0)] * (x[1] - c[1]) + w[(2, 0)];
                lo = lo.min(h);
                hi = hi.max(h);
            });
            if let Some(y) = model.predict_checked(&x) {
                let slack = 1e-5 * (1.0 + lo.abs().max(hi.abs()));
                prop_assert!(y[0] >= lo - slack && y[0] <= hi + slack, "{} not in [{lo}, {hi}]", y[0]);
            } else {
                prop_assert!(lo > hi, "fields active but no prediction");
            }
        }

        #[test]
        fn constant_local_models_reproduce_the_constant(
            c in -100.0f32..100.0,
            x0 in -0.25f32..0.25,
            x1 in -1.2f32..1.2,
        ) {
            let mut model = Rfwr::<2, 3, 1, 30>::new(small_config()).unwrap();
            for field in model.fields_mut() {
                field.w = SMatrix::from_column_slice(&[0.0, 0.0, c]);
                field.trained = true;
            }
            let x = Vector2::new(x0, x1);
            let (y, jac) = model.predict_with_jacobian(&x);
            prop_assert!((y[0] - c).abs() <= 1e-5 * (1.0 + c.abs()));
            // The denominator terms cancel: Σ a (h − ŷ) g with h = ŷ, up to f32 rounding of
            // ŷ against D(x − c) ~ 1/σ² · 3σ.
            let scale = (1.0 + c.abs()) * 3.0 * libm::sqrtf(small_config().metric_diag[0]);
            prop_assert!(jac.amax() <= 1e-5 * scale, "{jac:?}");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(8))]

        #[test]
        fn learning_a_constant_target_reproduces_it(
            seed in any::<u64>(),
            c in -10.0f32..10.0,
        ) {
            let config = small_config();
            let mut model = Rfwr::<2, 3, 1, 30>::new(config).unwrap();
            let mut r = rng(seed);
            for _ in 0..2000 {
                let x = random_point(&mut r, &config, 0.0);
                model.update(&x, &Vector1::new(c));
            }
            prop_assert_eq!(model.trained_count(), 30);
            for _ in 0..50 {
                let x = random_point(&mut r, &config, 0.0);
                let y = model.predict(&x)[0];
                // The prior 1/p_init shrinks the offsets slightly; measured ≤ 2.5e-6 relative.
                prop_assert!((y - c).abs() <= 5e-5 * (1.0 + c.abs()), "{y} vs {c}");
            }
        }
    }
}
