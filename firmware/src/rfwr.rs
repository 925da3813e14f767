//! # Receptive-field weighted regression on a fixed grid (eqs. 16–20)
//!
//! The function approximator of the paper (Section III-B-6, after Schaal & Atkeson's RFWR): Gaussian
//! receptive fields with fixed centres on an even grid and a fixed diagonal metric **D**, each
//! holding a local linear model that is learned by weighted recursive least squares.
//!
//! - Eq. (16): ĝ(x) = Σ_k a_k(x) h_k(x) / Σ_k a_k(x), the normalised weighted mean.
//! - Eq. (17): h_k(x) = w_kᵀ x̃_k with the augmented input x̃_k = ((x − c_k)ᵀ, 1)ᵀ.
//! - Eq. (18): a_k(x) = exp(−½ (x − c_k)ᵀ D (x − c_k)).
//! - Eq. (19): Δw_k = a_k P_k x̃_k (y − h_k)ᵀ, with P_k already updated by eq. (20).
//! - Eq. (20): P_k ← (1/λ) (P_k − P_k x̃_k x̃_kᵀ P_k / (λ/a_k + x̃_kᵀ P_k x̃_k)).
//!
//! ## The denominator of eq. (20)
//!
//! The paper prints `a_k/λ` where this module uses `λ/a_k`. Field k minimises the exponentially
//! weighted cost `Σ_i λ^(n−i) a_i ‖y_i − wᵀx̃_i‖² + λⁿ wᵀ P₀⁻¹ w`, whose normal equations are
//! `R_n w = b_n` with `R_n = λ R_(n−1) + a_n x̃ x̃ᵀ`, `R_0 = P₀⁻¹`. By Sherman–Morrison,
//! `P_n = R_n⁻¹ = (1/λ)(P − P x̃ x̃ᵀ P / (λ/a_n + x̃ᵀ P x̃))`, and then
//! `a_n P_n x̃ = P x̃ / (λ/a_n + x̃ᵀ P x̃)` is the gain of eq. (19). With `a_k/λ` in the
//! denominator the same identity gives a sample weight of `λ²/a_k`, which grows as the
//! activation shrinks — far samples would count most. `λ/a_k` is also what Schaal & Atkeson's
//! RFWR paper writes; the test `rls_with_forgetting_matches_exponentially_weighted_least_squares`
//! tells the two apart.
//!
//! ## The neighbourhood
//!
//! Only fields with activation at or above [`RfwrConfig::min_activation`] are evaluated or
//! updated. A field passes when its Mahalanobis distance `q = (x − c)ᵀ D (x − c)` satisfies
//! `q ≤ −2 ln(min_activation)`, which is `a ≥ min_activation`. Such a field is within
//! `r_i = √(−2 ln(min_activation) / D_i)` of x along every axis i, so the candidates are the grid
//! indices in `[(x_i − r_i − min_i)/h_i, (x_i + r_i − min_i)/h_i]`, clamped to the grid, walked by a
//! small odometer — never a scan over all K fields. [`Rfwr::predict_full_scan`] is the reference
//! that does scan them all, with the same predicate.
//!
//! The paper's metrics make one grid step one standard deviation of the Gaussian (e.g.
//! `√2256 · 0.4/19 ≈ 1.00`), so the default cutoff [`DEFAULT_MIN_ACTIVATION`] = exp(−4.5) ≈ 0.011 is
//! the activation three steps away along one axis: at most 7 indices per axis, about 28 fields on
//! the 20 × 20 grids and about 113 on the 20 × 20 × 20 map.
//!
//! ## Edge cases
//!
//! - No field above the cutoff (x far outside the grid): the prediction is 0 with a zero
//!   Jacobian ([`Rfwr::predict_checked`] returns `None`), and [`Rfwr::update`] changes nothing.
//! - Non-finite input or target: prediction 0, no update ([`UpdateStatus::NonFiniteInput`]).
//! - A field update whose result would not be finite is dropped for that field only
//!   ([`UpdateStats::fields_rejected`]).
//!
//! ## Storage
//!
//! Everything is inline: `K` fields of `(w: NA×M, P: NA×NA, trained)`. The Poincaré map
//! `Rfwr<3, 4, 2, 8000>` is about 800 KB, too big for a stack, so the type is
//! [`bytemuck::Zeroable`] and all-zero bytes are a valid, unconfigured, never-trained state:
//! predictions return 0 until [`Rfwr::reset`] installs a configuration. A field whose `trained`
//! flag is clear behaves as `w = 0` and starts from `P = p_init · I` when it is first updated.
//!
//! ```
//! use footfall_firmware::rfwr::{Rfwr, RfwrConfig};
//! use nalgebra::{Vector1, Vector2};
//!
//! // The paper's value-function grid: 20 × 20 fields over (d, ḋ), D = diag{2256, 90}.
//! let mut value = Rfwr::<2, 3, 1, 400>::new(RfwrConfig::paper_state_space()).unwrap();
//! let x = Vector2::new(0.05, -0.3);
//! let stats = value.update(&x, &Vector1::new(1.0));
//! assert!(stats.fields_updated > 20 && stats.fields_updated < 40);
//! assert!((value.predict(&x)[0] - 1.0).abs() < 0.1);
//! ```

use core::fmt;

use bytemuck::Zeroable;
use nalgebra::{SMatrix, SVector};

/// λ of eq. (20), the paper's forgetting factor.
pub const PAPER_FORGETTING: f32 = 0.999;

/// Default activation cutoff: exp(−4.5), the activation of a field three grid steps (≈ 3σ with the
/// paper's metrics) away along one axis. The Gaussian weight beyond it is 1.1 % of the total in
/// 2-D and 2.9 % in 3-D, and each dropped field weighs < 1.6 % of the nearest field (≥ 0.69).
pub const DEFAULT_MIN_ACTIVATION: f32 = 0.011_108_996;

/// Default `P₀ = p_init · I`: the prior acts as ridge regression with penalty 1/p_init. Slopes are
/// per physical unit over offsets of ~0.02–0.1 (one grid step), so 1e4 lets ten weighted samples
/// outweigh the prior on a slope while f32 still resolves the first updates.
pub const DEFAULT_P_INIT: f32 = 1.0e4;

// Index-range slack in grid steps, so rounding in the range bounds can never drop a field the
// exact activation check would keep.
const RANGE_SLACK_STEPS: f32 = 1.0e-3;

/// One grid axis: `count` centres evenly spaced, the first at `min`, the last at `max`.
#[derive(Clone, Copy, Debug, PartialEq, Zeroable)]
pub struct GridAxis {
    /// First centre, in the unit of this input.
    pub min: f32,
    /// Last centre, in the unit of this input; must exceed `min`.
    pub max: f32,
    /// Number of centres on this axis; at least 2.
    pub count: usize,
}

impl GridAxis {
    /// Distance between neighbouring centres, `(max − min)/(count − 1)`.
    pub fn spacing(&self) -> f32 {
        (self.max - self.min) / (self.count.saturating_sub(1).max(1)) as f32
    }
}

/// Configuration of an [`Rfwr`]: the grid, the metric and the RLS constants.
#[derive(Clone, Copy, Debug, PartialEq, Zeroable)]
pub struct RfwrConfig<const N: usize> {
    /// The grid axes, one per input; the field count is the product of their counts.
    pub axes: [GridAxis; N],
    /// Diagonal of the distance metric D of eq. (18), per input, in 1/unit²; all positive.
    pub metric_diag: [f32; N],
    /// Forgetting factor λ of eq. (20), in (0, 1]; the paper uses 0.999.
    pub forgetting: f32,
    /// Initial inverse-information scale: a field starts from `P = p_init · I`; positive.
    pub p_init: f32,
    /// Activation cutoff: fields below it are neither evaluated nor updated; in (0, 1).
    pub min_activation: f32,
}

impl RfwrConfig<2> {
    /// The paper's grid for the value function and the policy: 20 × 20 fields over
    /// d ∈ [−0.2, 0.2] m and ḋ ∈ [−1, 1] m/s with D = diag{2256, 90}.
    pub const fn paper_state_space() -> Self {
        Self {
            axes: [
                GridAxis {
                    min: -0.2,
                    max: 0.2,
                    count: 20,
                },
                GridAxis {
                    min: -1.0,
                    max: 1.0,
                    count: 20,
                },
            ],
            metric_diag: [2256.0, 90.0],
            forgetting: PAPER_FORGETTING,
            p_init: DEFAULT_P_INIT,
            min_activation: DEFAULT_MIN_ACTIVATION,
        }
    }
}

impl RfwrConfig<3> {
    /// The paper's grid for the Poincaré map: 20 × 20 × 20 fields over d ∈ [−0.2, 0.2] m,
    /// ḋ ∈ [−1, 1] m/s and θ_act ∈ [−0.7, 0.7] rad with D = diag{2256, 90, 185}.
    pub const fn paper_poincare_map() -> Self {
        Self {
            axes: [
                GridAxis {
                    min: -0.2,
                    max: 0.2,
                    count: 20,
                },
                GridAxis {
                    min: -1.0,
                    max: 1.0,
                    count: 20,
                },
                GridAxis {
                    min: -0.7,
                    max: 0.7,
                    count: 20,
                },
            ],
            metric_diag: [2256.0, 90.0, 185.0],
            forgetting: PAPER_FORGETTING,
            p_init: DEFAULT_P_INIT,
            min_activation: DEFAULT_MIN_ACTIVATION,
        }
    }
}

/// The paper's value-function/policy grid ([`RfwrConfig::paper_state_space`]).
impl Default for RfwrConfig<2> {
    fn default() -> Self {
        Self::paper_state_space()
    }
}

/// The paper's Poincaré-map grid ([`RfwrConfig::paper_poincare_map`]).
impl Default for RfwrConfig<3> {
    fn default() -> Self {
        Self::paper_poincare_map()
    }
}

impl<const N: usize> RfwrConfig<N> {
    /// The number of fields of this grid, the product of the axis counts (`None` on overflow).
    pub fn field_count(&self) -> Option<usize> {
        self.axes
            .iter()
            .try_fold(1usize, |n, axis| n.checked_mul(axis.count))
    }

    /// Checks the configuration for an approximator with `field_count` fields.
    pub fn validate(&self, field_count: usize) -> Result<(), ConfigError> {
        for (axis, a) in self.axes.iter().enumerate() {
            if a.count < 2 {
                return Err(ConfigError::TooFewCentres { axis });
            }
            // Written so that NaN bounds fail too.
            if !(a.min.is_finite() && a.max.is_finite() && a.max > a.min) {
                return Err(ConfigError::EmptyRange { axis });
            }
        }
        for (axis, &d) in self.metric_diag.iter().enumerate() {
            if !(d.is_finite() && d > 0.0) {
                return Err(ConfigError::NonPositiveMetric { axis });
            }
        }
        if !(self.forgetting > 0.0 && self.forgetting <= 1.0) {
            return Err(ConfigError::ForgettingOutOfRange);
        }
        if !(self.p_init.is_finite() && self.p_init > 0.0) {
            return Err(ConfigError::NonPositivePInit);
        }
        if !(self.min_activation > 0.0 && self.min_activation < 1.0) {
            return Err(ConfigError::CutoffOutOfRange);
        }
        match self.field_count() {
            Some(grid) if grid == field_count => Ok(()),
            grid => Err(ConfigError::FieldCountMismatch {
                storage: field_count,
                grid,
            }),
        }
    }
}

/// Why an [`RfwrConfig`] was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ConfigError {
    /// The product of the axis counts (`None`: overflows `usize`) differs from the storage K.
    FieldCountMismatch {
        /// The field count K of the storage.
        storage: usize,
        /// The product of the axis counts.
        grid: Option<usize>,
    },
    /// An axis has fewer than two centres, so its spacing is undefined.
    TooFewCentres {
        /// Index of the offending axis.
        axis: usize,
    },
    /// An axis has `max <= min` or a non-finite bound.
    EmptyRange {
        /// Index of the offending axis.
        axis: usize,
    },
    /// A metric entry is zero, negative or not finite.
    NonPositiveMetric {
        /// Index of the offending axis.
        axis: usize,
    },
    /// The forgetting factor λ is not in (0, 1].
    ForgettingOutOfRange,
    /// `p_init` is zero, negative or not finite.
    NonPositivePInit,
    /// `min_activation` is not in (0, 1).
    CutoffOutOfRange,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::FieldCountMismatch {
                storage,
                grid: Some(grid),
            } => write!(f, "grid has {grid} fields but the storage holds {storage}"),
            Self::FieldCountMismatch {
                storage,
                grid: None,
            } => write!(f, "grid field count overflows (storage holds {storage})"),
            Self::TooFewCentres { axis } => write!(f, "axis {axis} needs at least 2 centres"),
            Self::EmptyRange { axis } => {
                write!(f, "axis {axis} needs finite bounds with max > min")
            }
            Self::NonPositiveMetric { axis } => {
                write!(f, "metric entry {axis} must be positive and finite")
            }
            Self::ForgettingOutOfRange => f.write_str("forgetting factor must be in (0, 1]"),
            Self::NonPositivePInit => f.write_str("p_init must be positive and finite"),
            Self::CutoffOutOfRange => f.write_str("min_activation must be in (0, 1)"),
        }
    }
}

impl core::error::Error for ConfigError {}

/// One receptive field's learned state. All zeros is "never trained".
#[derive(Clone, Copy, Debug, PartialEq, Zeroable)]
pub struct Field<const NA: usize, const M: usize> {
    /// Local linear model of eq. (17): `h = wᵀ x̃`; rows 0..N are slopes, row N the offset.
    pub w: SMatrix<f32, NA, M>,
    /// RLS inverse-information matrix of eq. (20); meaningless while `trained` is false.
    pub p: SMatrix<f32, NA, NA>,
    /// False until the first update; an untrained field predicts 0 and starts from `p_init · I`.
    pub trained: bool,
}

/// What an [`Rfwr::update`] did with its sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UpdateStatus {
    /// The fields above the cutoff were updated.
    Updated,
    /// No field is above the cutoff (x is far outside the grid): nothing changed.
    NoActiveField,
    /// The input or the target is not finite: nothing changed.
    NonFiniteInput,
    /// The approximator was never configured ([`Rfwr::reset`] after zeroing): nothing changed.
    NotConfigured,
}

/// Result of one [`Rfwr::update`] or [`Rfwr::update_slice`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UpdateStats {
    /// What happened to the sample.
    pub status: UpdateStatus,
    /// Fields updated by eqs. (19)–(20).
    pub fields_updated: usize,
    /// Fields above the cutoff whose update would not have been finite; left unchanged.
    pub fields_rejected: usize,
    /// Sum of the activations of the fields above the cutoff (of the slice's fields only).
    pub activation_sum: f32,
    /// Fields above the cutoff at x in all, whatever the slice.
    pub fields_active: usize,
}

impl UpdateStats {
    const fn nothing(status: UpdateStatus) -> Self {
        Self {
            status,
            fields_updated: 0,
            fields_rejected: 0,
            activation_sum: 0.0,
            fields_active: 0,
        }
    }
}

/// A run of a sample's fields: the `take` fields from the `skip`-th on, counted in the order
/// the neighbourhood visits them (increasing k). Fields learn independently (eqs. 19–20 touch
/// only their own w and P), so updating every slice of a sample in turn equals one
/// [`Rfwr::update`] bit for bit: a learner can spread an update over several control ticks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FieldSlice {
    /// Fields above the cutoff to pass over first.
    pub skip: usize,
    /// Fields to update after them, at most.
    pub take: usize,
}

impl FieldSlice {
    /// Every field.
    pub const ALL: FieldSlice = FieldSlice {
        skip: 0,
        take: usize::MAX,
    };

    /// Whether fields remain after this slice, of `fields_active` in all.
    pub const fn has_more(&self, fields_active: usize) -> bool {
        fields_active.saturating_sub(self.skip) > self.take
    }
}

// Quantities derived from the configuration at reset; all zeros means "not configured".
#[derive(Clone, Copy, Debug, Zeroable)]
struct Grid<const N: usize> {
    configured: bool,
    spacing: [f32; N],
    inv_spacing: [f32; N],
    // Cutoff radius along each axis, in grid steps.
    reach_steps: [f32; N],
    // Field index k = Σ i_j · stride_j; the last axis is contiguous.
    strides: [usize; N],
    // −2 ln(min_activation): a field is active when q ≤ q_cut.
    q_cut: f32,
}

impl<const N: usize> Grid<N> {
    fn new(config: &RfwrConfig<N>) -> Self {
        let q_cut = -2.0 * libm::logf(config.min_activation);
        let mut grid = Self {
            configured: true,
            spacing: [0.0; N],
            inv_spacing: [0.0; N],
            reach_steps: [0.0; N],
            strides: [0; N],
            q_cut,
        };
        let mut stride = 1usize;
        for i in (0..N).rev() {
            let h = config.axes[i].spacing();
            grid.spacing[i] = h;
            grid.inv_spacing[i] = 1.0 / h;
            grid.reach_steps[i] = libm::sqrtf(q_cut / config.metric_diag[i]) / h;
            grid.strides[i] = stride;
            stride = stride.saturating_mul(config.axes[i].count);
        }
        grid
    }
}

/// Receptive-field weighted regression from `N` inputs to `M` outputs on a fixed grid of `K`
/// fields; `NA` must be `N + 1` (the augmented input of eq. 17).
///
/// Fields are numbered row-major: `k = Σ_i idx_i · Π_(j>i) count_j`, the last axis contiguous;
/// the centre of index `idx_i` on axis i is `min_i + idx_i · spacing_i`.
#[derive(Clone, Zeroable)]
pub struct Rfwr<const N: usize, const NA: usize, const M: usize, const K: usize> {
    config: RfwrConfig<N>,
    grid: Grid<N>,
    fields: [Field<NA, M>; K],
}

impl<const N: usize, const NA: usize, const M: usize, const K: usize> fmt::Debug
    for Rfwr<N, NA, M, K>
{
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Rfwr")
            .field("config", &self.config)
            .field("configured", &self.grid.configured)
            .field("fields", &K)
            .field("trained_fields", &self.trained_count())
            .finish()
    }
}

impl<const N: usize, const NA: usize, const M: usize, const K: usize> Rfwr<N, NA, M, K> {
    #[inline(always)]
    fn check_shape() {
        const {
            assert!(NA == N + 1, "Rfwr<N, NA, M, K>: NA must equal N + 1");
            assert!(
                N >= 1 && M >= 1,
                "Rfwr<N, NA, M, K>: N and M must be at least 1"
            );
        }
    }

    /// A configured approximator with every field untrained. Builds the value on the stack; for
    /// large K use `bytemuck::zeroed_box()` (or a zeroed static) and [`Rfwr::reset`] instead.
    pub fn new(config: RfwrConfig<N>) -> Result<Self, ConfigError> {
        const {
            assert!(
                NA == N + 1 && N >= 1 && M >= 1,
                "Rfwr: need NA == N + 1, N >= 1, M >= 1"
            )
        };
        config.validate(K)?;
        let mut rfwr = Self::zeroed();
        rfwr.reset(config)?;
        Ok(rfwr)
    }

    /// Installs `config` and forgets everything learned, in place. On error nothing changes.
    pub fn reset(&mut self, config: RfwrConfig<N>) -> Result<(), ConfigError> {
        const {
            assert!(
                NA == N + 1 && N >= 1 && M >= 1,
                "Rfwr: need NA == N + 1, N >= 1, M >= 1"
            )
        };
        config.validate(K)?;
        self.config = config;
        self.grid = Grid::new(&config);
        self.fields.fill(Field::zeroed());
        Ok(())
    }

    /// The installed configuration (all zeros before the first [`Rfwr::reset`] of a zeroed value).
    pub fn config(&self) -> &RfwrConfig<N> {
        &self.config
    }

    /// Whether a valid configuration is installed.
    pub fn is_configured(&self) -> bool {
        self.grid.configured
    }

    /// The learned state of every field, in field order (for the parameter blob).
    pub fn fields(&self) -> &[Field<NA, M>] {
        &self.fields
    }

    /// Mutable access to every field's learned state, in field order (for loading a blob).
    pub fn fields_mut(&mut self) -> &mut [Field<NA, M>] {
        &mut self.fields
    }

    /// The local model of field `k` (zeros while untrained), `None` for `k ≥ K`.
    pub fn weights(&self, k: usize) -> Option<&SMatrix<f32, NA, M>> {
        self.fields.get(k).map(|field| &field.w)
    }

    /// Number of fields updated at least once.
    pub fn trained_count(&self) -> usize {
        self.fields.iter().filter(|f| f.trained).count()
    }

    /// The centre c_k of field `k`, `None` for `k ≥ K` or before configuration.
    pub fn centre(&self, k: usize) -> Option<SVector<f32, N>> {
        let idx = self.grid_index(k)?;
        let mut c = SVector::<f32, N>::zeros();
        for i in 0..N {
            c[i] = centre_on_axis(&self.config, &self.grid, i, idx[i]);
        }
        Some(c)
    }

    /// The per-axis grid indices of field `k`, `None` for `k ≥ K` or before configuration.
    pub fn grid_index(&self, k: usize) -> Option<[usize; N]> {
        (self.grid.configured && k < K).then(|| grid_index_of(&self.config, k))
    }

    // `visit(k, a_k, x − c_k)` for every field above the cutoff at x; returns how many.
    fn visit_active(
        &self,
        x: &SVector<f32, N>,
        visit: impl FnMut(usize, f32, &SVector<f32, N>),
    ) -> usize {
        visit_neighbourhood(&self.config, &self.grid, x, FieldSlice::ALL, visit)
    }

    /// Calls `visit(k, a_k)` for every field with activation at or above the cutoff, found by
    /// indexing the grid around x; returns how many there were (0 for non-finite x).
    pub fn for_each_active(&self, x: &SVector<f32, N>, mut visit: impl FnMut(usize, f32)) -> usize {
        if !all_finite(x.as_slice()) {
            return 0;
        }
        self.visit_active(x, |k, a, _| visit(k, a))
    }

    /// Eq. (16): the prediction at x, or `None` when x is not finite, no field is above the
    /// cutoff, or the approximator is not configured.
    pub fn predict_checked(&self, x: &SVector<f32, N>) -> Option<SVector<f32, M>> {
        Self::check_shape();
        if !all_finite(x.as_slice()) {
            return None;
        }
        let mut sum_a = 0.0f32;
        let mut sum_ah = SVector::<f32, M>::zeros();
        self.visit_active(x, |k, a, delta| {
            sum_a += a;
            if let Some(field) = self.fields.get(k).filter(|f| f.trained) {
                sum_ah += local_model(field, delta) * a;
            }
        });
        (sum_a > 0.0).then(|| sum_ah / sum_a)
    }

    /// Eq. (16): the prediction at x; 0 where [`Rfwr::predict_checked`] gives `None`.
    pub fn predict(&self, x: &SVector<f32, N>) -> SVector<f32, M> {
        self.predict_checked(x).unwrap_or_else(SVector::zeros)
    }

    /// Eq. (16) and its analytic Jacobian ∂ŷ/∂x (M × N), or `None` as [`Rfwr::predict_checked`].
    ///
    /// With S = Σ a_k and ∂a_k/∂x = −a_k D (x − c_k):
    /// `∂ŷ/∂x = (1/S) Σ_k a_k [∂h_k/∂x − (h_k − ŷ) (D (x − c_k))ᵀ]`, where ∂h_k/∂x is the slope
    /// block of w_kᵀ. The cutoff makes ŷ jump where a field crosses it; this is the derivative
    /// between those jumps.
    pub fn predict_with_jacobian_checked(
        &self,
        x: &SVector<f32, N>,
    ) -> Option<(SVector<f32, M>, SMatrix<f32, M, N>)> {
        Self::check_shape();
        if !all_finite(x.as_slice()) {
            return None;
        }
        let metric = &self.config.metric_diag;
        let mut sum_a = 0.0f32;
        let mut sum_ah = SVector::<f32, M>::zeros();
        // Σ a ∂h/∂x, Σ a h gᵀ and Σ a g with g = ∂(ln a)/∂x = −D (x − c).
        let mut sum_a_slope = SMatrix::<f32, M, N>::zeros();
        let mut sum_a_h_g = SMatrix::<f32, M, N>::zeros();
        let mut sum_a_g = SVector::<f32, N>::zeros();
        self.visit_active(x, |k, a, delta| {
            let mut g = SVector::<f32, N>::zeros();
            for i in 0..N {
                g[i] = -metric[i] * delta[i];
            }
            sum_a += a;
            sum_a_g += g * a;
            if let Some(field) = self.fields.get(k).filter(|f| f.trained) {
                let h = local_model(field, delta);
                sum_ah += h * a;
                sum_a_h_g += (h * a) * g.transpose();
                for m in 0..M {
                    for i in 0..N {
                        sum_a_slope[(m, i)] += a * field.w[(i, m)];
                    }
                }
            }
        });
        if sum_a <= 0.0 {
            return None;
        }
        let y = sum_ah / sum_a;
        let jacobian = (sum_a_slope + sum_a_h_g - y * sum_a_g.transpose()) / sum_a;
        Some((y, jacobian))
    }

    /// Eq. (16) and ∂ŷ/∂x; zeros where [`Rfwr::predict_with_jacobian_checked`] gives `None`.
    pub fn predict_with_jacobian(
        &self,
        x: &SVector<f32, N>,
    ) -> (SVector<f32, M>, SMatrix<f32, M, N>) {
        self.predict_with_jacobian_checked(x)
            .unwrap_or_else(|| (SVector::zeros(), SMatrix::zeros()))
    }

    /// Eq. (16) evaluated over all K fields with the same cutoff: the reference for the
    /// neighbourhood search, for tests and benches only (K work per call).
    pub fn predict_full_scan(&self, x: &SVector<f32, N>) -> SVector<f32, M> {
        Self::check_shape();
        if !self.grid.configured || !all_finite(x.as_slice()) {
            return SVector::zeros();
        }
        let mut sum_a = 0.0f32;
        let mut sum_ah = SVector::<f32, M>::zeros();
        for (k, field) in self.fields.iter().enumerate() {
            let idx = grid_index_of(&self.config, k);
            if let Some((a, delta)) = activation(&self.config, &self.grid, &idx, x) {
                sum_a += a;
                if field.trained {
                    sum_ah += local_model(field, &delta) * a;
                }
            }
        }
        if sum_a > 0.0 {
            sum_ah / sum_a
        } else {
            SVector::zeros()
        }
    }

    /// Eqs. (19)–(20) for every field above the cutoff with the sample (x, target).
    pub fn update(&mut self, x: &SVector<f32, N>, target: &SVector<f32, M>) -> UpdateStats {
        self.update_slice(x, target, FieldSlice::ALL)
    }

    /// Eqs. (19)–(20) for the fields of `slice` among those above the cutoff with the sample
    /// (x, target); [`UpdateStats::fields_active`] tells whether more remain
    /// ([`FieldSlice::has_more`]).
    pub fn update_slice(
        &mut self,
        x: &SVector<f32, N>,
        target: &SVector<f32, M>,
        slice: FieldSlice,
    ) -> UpdateStats {
        Self::check_shape();
        if !self.grid.configured {
            return UpdateStats::nothing(UpdateStatus::NotConfigured);
        }
        if !all_finite(x.as_slice()) || !all_finite(target.as_slice()) {
            return UpdateStats::nothing(UpdateStatus::NonFiniteInput);
        }
        let config = &self.config;
        let fields = &mut self.fields;
        let mut stats = UpdateStats::nothing(UpdateStatus::Updated);
        stats.fields_active = visit_neighbourhood(config, &self.grid, x, slice, |k, a, delta| {
            stats.activation_sum += a;
            let Some(field) = fields.get_mut(k) else {
                return;
            };
            if rls_update::<N, NA, M>(field, delta, a, target, config) {
                stats.fields_updated += 1;
            } else {
                stats.fields_rejected += 1;
            }
        });
        if stats.fields_active == 0 {
            stats.status = UpdateStatus::NoActiveField;
        }
        stats
    }
}

fn all_finite(values: &[f32]) -> bool {
    values.iter().all(|v| v.is_finite())
}

// Row-major decomposition of a field index; the last axis is contiguous.
fn grid_index_of<const N: usize>(config: &RfwrConfig<N>, k: usize) -> [usize; N] {
    let mut idx = [0usize; N];
    let mut rest = k;
    for i in (0..N).rev() {
        let count = config.axes[i].count.max(1);
        idx[i] = rest % count;
        rest /= count;
    }
    idx
}

// The one formula for a centre coordinate, shared by every evaluation path.
#[inline(always)]
fn centre_on_axis<const N: usize>(
    config: &RfwrConfig<N>,
    grid: &Grid<N>,
    axis: usize,
    index: usize,
) -> f32 {
    config.axes[axis].min + index as f32 * grid.spacing[axis]
}

// The exponent of eq. (18) for the field at grid indices `idx`: `Some((q, x − c))` with
// q = (x − c)ᵀ D (x − c) when the field is at or above the cutoff (q ≤ −2 ln a_min), else
// `None`. The one activation predicate of the module.
#[inline(always)]
fn exponent<const N: usize>(
    config: &RfwrConfig<N>,
    grid: &Grid<N>,
    idx: &[usize; N],
    x: &SVector<f32, N>,
) -> Option<(f32, SVector<f32, N>)> {
    let mut delta = SVector::<f32, N>::zeros();
    let mut q = 0.0f32;
    for i in 0..N {
        let d = x[i] - centre_on_axis(config, grid, i, idx[i]);
        delta[i] = d;
        q += config.metric_diag[i] * d * d;
    }
    (q <= grid.q_cut).then_some((q, delta))
}

// Eq. (18): `Some((a, x − c))` for a field at or above the cutoff, else `None`.
#[inline(always)]
fn activation<const N: usize>(
    config: &RfwrConfig<N>,
    grid: &Grid<N>,
    idx: &[usize; N],
    x: &SVector<f32, N>,
) -> Option<(f32, SVector<f32, N>)> {
    exponent(config, grid, idx, x).map(|(q, delta)| (libm::expf(-0.5 * q), delta))
}

// Eq. (17): h = wᵀ x̃ with x̃ = (δᵀ, 1)ᵀ, written without building x̃.
#[inline(always)]
fn local_model<const N: usize, const NA: usize, const M: usize>(
    field: &Field<NA, M>,
    delta: &SVector<f32, N>,
) -> SVector<f32, M> {
    let mut h = SVector::<f32, M>::zeros();
    for m in 0..M {
        let mut acc = field.w[(N, m)];
        for i in 0..N {
            acc += field.w[(i, m)] * delta[i];
        }
        h[m] = acc;
    }
    h
}

// Walks the grid indices whose per-axis distance to x is within the cutoff radius (an odometer
// over per-axis ranges, last axis fastest, so fields come in increasing k as in a full scan) and
// calls `visit(k, a_k, x − c_k)` for those of `slice` among the fields passing the full
// activation check; returns how many passed it. Fields outside the slice cost no exponential.
fn visit_neighbourhood<const N: usize>(
    config: &RfwrConfig<N>,
    grid: &Grid<N>,
    x: &SVector<f32, N>,
    slice: FieldSlice,
    mut visit: impl FnMut(usize, f32, &SVector<f32, N>),
) -> usize {
    if !grid.configured {
        return 0;
    }
    let mut lo = [0usize; N];
    let mut hi = [0usize; N];
    for i in 0..N {
        let last = (config.axes[i].count - 1) as f32;
        let t = (x[i] - config.axes[i].min) * grid.inv_spacing[i];
        let reach = grid.reach_steps[i] + RANGE_SLACK_STEPS;
        let first = libm::ceilf(t - reach);
        let end = libm::floorf(t + reach);
        // Also catches x so far out that t is infinite.
        if !(end >= 0.0 && first <= last) {
            return 0;
        }
        lo[i] = first.max(0.0) as usize;
        hi[i] = end.min(last) as usize;
    }
    let mut idx = lo;
    let mut visited = 0;
    loop {
        if let Some((q, delta)) = exponent(config, grid, &idx, x) {
            if visited >= slice.skip && visited - slice.skip < slice.take {
                let k = idx.iter().zip(&grid.strides).map(|(i, s)| i * s).sum();
                visit(k, libm::expf(-0.5 * q), &delta);
            }
            visited += 1;
        }
        // Advance the odometer, last axis fastest.
        let mut axis = N;
        loop {
            if axis == 0 {
                return visited;
            }
            axis -= 1;
            if idx[axis] < hi[axis] {
                idx[axis] += 1;
                break;
            }
            idx[axis] = lo[axis];
        }
    }
}

// Eqs. (19)–(20) for one field with activation `a`; false (field unchanged) when the result would
// not be finite. A never-trained field starts from w = 0, P = p_init · I.
fn rls_update<const N: usize, const NA: usize, const M: usize>(
    field: &mut Field<NA, M>,
    delta: &SVector<f32, N>,
    a: f32,
    target: &SVector<f32, M>,
    config: &RfwrConfig<N>,
) -> bool {
    let (w, p) = if field.trained {
        (field.w, field.p)
    } else {
        (
            SMatrix::<f32, NA, M>::zeros(),
            SMatrix::<f32, NA, NA>::identity() * config.p_init,
        )
    };
    let mut xt = SVector::<f32, NA>::zeros();
    for i in 0..N {
        xt[i] = delta[i];
    }
    xt[N] = 1.0;
    let lambda = config.forgetting;
    let p_xt = p * xt;
    // Eq. (20) with λ/a (see the module doc); the gain a·P_new·x̃ of eq. (19) equals P x̃ / denom.
    let denom = lambda / a + xt.dot(&p_xt);
    if !(denom.is_finite() && denom > 0.0) {
        return false;
    }
    // Reciprocals once, products after: a division is 14 cycles on the Cortex-M4F, a product 1.
    let gain = p_xt * (1.0 / denom);
    let error = target - w.transpose() * xt;
    let new_w = w + gain * error.transpose();
    let mut new_p = (p - gain * p_xt.transpose()) * (1.0 / lambda);
    // Keep P symmetric against f32 rounding.
    new_p = (new_p + new_p.transpose()) * 0.5;
    // Anti-windup: forgetting must not make a field less certain than its prior (trace P₀);
    // never active with λ = 1, where the trace only shrinks.
    let trace_cap = NA as f32 * config.p_init;
    let trace = new_p.trace();
    if trace > trace_cap {
        new_p *= trace_cap / trace;
    }
    if !all_finite(new_p.as_slice()) || !all_finite(new_w.as_slice()) {
        return false;
    }
    field.w = new_w;
    field.p = new_p;
    field.trained = true;
    true
}

#[cfg(test)]
mod tests {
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
            let q = f64::from(config.metric_diag[0]) * d0 * d0
                + f64::from(config.metric_diag[1]) * d1 * d1;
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

    fn noisy_samples(
        seed: u64,
        n: usize,
        config: &RfwrConfig<2>,
    ) -> Vec<(Vector2<f32>, Vector2<f32>)> {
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
            let (w_printed, _) =
                batch_solution(&samples, &centre, &config, |a| lambda * lambda / a);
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
        std::println!(
            "20x20 grid: {mean:.1} fields per call (max {max}), ellipse area {volume:.1}"
        );
        assert!((mean - volume).abs() < 0.05 * volume);
        assert!(max <= 49);
        let mut map: Box<Map> = bytemuck::zeroed_box();
        map.reset(RfwrConfig::paper_poincare_map()).unwrap();
        let (mean, max, volume) = mean_neighbourhood(&*map, 92);
        std::println!(
            "20x20x20 grid: {mean:.1} fields per call (max {max}), ellipsoid {volume:.1}"
        );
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
}
