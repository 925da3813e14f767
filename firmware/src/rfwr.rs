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

mod storage;

pub use storage::{DenseFields, FieldStorage, Learned, PoolUsage, SparseFields, StoreError};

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
    /// Fields above the cutoff left untrained because the storage had no room for them
    /// ([`SparseFields`] with its pool full; always 0 for [`DenseFields`]).
    pub fields_unstored: usize,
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
            fields_unstored: 0,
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

/// Receptive-field weighted regression from `N` inputs to `M` outputs on a fixed grid whose
/// fields' learned state lives in the storage `S` ([`FieldStorage`]: [`DenseFields`],
/// [`SparseFields`]); `NA` must be `N + 1` (the augmented input of eq. 17). Every line of the
/// maths is here, whatever the storage: [`Rfwr`] and [`SparseRfwr`] differ only in where a
/// field's `w` and `P` are kept.
///
/// Fields are numbered row-major: `k = Σ_i idx_i · Π_(j>i) count_j`, the last axis contiguous;
/// the centre of index `idx_i` on axis i is `min_i + idx_i · spacing_i`.
#[derive(Clone, Zeroable)]
pub struct RfwrWith<const N: usize, const NA: usize, const M: usize, S> {
    config: RfwrConfig<N>,
    grid: Grid<N>,
    store: S,
}

/// RFWR on a fixed grid of `K` fields, every field stored ([`DenseFields`]).
pub type Rfwr<const N: usize, const NA: usize, const M: usize, const K: usize> =
    RfwrWith<N, NA, M, DenseFields<NA, M, K>>;

/// RFWR on a fixed grid of `K` fields, at most `P` of them stored, allocated from a pool as
/// they learn ([`SparseFields`]); `L = NA·(NA + 1)/2`, the packed upper triangle of a field's
/// RLS matrix (checked at compile time).
pub type SparseRfwr<
    const N: usize,
    const NA: usize,
    const M: usize,
    const K: usize,
    const P: usize,
    const L: usize,
> = RfwrWith<N, NA, M, SparseFields<NA, M, K, P, L>>;

impl<const N: usize, const NA: usize, const M: usize, S: FieldStorage<NA, M>> fmt::Debug
    for RfwrWith<N, NA, M, S>
{
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Rfwr")
            .field("config", &self.config)
            .field("configured", &self.grid.configured)
            .field("fields", &S::GRID_FIELDS)
            .field("capacity", &self.store.capacity())
            .field("trained_fields", &self.trained_count())
            .finish()
    }
}

impl<const N: usize, const NA: usize, const M: usize, const K: usize> Rfwr<N, NA, M, K> {
    /// The learned state of every field, in field order (for the parameter blob).
    pub fn fields(&self) -> &[Field<NA, M>] {
        self.store.fields()
    }

    /// Mutable access to every field's learned state, in field order (for loading a blob).
    pub fn fields_mut(&mut self) -> &mut [Field<NA, M>] {
        self.store.fields_mut()
    }
}

impl<const N: usize, const NA: usize, const M: usize, S: FieldStorage<NA, M>>
    RfwrWith<N, NA, M, S>
{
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
    pub fn new(config: RfwrConfig<N>) -> Result<Self, ConfigError>
    where
        S: Zeroable,
    {
        const {
            assert!(
                NA == N + 1 && N >= 1 && M >= 1,
                "Rfwr: need NA == N + 1, N >= 1, M >= 1"
            )
        };
        config.validate(S::GRID_FIELDS)?;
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
        config.validate(S::GRID_FIELDS)?;
        self.config = config;
        self.grid = Grid::new(&config);
        self.store.clear();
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

    /// Where the fields' learned state is kept.
    pub fn storage(&self) -> &S {
        &self.store
    }

    /// The learned state of field `k` if it is trained, by value (a sparse storage keeps it
    /// packed); `None` while untrained or for `k ≥ K`.
    pub fn trained_field(&self, k: usize) -> Option<Field<NA, M>> {
        self.store.trained(k)
    }

    /// The local model of field `k` (zeros while untrained), `None` for `k ≥ K`.
    pub fn weights(&self, k: usize) -> Option<SMatrix<f32, NA, M>> {
        (k < S::GRID_FIELDS).then(|| {
            self.store
                .trained_weights(k)
                .map_or_else(SMatrix::zeros, |w| *w)
        })
    }

    /// Number of fields updated at least once.
    pub fn trained_count(&self) -> usize {
        self.store.trained_count()
    }

    /// Sets the learned state of field `k` to `field` (loading a saved state);
    /// [`StoreError::NoRoom`]: the storage is full and field `k` not stored yet.
    pub fn store_field(&mut self, k: usize, field: &Field<NA, M>) -> Result<(), StoreError> {
        self.store.store(k, field)
    }

    /// Fields stored, of how many, and the updates skipped for lack of room.
    pub fn usage(&self) -> PoolUsage {
        self.store.usage()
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
        (self.grid.configured && k < S::GRID_FIELDS).then(|| grid_index_of(&self.config, k))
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
            if let Some(w) = self.store.trained_weights(k) {
                sum_ah += local_model(w, delta) * a;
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
            if let Some(w) = self.store.trained_weights(k) {
                let h = local_model(w, delta);
                sum_ah += h * a;
                sum_a_h_g += (h * a) * g.transpose();
                for m in 0..M {
                    for i in 0..N {
                        sum_a_slope[(m, i)] += a * w[(i, m)];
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
        for k in 0..S::GRID_FIELDS {
            let idx = grid_index_of(&self.config, k);
            if let Some((a, delta)) = activation(&self.config, &self.grid, &idx, x) {
                sum_a += a;
                if let Some(w) = self.store.trained_weights(k) {
                    sum_ah += local_model(w, &delta) * a;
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
        let store = &mut self.store;
        let mut stats = UpdateStats::nothing(UpdateStatus::Updated);
        stats.fields_active = visit_neighbourhood(config, &self.grid, x, slice, |k, a, delta| {
            stats.activation_sum += a;
            match store.learn(k, |field| {
                rls_update::<N, NA, M>(field, delta, a, target, config)
            }) {
                Learned::Updated => stats.fields_updated += 1,
                Learned::Rejected => stats.fields_rejected += 1,
                Learned::NoRoom => stats.fields_unstored += 1,
                Learned::OutOfGrid => {}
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
    w: &SMatrix<f32, NA, M>,
    delta: &SVector<f32, N>,
) -> SVector<f32, M> {
    let mut h = SVector::<f32, M>::zeros();
    for m in 0..M {
        let mut acc = w[(N, m)];
        for i in 0..N {
            acc += w[(i, m)] * delta[i];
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
mod sparse_tests;
#[cfg(test)]
mod tests;
