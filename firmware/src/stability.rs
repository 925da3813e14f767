//! # Stability of the learned walking cycle (eq. 21)
//!
//! Section IV-B of the paper: the learned Poincaré map f̂(x, u) from the section at φ = π/2 to the
//! one at φ = 3π/2, closed by the learned policy u = A(x), is a map x ↦ f̂(x, A(x)) of the state
//! x = (d, ḋ). A walking cycle is a fixed point x* of it, and the cycle is locally stable when
//! every eigenvalue of the closed-loop Jacobian has modulus below one:
//!
//! - Eq. (21): J = df/dx = ∂f/∂x + ∂f/∂u · ∂u(x)/∂x, taken from the analytic Jacobians of the
//!   two approximators ([`Rfwr::predict_with_jacobian_checked`]), and |λ_i(J)| < 1.
//!
//! [`closed_loop_jacobian`] evaluates eq. (21) at a state, [`eigenvalues_2x2`] solves the 2 × 2
//! characteristic polynomial in closed form, and [`find_fixed_point`] finds x* by Newton's method
//! on f̂(x, A(x)) − x (which also finds unstable cycles, where plain iteration would run away).
//!
//! The controller executes the clamped action, so [`closed_loop_jacobian_with_limits`] also
//! offers the map under `u = clamp(A(x))`, whose ∂u/∂x is zero where the policy saturates.
//!
//! Outside the grids (no receptive field above the cutoff) the approximators predict 0 with a
//! zero Jacobian; a zero J would read as "stable", so these functions return `None` there
//! instead.

use nalgebra::{Matrix1x2, SMatrix, SVector, Vector2, Vector3};

use crate::rfwr::Rfwr;

/// A complex number, for the eigenvalues of a real 2 × 2 matrix.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Complex {
    /// Real part.
    pub re: f32,
    /// Imaginary part.
    pub im: f32,
}

impl Complex {
    /// |z| = √(re² + im²), without overflow for large parts.
    pub fn modulus(&self) -> f32 {
        libm::hypotf(self.re, self.im)
    }
}

/// The two eigenvalues of a real 2 × 2 matrix, the one of larger modulus first (for a complex
/// pair, the one with positive imaginary part first).
///
/// Closed form from the characteristic polynomial λ² − tr λ + det = 0, written as
/// λ = tr/2 ± √Δ with Δ = ((a − d)/2)² + bc (which avoids the cancellation in tr²/4 − det). A
/// real pair takes the root away from zero first and the other as det/λ₁, so a small eigenvalue
/// next to a large one keeps its relative accuracy. Non-finite entries give NaN eigenvalues.
pub fn eigenvalues_2x2(j: &SMatrix<f32, 2, 2>) -> [Complex; 2] {
    let (a, b, c, d) = (j[(0, 0)], j[(0, 1)], j[(1, 0)], j[(1, 1)]);
    let half_trace = 0.5 * (a + d);
    let half_gap = 0.5 * (a - d);
    let discriminant = half_gap * half_gap + b * c;
    if discriminant >= 0.0 {
        let root = libm::sqrtf(discriminant);
        let first = if half_trace >= 0.0 {
            half_trace + root
        } else {
            half_trace - root
        };
        let second = if first != 0.0 {
            (a * d - b * c) / first
        } else {
            // tr = 0 and Δ = 0: both eigenvalues are zero.
            0.0
        };
        [
            Complex { re: first, im: 0.0 },
            Complex {
                re: second,
                im: 0.0,
            },
        ]
    } else if discriminant < 0.0 {
        let im = libm::sqrtf(-discriminant);
        [
            Complex { re: half_trace, im },
            Complex {
                re: half_trace,
                im: -im,
            },
        ]
    } else {
        // NaN somewhere in j.
        [Complex {
            re: f32::NAN,
            im: f32::NAN,
        }; 2]
    }
}

/// The largest eigenvalue modulus of a real 2 × 2 matrix (NaN for non-finite entries).
pub fn spectral_radius_2x2(j: &SMatrix<f32, 2, 2>) -> f32 {
    let [first, second] = eigenvalues_2x2(j);
    let (m1, m2) = (first.modulus(), second.modulus());
    if m1.is_nan() || m2.is_nan() {
        f32::NAN
    } else {
        m1.max(m2)
    }
}

/// Saturation of the action θ_act, as the controller applies it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActionLimits {
    /// Smallest action, rad.
    pub min_rad: f32,
    /// Largest action, rad.
    pub max_rad: f32,
}

impl Default for ActionLimits {
    /// The paper's action range θ_act ∈ [−0.7, 0.7] rad.
    fn default() -> Self {
        Self {
            min_rad: -0.7,
            max_rad: 0.7,
        }
    }
}

/// Eq. (21) at one state: the closed-loop Jacobian and its parts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jacobian {
    /// The state x = (d in m, ḋ in m/s) at which J was taken.
    pub state: Vector2<f32>,
    /// The action u = A(x) fed to the map (clamped when limits were given), rad.
    pub action_rad: f32,
    /// The map's prediction f̂(x, u): the state at the next Poincaré section.
    pub next_state: Vector2<f32>,
    /// ∂f/∂x of the map, 2 × 2.
    pub df_dx: SMatrix<f32, 2, 2>,
    /// ∂f/∂u of the map, per rad.
    pub df_du: Vector2<f32>,
    /// ∂u/∂x of the policy, rad per unit of state (zero where the action saturates).
    pub du_dx: Matrix1x2<f32>,
    /// J = ∂f/∂x + ∂f/∂u · ∂u/∂x.
    pub j: SMatrix<f32, 2, 2>,
}

impl Jacobian {
    /// The eigenvalues λ_i(J), larger modulus first.
    pub fn eigenvalues(&self) -> [Complex; 2] {
        eigenvalues_2x2(&self.j)
    }

    /// |λ_i(J)|, in the order of [`Jacobian::eigenvalues`].
    pub fn moduli(&self) -> [f32; 2] {
        self.eigenvalues().map(|l| l.modulus())
    }

    /// max_i |λ_i(J)|.
    pub fn spectral_radius(&self) -> f32 {
        spectral_radius_2x2(&self.j)
    }

    /// The paper's criterion |λ_i(J)| < 1 for both eigenvalues (false for a non-finite J).
    pub fn is_stable(&self) -> bool {
        self.spectral_radius() < 1.0
    }
}

/// Eq. (21) at state x under u = A(x), or `None` where the policy or the map has no receptive
/// field above its cutoff (or x is not finite).
pub fn closed_loop_jacobian<const K3: usize, const K2: usize>(
    map: &Rfwr<3, 4, 2, K3>,
    policy: &Rfwr<2, 3, 1, K2>,
    x: &SVector<f32, 2>,
) -> Option<Jacobian> {
    jacobian_at(map, policy, x, None)
}

/// Eq. (21) at state x under the executed action u = clamp(A(x), limits): where A(x) is outside
/// the limits, ∂u/∂x = 0 and J = ∂f/∂x. `None` as for [`closed_loop_jacobian`].
pub fn closed_loop_jacobian_with_limits<const K3: usize, const K2: usize>(
    map: &Rfwr<3, 4, 2, K3>,
    policy: &Rfwr<2, 3, 1, K2>,
    x: &SVector<f32, 2>,
    limits: &ActionLimits,
) -> Option<Jacobian> {
    jacobian_at(map, policy, x, Some(limits))
}

fn jacobian_at<const K3: usize, const K2: usize>(
    map: &Rfwr<3, 4, 2, K3>,
    policy: &Rfwr<2, 3, 1, K2>,
    x: &SVector<f32, 2>,
    limits: Option<&ActionLimits>,
) -> Option<Jacobian> {
    let (u, mut du_dx) = policy.predict_with_jacobian_checked(x)?;
    let mut action_rad = u[0];
    // Saturated: the executed action no longer follows x.
    if let Some(limits) = limits
        && !(action_rad > limits.min_rad && action_rad < limits.max_rad)
    {
        action_rad = action_rad.clamp(limits.min_rad, limits.max_rad);
        du_dx = Matrix1x2::zeros();
    }
    let z = Vector3::new(x[0], x[1], action_rad);
    let (next_state, df_dz) = map.predict_with_jacobian_checked(&z)?;
    let df_dx: SMatrix<f32, 2, 2> = df_dz.fixed_view::<2, 2>(0, 0).into_owned();
    let df_du: Vector2<f32> = df_dz.fixed_view::<2, 1>(0, 2).into_owned();
    Some(Jacobian {
        state: *x,
        action_rad,
        next_state,
        df_dx,
        df_du,
        du_dx,
        j: df_dx + df_du * du_dx,
    })
}

/// Settings of [`search_fixed_point`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FixedPointConfig {
    /// Newton steps before giving up.
    pub max_iterations: usize,
    /// Converged when every component of f̂(x, u) − x is within this, in its own unit (m, m/s).
    pub tolerance: f32,
    /// Clamp the action as the controller does (`None`: u = A(x) as in eq. 21).
    pub action_limits: Option<ActionLimits>,
}

impl Default for FixedPointConfig {
    fn default() -> Self {
        Self {
            // Newton converges in a handful of steps on a smooth map; 50 covers damped starts.
            max_iterations: 50,
            // 1e-5 m and 1e-5 m/s: well below the grid steps (0.021 m, 0.105 m/s), above f32
            // rounding of the predictions (~1e-7 relative).
            tolerance: 1e-5,
            action_limits: None,
        }
    }
}

/// Outcome of a [`search_fixed_point`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FixedPointReport {
    /// The last iterate.
    pub state: Vector2<f32>,
    /// max-norm of f̂(x, u) − x at `state`, per component in its own unit.
    pub residual: f32,
    /// Newton steps taken.
    pub iterations: usize,
    /// Whether `residual` reached the tolerance.
    pub converged: bool,
}

// Backtracking halvings per Newton step before falling back to a plain iteration step.
const MAX_STEP_HALVINGS: usize = 10;

/// The fixed point x* = f̂(x*, A(x*)) near `x0` by damped Newton's method, or `None` if it did not
/// converge within `max_iter` steps to residual `tol` (see [`FixedPointConfig::tolerance`]).
pub fn find_fixed_point<const K3: usize, const K2: usize>(
    map: &Rfwr<3, 4, 2, K3>,
    policy: &Rfwr<2, 3, 1, K2>,
    x0: &SVector<f32, 2>,
    max_iter: usize,
    tol: f32,
) -> Option<SVector<f32, 2>> {
    let config = FixedPointConfig {
        max_iterations: max_iter,
        tolerance: tol,
        action_limits: None,
    };
    search_fixed_point(map, policy, x0, &config)
        .filter(|report| report.converged)
        .map(|report| report.state)
}

/// Damped Newton's method on r(x) = f̂(x, u(x)) − x from `x0`; `None` if the approximators cannot
/// be evaluated at `x0`. Each step solves (J − I) Δ = −r and halves Δ until ‖r‖∞ decreases; when
/// J − I is singular or no halving helps, it takes the plain step x ← f̂(x, u(x)) if that
/// decreases ‖r‖∞, and otherwise stops unconverged.
pub fn search_fixed_point<const K3: usize, const K2: usize>(
    map: &Rfwr<3, 4, 2, K3>,
    policy: &Rfwr<2, 3, 1, K2>,
    x0: &SVector<f32, 2>,
    config: &FixedPointConfig,
) -> Option<FixedPointReport> {
    let limits = config.action_limits.as_ref();
    let mut current = jacobian_at(map, policy, x0, limits)?;
    let mut residual = (current.next_state - current.state).amax();
    let mut iterations = 0;
    let converged = |r: f32| r <= config.tolerance;
    while !converged(residual) && iterations < config.max_iterations {
        iterations += 1;
        let r = current.next_state - current.state;
        let newton = (current.j - SMatrix::<f32, 2, 2>::identity())
            .try_inverse()
            .map(|inv| -(inv * r));
        let mut accepted = None;
        if let Some(step) = newton.filter(|s| s.iter().all(|v| v.is_finite())) {
            let mut scale = 1.0f32;
            for _ in 0..=MAX_STEP_HALVINGS {
                let candidate = current.state + step * scale;
                if let Some(next) = jacobian_at(map, policy, &candidate, limits) {
                    let next_residual = (next.next_state - next.state).amax();
                    if next_residual < residual {
                        accepted = Some((next, next_residual));
                        break;
                    }
                }
                scale *= 0.5;
            }
        }
        if accepted.is_none() {
            let candidate = current.next_state;
            accepted = jacobian_at(map, policy, &candidate, limits)
                .map(|next| {
                    let next_residual = (next.next_state - next.state).amax();
                    (next, next_residual)
                })
                .filter(|(_, next_residual)| *next_residual < residual);
        }
        let Some((next, next_residual)) = accepted else {
            break;
        };
        current = next;
        residual = next_residual;
    }
    Some(FixedPointReport {
        state: current.state,
        residual,
        iterations,
        converged: converged(residual),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rfwr::{Rfwr, RfwrConfig};
    use nalgebra::{Matrix2, Vector1};
    use rand_core::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;
    use std::boxed::Box;

    type Map = Rfwr<3, 4, 2, 8000>;
    type Policy = Rfwr<2, 3, 1, 400>;

    fn uniform(rng: &mut Xoshiro256PlusPlus, lo: f32, hi: f32) -> f32 {
        let u = (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        lo + (hi - lo) * u
    }

    // S · M · S⁻¹ in f64, rounded once to f32: a matrix with the eigenvalues of M.
    fn similar(m: Matrix2<f64>) -> Matrix2<f32> {
        let s = Matrix2::new(1.0, 2.0, 0.5, -1.0);
        (s * m * s.try_inverse().unwrap()).cast::<f32>()
    }

    fn sorted_real(e: [Complex; 2]) -> [f32; 2] {
        let mut r = [e[0].re, e[1].re];
        r.sort_by(f32::total_cmp);
        r
    }

    #[test]
    fn eigenvalues_of_real_distinct_matrices_match_their_construction() {
        let e = eigenvalues_2x2(&similar(Matrix2::new(0.8, 0.0, 0.0, -0.3)));
        assert!(e.iter().all(|l| l.im == 0.0));
        let [lo, hi] = sorted_real(e);
        assert!((lo + 0.3).abs() < 1e-6 && (hi - 0.8).abs() < 1e-6, "{e:?}");
        // Larger modulus first.
        assert!((e[0].re - 0.8).abs() < 1e-6);
    }

    #[test]
    fn small_eigenvalue_next_to_a_large_one_keeps_its_relative_accuracy() {
        // Triangular: the eigenvalues are the diagonal. tr/2 − √Δ would lose ~3 % of 1e-3 in f32.
        let e = eigenvalues_2x2(&Matrix2::new(1000.0, 1.0, 0.0, 1e-3));
        assert!((e[0].re - 1000.0).abs() < 1e-3);
        assert!((e[1].re - 1e-3).abs() < 1e-8, "{:e}", e[1].re);
    }

    #[test]
    fn eigenvalues_of_repeated_cases_are_the_repeated_value() {
        for j in [
            Matrix2::new(0.5, 0.0, 0.0, 0.5),
            Matrix2::new(0.5, 1.0, 0.0, 0.5),
        ] {
            let e = eigenvalues_2x2(&j);
            for l in e {
                assert!((l.re - 0.5).abs() < 1e-7 && l.im.abs() < 1e-7, "{e:?}");
            }
        }
        // A defective eigenvalue moves by √(rounding) ≈ 3e-4 under an f32-rounded similarity.
        let e = eigenvalues_2x2(&similar(Matrix2::new(0.5, 1.0, 0.0, 0.5)));
        for l in e {
            assert!((l.re - 0.5).abs() < 1e-3 && l.im.abs() < 1e-3, "{e:?}");
        }
        assert_eq!(eigenvalues_2x2(&Matrix2::zeros()), [Complex::default(); 2]);
    }

    #[test]
    fn eigenvalues_of_a_rotation_scaling_are_the_complex_pair() {
        let (r, theta) = (0.9f64, 0.7f64);
        let rot = Matrix2::new(theta.cos(), -theta.sin(), theta.sin(), theta.cos()) * r;
        let e = eigenvalues_2x2(&similar(rot));
        let (re, im) = ((r * theta.cos()) as f32, (r * theta.sin()) as f32);
        assert!(
            (e[0].re - re).abs() < 1e-6 && (e[0].im - im).abs() < 1e-6,
            "{e:?}"
        );
        assert!(
            (e[1].re - re).abs() < 1e-6 && (e[1].im + im).abs() < 1e-6,
            "{e:?}"
        );
        assert!((spectral_radius_2x2(&similar(rot)) - 0.9).abs() < 1e-6);
    }

    #[test]
    fn non_finite_matrices_are_not_stable() {
        let j = Matrix2::new(f32::NAN, 0.0, 0.0, 0.1);
        assert!(spectral_radius_2x2(&j).is_nan());
    }

    mod properties {
        use super::*;
        use proptest::prelude::*;

        proptest! {
            #[test]
            fn closed_form_eigenvalues_agree_with_nalgebra_schur(
                a in -5.0f32..5.0, b in -5.0f32..5.0, c in -5.0f32..5.0, d in -5.0f32..5.0,
            ) {
                let j = Matrix2::new(a, b, c, d);
                let ours = eigenvalues_2x2(&j);
                // Second method: the real Schur form, in f64.
                let schur = j.cast::<f64>().complex_eigenvalues();
                let mut theirs = [(schur[0].re, schur[0].im), (schur[1].re, schur[1].im)];
                let mut mine = ours.map(|l| (f64::from(l.re), f64::from(l.im)));
                let key = |p: &(f64, f64)| (p.0 * 1e6).round() as i64 * 4 + (p.1 > 0.0) as i64;
                theirs.sort_by_key(key);
                mine.sort_by_key(key);
                // Near a double root the roots split like √(rounding): allow ~√ε_f32 · scale.
                let scale = 1.0 + j.amax() as f64;
                let tol = 2e-3 * scale;
                for (m, t) in mine.iter().zip(&theirs) {
                    prop_assert!((m.0 - t.0).abs() < tol && (m.1 - t.1).abs() < tol,
                        "{j:?}: {mine:?} vs {theirs:?}");
                }
            }
        }
    }

    // A known linear plant x' = A x + B u + e (d in m, ḋ in m/s, u in rad) and policy
    // u = K x + u0, chosen so that A + BK has eigenvalues `eig` by construction.
    struct LinearCase {
        a: Matrix2<f64>,
        b: Vector2<f64>,
        e: Vector2<f64>,
        k: Matrix1x2<f64>,
        u0: f64,
    }

    impl LinearCase {
        fn closed_loop(&self) -> Matrix2<f64> {
            self.a + self.b * self.k
        }

        fn fixed_point(&self) -> Vector2<f64> {
            (Matrix2::identity() - self.closed_loop())
                .try_inverse()
                .unwrap()
                * (self.b * self.u0 + self.e)
        }

        // A = J − BK for a wanted closed loop J.
        fn with_closed_loop(j: Matrix2<f64>) -> Self {
            let b = Vector2::new(0.1, 0.5);
            let k = Matrix1x2::new(-1.5, -0.2);
            Self {
                a: j - b * k,
                b,
                e: Vector2::new(0.01, -0.05),
                k,
                u0: 0.05,
            }
        }

        fn learn(&self, seed: u64) -> (Box<Map>, Box<Policy>) {
            let mut map: Box<Map> = bytemuck::zeroed_box();
            map.reset(RfwrConfig::paper_poincare_map()).unwrap();
            let mut policy: Box<Policy> = bytemuck::zeroed_box();
            policy.reset(RfwrConfig::paper_state_space()).unwrap();
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
            for _ in 0..30_000 {
                let x = Vector2::new(uniform(&mut rng, -0.2, 0.2), uniform(&mut rng, -1.0, 1.0));
                let u = uniform(&mut rng, -0.7, 0.7);
                let next = self.a * x.cast::<f64>() + self.b * f64::from(u) + self.e;
                map.update(&Vector3::new(x[0], x[1], u), &next.cast::<f32>());
            }
            for _ in 0..10_000 {
                let x = Vector2::new(uniform(&mut rng, -0.2, 0.2), uniform(&mut rng, -1.0, 1.0));
                let u = (self.k * x.cast::<f64>())[0] + self.u0;
                policy.update(&x, &Vector1::new(u as f32));
            }
            (map, policy)
        }
    }

    // Compares J column by column in units of one grid step (0.021 m, 0.105 m/s).
    fn assert_jacobian_close(got: &Matrix2<f32>, want: &Matrix2<f64>, tol: f64) {
        let steps = [0.4 / 19.0, 2.0 / 19.0];
        for col in 0..2 {
            for row in 0..2 {
                let err = (f64::from(got[(row, col)]) - want[(row, col)]).abs() * steps[col];
                assert!(
                    err < tol,
                    "J[{row},{col}] = {} vs {}",
                    got[(row, col)],
                    want[(row, col)]
                );
            }
        }
    }

    #[test]
    fn learned_linear_map_under_linear_policy_gives_a_plus_bk_and_its_complex_pair() {
        // Wanted closed loop: eigenvalues 0.5 ± 0.4i (d scaled against ḋ by 0.2 s).
        let want = Matrix2::new(0.5, -0.08, 2.0, 0.5);
        let case = LinearCase::with_closed_loop(want);
        let (map, policy) = case.learn(101);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(102);
        for _ in 0..50 {
            let x = Vector2::new(uniform(&mut rng, -0.15, 0.15), uniform(&mut rng, -0.8, 0.8));
            let jac = closed_loop_jacobian(&map, &policy, &x).unwrap();
            // Parts: ∂f/∂u = B and ∂u/∂x = K; measured ≤ 1.4e-4 and ≤ 2.4e-4.
            let df_du_err = (jac.df_du.cast::<f64>() - case.b).amax();
            assert!(df_du_err < 1e-3, "{:?}", jac.df_du);
            let du_dx_err = (jac.du_dx.cast::<f64>() - case.k).amax();
            assert!(du_dx_err < 2e-3, "{:?}", jac.du_dx);
            // Per grid step, in the state's own units; measured ≤ 1.3e-4.
            assert_jacobian_close(&jac.j, &want, 5e-4);
            // Measured ≤ 2e-4.
            let [first, second] = jac.eigenvalues();
            assert!(
                (first.re - 0.5).abs() < 1e-3 && (first.im - 0.4).abs() < 1e-3,
                "{first:?}"
            );
            assert!(
                (second.re - 0.5).abs() < 1e-3 && (second.im + 0.4).abs() < 1e-3,
                "{second:?}"
            );
            let modulus = 0.41f32.sqrt();
            assert!(jac.moduli().iter().all(|m| (m - modulus).abs() < 1e-3));
            assert!(jac.is_stable());
        }
        // The fixed point of the closed form, found from a corner of the state grid.
        let star = case.fixed_point();
        let found = find_fixed_point(&map, &policy, &Vector2::new(-0.15, 0.7), 50, 1e-5).unwrap();
        assert!(
            (found.cast::<f64>() - star).amax() < 1e-4,
            "{found:?} vs {star:?}"
        );
    }

    #[test]
    fn unstable_cycle_is_flagged_and_newton_still_finds_its_fixed_point() {
        // Eigenvalues 1.3 and 0.4: plain iteration runs away, Newton does not.
        let want = Matrix2::new(1.3, 0.0, 0.0, 0.4);
        let case = LinearCase::with_closed_loop(want);
        let (map, policy) = case.learn(111);
        let star = case.fixed_point();
        let x = star.cast::<f32>();
        let jac = closed_loop_jacobian(&map, &policy, &x).unwrap();
        assert_jacobian_close(&jac.j, &want, 1e-3);
        assert!((jac.spectral_radius() - 1.3).abs() < 2e-3);
        assert!(!jac.is_stable());
        let report = search_fixed_point(
            &map,
            &policy,
            &Vector2::new(0.1, -0.5),
            &FixedPointConfig::default(),
        )
        .unwrap();
        assert!(report.converged, "{report:?}");
        assert!(report.iterations < 10, "{report:?}");
        assert!(
            (report.state.cast::<f64>() - star).amax() < 1e-4,
            "{report:?} vs {star:?}"
        );
    }

    #[test]
    fn saturated_policy_contributes_no_feedback() {
        let case = LinearCase::with_closed_loop(Matrix2::new(0.5, -0.08, 2.0, 0.5));
        let (map, policy) = case.learn(121);
        let x = Vector2::new(-0.1, 0.3);
        let u = policy.predict(&x)[0];
        // Limits below the policy's action: u is clamped and ∂u/∂x vanishes.
        let limits = ActionLimits {
            min_rad: -0.7,
            max_rad: u - 0.1,
        };
        let jac = closed_loop_jacobian_with_limits(&map, &policy, &x, &limits).unwrap();
        assert!((jac.action_rad - limits.max_rad).abs() < 1e-7);
        assert_eq!(jac.du_dx, Matrix1x2::zeros());
        assert_jacobian_close(&jac.j, &case.a, 1e-3);
        // Inside the limits nothing changes.
        let free = closed_loop_jacobian_with_limits(&map, &policy, &x, &ActionLimits::default());
        assert_eq!(free, closed_loop_jacobian(&map, &policy, &x));
    }

    #[test]
    fn outside_the_grid_there_is_no_jacobian_and_no_fixed_point() {
        let case = LinearCase::with_closed_loop(Matrix2::new(0.5, -0.08, 2.0, 0.5));
        let (map, policy) = case.learn(131);
        let far = Vector2::new(1.0, 0.0);
        assert_eq!(closed_loop_jacobian(&map, &policy, &far), None);
        assert_eq!(find_fixed_point(&map, &policy, &far, 50, 1e-5), None);
        assert_eq!(
            closed_loop_jacobian(&map, &policy, &Vector2::new(f32::NAN, 0.0)),
            None
        );
        // No steps allowed and not already there: not converged.
        assert_eq!(
            find_fixed_point(&map, &policy, &Vector2::new(0.1, 0.5), 0, 1e-5),
            None
        );
        // Untrained, zeroed approximators are never "stable by default".
        let empty_map: Box<Map> = bytemuck::zeroed_box();
        let empty_policy: Box<Policy> = bytemuck::zeroed_box();
        assert_eq!(
            closed_loop_jacobian(&empty_map, &empty_policy, &Vector2::zeros()),
            None
        );
    }
}
