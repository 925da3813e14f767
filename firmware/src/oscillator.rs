//! The phase oscillator: phase φ, walking-frequency estimate ω̂ and adaptive phase resetting
//! (Section II-A, eqs. 1–4).
//!
//! The controller's clock is a phase φ ∈ [0, 2π) that advances at the estimated frequency ω̂,
//! dφ/dt = ω̂. Section III defines φ = 0 as the right foot's touchdown, so on the 5-link robot the
//! right leg is the stance leg for φ ∈ [0, π) and the left leg for φ ∈ [π, 2π). At each
//! touchdown two optional corrections run:
//!
//! - **Frequency adaptation** (eqs. 1–2), when [`OscillatorConfig::adapt_frequency`] is set: the
//!   measured half-cycle period T (one foot fall to the other) gives the target ω* = π/T, and
//!   ω̂ ← ω̂ + K_ω(ω* − ω̂). After n touchdowns of constant period the error is
//!   (1 − K_ω)ⁿ(ω̂₀ − ω*). Periods outside
//!   [[`min_half_period_s`](OscillatorConfig::min_half_period_s),
//!   [`max_half_period_s`](OscillatorConfig::max_half_period_s)], non-finite ones and those of a
//!   touchdown of the same leg as the previous one are rejected as spurious.
//! - **Adaptive phase resetting** (eqs. 3–4), when [`OscillatorConfig::reset_phase`] is set: the
//!   touching-down leg's average phase moves towards the phase at which it touched down,
//!   φ̄ ← φ̄ + K_φ·wrap(φ − φ̄) with the error wrapped to (−π, π], and φ ← φ̄.
//!
//! With both off (the paper's fixed-frequency comparisons) φ = ω̂t mod 2π.
//!
//! # Poincaré sections
//!
//! The learner runs at φ = π/2 and φ = 3π/2 ([`Section`]) and needs exactly one section per half
//! cycle, alternating. A phase reset jumps φ by −(1 − K_φ)·wrap(φ − φ̄), at most (1 − K_φ)π < π,
//! so it can jump over at most one section phase:
//!
//! - **backwards** (a late touchdown) over a section that already fired: the phase will cross
//!   that section phase a second time, and a plain crossing test would report it twice;
//! - **forwards** (an early touchdown) over the pending section: a plain test on
//!   [`Oscillator::advance`] would never see it, and that half cycle would have no section.
//!
//! The oscillator therefore keeps the next expected section itself. [`Oscillator::advance`]
//! reports a section only when φ moves forwards past the expected one, which then flips to the
//! other; a forward reset jump past the expected section reports it in
//! [`TouchdownUpdate::section`]. A backward jump reports nothing, and the re-crossing that follows
//! does not fire because the other section is now expected. Sections thus strictly alternate,
//! and each section phase π/2 + kπ fires once, when the unwrapped phase first reaches it (a
//! ratchet). On a steady gait that is one section between consecutive touchdowns. On a very
//! irregular one (half periods spread ±70 %) eq. (2) averages π/T, which exceeds π/mean(T), so
//! the phase runs ahead of the touchdowns, φ̄ drifts forwards, and sections (one per π of phase)
//! outnumber touchdowns. [`crossed`] is the plain test, for callers that track phase
//! themselves.
//!
//! # Choices
//!
//! - The phase is integrated (φ += ω̂·dt) rather than computed as φ = ω̂ₙt as Section II-B writes
//!   it: with ω̂ adapting, ω̂ₙt would jump by Δω̂·t at every update, a jump that grows with t.
//! - The paper uses T for two things: the half-cycle period in eq. (1), and the full cycle in
//!   II-B (T = 0.63 s with ω̂ = 10 rad/s, 2π/0.63 ≈ 10) and IV-A (T = 0.79 s with ω = 8.0 rad/s,
//!   2π/0.79 ≈ 8). Here `half_period_s` is always the half cycle of eq. (1), ω* = π/T.

use core::f32::consts::{FRAC_PI_2, PI, TAU};

use footfall_hal::types::Leg;
use serde::{Deserialize, Serialize};

// Accepted half periods are within this factor of the nominal one, π/ω̂₀ (both ways): wide
// enough for the paper's slope changes (its Fig. 5 adapts by well under 2×), narrow enough to
// reject contact chatter (a few ms) and a robot stopped in double support.
const HALF_PERIOD_WINDOW: f32 = 2.5;

/// Wraps an angle into [0, 2π). Non-finite input stays non-finite.
pub fn wrap_two_pi(angle_rad: f32) -> f32 {
    // Already inside, as the phase is on nearly every tick: the formula below gives the angle
    // itself there (angle/2π rounds below 1, so the floor is 0), without `floorf`, which is
    // software on a Cortex-M4F.
    if (0.0..TAU).contains(&angle_rad) {
        return angle_rad;
    }
    let r = angle_rad - TAU * libm::floorf(angle_rad / TAU);
    // Rounding can land exactly on 2π (e.g. for a tiny negative input) or a hair below 0.
    if r >= TAU {
        r - TAU
    } else if r < 0.0 {
        0.0
    } else {
        r
    }
}

/// Wraps an angle into (−π, π]. Non-finite input stays non-finite.
pub fn wrap_pi(angle_rad: f32) -> f32 {
    PI - wrap_two_pi(PI - angle_rad)
}

/// Whether `target_rad` lies in the forward arc `(from_rad, from_rad + delta_rad]` on the circle.
/// `delta_rad ≤ 0` (no motion, or backwards) never crosses.
fn crossed_forward(from_rad: f32, delta_rad: f32, target_rad: f32) -> bool {
    if delta_rad.is_nan() || delta_rad <= 0.0 {
        return false;
    }
    let ahead = wrap_two_pi(target_rad - from_rad);
    ahead > 0.0 && ahead <= delta_rad
}

/// Whether the phase crossed `target_rad` going forwards from `prev_phase_rad` to
/// `new_phase_rad`, across the 2π wrap if need be.
///
/// The motion is taken to be the shortest signed displacement wrap(new − prev) ∈ (−π, π]: a
/// forward step crosses the targets in (prev, new]; a backward step (a phase reset jumping back)
/// crosses nothing. This is the motion of one tick (ω̂·dt ≈ 0.01 rad at 1 kHz) and of a phase
/// reset (at most (1 − K_φ)π); a forward motion of π or more cannot be told from a backward
/// one and must not be passed here. Starting exactly on the target is not a crossing (it was
/// crossed when the phase arrived there).
pub fn crossed(prev_phase_rad: f32, new_phase_rad: f32, target_rad: f32) -> bool {
    // The forward distance to `new` and to `target`, computed alike so that `new == target`
    // compares equal; more than π forwards is a backward step.
    let forward_rad = wrap_two_pi(new_phase_rad - prev_phase_rad);
    forward_rad <= PI && crossed_forward(prev_phase_rad, forward_rad, target_rad)
}

/// A Poincaré section of the walking cycle (Section III-A.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Section {
    /// φ = π/2: the middle of the right leg's stance; the policy picks the left knee's θ_act.
    Mid0,
    /// φ = 3π/2: the middle of the left leg's stance; the policy picks the right knee's θ_act.
    Mid1,
}

impl Section {
    /// Both sections, in the order the phase meets them from φ = 0.
    pub const BOTH: [Section; 2] = [Section::Mid0, Section::Mid1];

    /// The section's phase, rad.
    pub const fn phase_rad(self) -> f32 {
        match self {
            Section::Mid0 => FRAC_PI_2,
            Section::Mid1 => 3.0 * FRAC_PI_2,
        }
    }

    /// The other section: the one that follows this one.
    pub const fn other(self) -> Section {
        match self {
            Section::Mid0 => Section::Mid1,
            Section::Mid1 => Section::Mid0,
        }
    }

    /// The stance leg at this section (Section III: φ = 0 is the right touchdown).
    pub const fn stance_leg(self) -> Leg {
        match self {
            Section::Mid0 => Leg::Right,
            Section::Mid1 => Leg::Left,
        }
    }

    /// The swing leg at this section: the leg whose knee target θ_act the policy chooses here.
    pub const fn swing_leg(self) -> Leg {
        self.stance_leg().other()
    }

    /// The first section the phase reaches strictly after `phase_rad`.
    pub fn next_after(phase_rad: f32) -> Section {
        let phase_rad = wrap_two_pi(phase_rad);
        if (FRAC_PI_2..3.0 * FRAC_PI_2).contains(&phase_rad) {
            Section::Mid1
        } else {
            Section::Mid0
        }
    }
}

/// Configuration of the oscillator (persisted; fixed during a run).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OscillatorConfig {
    /// Initial frequency estimate ω̂₀, rad/s (the fixed frequency when not adapting).
    pub omega_init_rad_s: f32,
    /// Frequency adaptation gain K_ω of eq. (2), in [0, 1].
    pub k_omega: f32,
    /// Phase adaptation gain K_φ of eq. (3), in [0, 1].
    pub k_phi: f32,
    /// Initial average phase φ̄ per leg, rad, in [`Leg::BOTH`] order (left, right): the phase a
    /// touchdown of that leg resets to.
    pub phi_bar_init_rad: [f32; 2],
    /// Apply eqs. (1)–(2) at touchdowns.
    pub adapt_frequency: bool,
    /// Apply eqs. (3)–(4) at touchdowns.
    pub reset_phase: bool,
    /// Shortest half period accepted by eq. (1), s; shorter ones are spurious (contact chatter).
    pub min_half_period_s: f32,
    /// Longest half period accepted by eq. (1), s; longer ones are spurious (a stalled gait).
    pub max_half_period_s: f32,
}

/// How much later than the nominal touchdown (π left, 0 right) the 5-link robot's φ̄ starts
/// under the adaptation of Section IV-B, rad.
///
/// With the stiff servo of the learning runs the adapted frequency has two attractors: a walk at
/// ω̂ ≈ 7.3–7.8 rad/s with touchdowns ≈ 0.6 rad after the nominal phase, and a march on the spot
/// at ω̂ ≈ 13–19 rad/s with touchdowns before it, where each early touchdown resets the phase
/// forward and raises ω̂. φ̄ started at the nominal phase ends in the march for 20 of 20 learned
/// policies; started 0.5–0.8 rad late it walks for 14–19 of them, 19 at 0.6 (docs/choices.md,
/// "The learned 5-link robot with timing adaptation"). II-B's 3-link robot starts φ̄ 1.0 rad
/// late.
pub const FIVE_LINK_PHI_BAR_OFFSET_RAD: f32 = 0.6;

impl OscillatorConfig {
    /// The 5-link robot while learning (Section IV-A): ω = 8.0 rad/s fixed, no phase resetting,
    /// φ = 0 at the right touchdown (φ̄ = π for the left leg, 0 for the right).
    pub fn five_link_fixed() -> Self {
        let omega_init_rad_s = 8.0;
        let (min_half_period_s, max_half_period_s) = period_window(omega_init_rad_s);
        OscillatorConfig {
            omega_init_rad_s,
            k_omega: 0.3,
            k_phi: 0.3,
            // Section III: φ = 0 is the right foot's touchdown, so the left one is at π.
            phi_bar_init_rad: [PI, 0.0],
            adapt_frequency: false,
            reset_phase: false,
            min_half_period_s,
            max_half_period_s,
        }
    }

    /// The learned 5-link controller with timing adaptation (Section IV-B): frequency
    /// adaptation and adaptive phase resetting, K_ω = K_φ = 0.3.
    ///
    /// Section IV-B gives φ̄ = 1.0 for the left leg and π + 1.0 for the right; that contradicts
    /// Section III's φ = 0 at the right touchdown (it would reset the phase to the middle of the
    /// right leg's swing pattern at its own touchdown) and reads like the 3-link values of II-B
    /// with the legs swapped. This keeps the legs of Section III and Table III (π for the left
    /// leg, 0 for the right) and, like II-B's 3-link values, starts φ̄ later than the nominal
    /// touchdown, by [`FIVE_LINK_PHI_BAR_OFFSET_RAD`].
    pub fn five_link_adaptive() -> Self {
        let offset = FIVE_LINK_PHI_BAR_OFFSET_RAD;
        OscillatorConfig {
            adapt_frequency: true,
            reset_phase: true,
            phi_bar_init_rad: [PI + offset, offset],
            ..Self::five_link_fixed()
        }
    }

    /// The 3-link robot of Section II-B without timing estimation: ω̂ = 10 rad/s fixed, φ = ω̂t.
    pub fn three_link_fixed() -> Self {
        let omega_init_rad_s = 10.0;
        let (min_half_period_s, max_half_period_s) = period_window(omega_init_rad_s);
        OscillatorConfig {
            omega_init_rad_s,
            k_omega: 0.3,
            k_phi: 0.3,
            // Section II-B: φ̄ = π + 1.0 for the left leg, 1.0 for the right.
            phi_bar_init_rad: [PI + 1.0, 1.0],
            adapt_frequency: false,
            reset_phase: false,
            min_half_period_s,
            max_half_period_s,
        }
    }

    /// The 3-link robot of Section II-B with timing estimation: ω̂₀ = 10 rad/s, φ̄ = 1.0 for the
    /// right leg and π + 1.0 for the left, K_ω = K_φ = 0.3.
    pub fn three_link_adaptive() -> Self {
        OscillatorConfig {
            adapt_frequency: true,
            reset_phase: true,
            ..Self::three_link_fixed()
        }
    }

    /// The nominal half period π/ω̂₀, s.
    pub fn nominal_half_period_s(&self) -> f32 {
        PI / self.omega_init_rad_s
    }

    /// Checks the configuration.
    pub fn validate(&self) -> Result<(), OscillatorConfigError> {
        if !(self.omega_init_rad_s.is_finite() && self.omega_init_rad_s > 0.0) {
            return Err(OscillatorConfigError::Frequency);
        }
        let gain_ok = |k: f32| (0.0..=1.0).contains(&k);
        if !(gain_ok(self.k_omega) && gain_ok(self.k_phi)) {
            return Err(OscillatorConfigError::Gain);
        }
        if !self.phi_bar_init_rad.iter().all(|p| p.is_finite()) {
            return Err(OscillatorConfigError::AveragePhase);
        }
        let (lo, hi) = (self.min_half_period_s, self.max_half_period_s);
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo < hi) {
            return Err(OscillatorConfigError::PeriodWindow);
        }
        let nominal = self.nominal_half_period_s();
        if !(lo <= nominal && nominal <= hi) {
            return Err(OscillatorConfigError::FrequencyOutsideWindow);
        }
        Ok(())
    }
}

impl Default for OscillatorConfig {
    /// The 5-link learning setup, [`OscillatorConfig::five_link_fixed`].
    fn default() -> Self {
        Self::five_link_fixed()
    }
}

fn period_window(omega_rad_s: f32) -> (f32, f32) {
    let nominal_s = PI / omega_rad_s;
    (
        nominal_s / HALF_PERIOD_WINDOW,
        nominal_s * HALF_PERIOD_WINDOW,
    )
}

/// What is wrong with an [`OscillatorConfig`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum OscillatorConfigError {
    /// ω̂₀ is not finite and positive.
    Frequency,
    /// K_ω or K_φ is outside [0, 1].
    Gain,
    /// An initial average phase is not finite.
    AveragePhase,
    /// The half-period window is not 0 < min < max, finite.
    PeriodWindow,
    /// The nominal half period π/ω̂₀ lies outside the accepted window.
    FrequencyOutsideWindow,
}

impl core::fmt::Display for OscillatorConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            OscillatorConfigError::Frequency => "initial frequency must be finite and positive",
            OscillatorConfigError::Gain => "adaptation gains must be in [0, 1]",
            OscillatorConfigError::AveragePhase => "initial average phases must be finite",
            OscillatorConfigError::PeriodWindow => {
                "half-period window must satisfy 0 < min < max, finite"
            }
            OscillatorConfigError::FrequencyOutsideWindow => {
                "nominal half period lies outside the accepted window"
            }
        })
    }
}

impl core::error::Error for OscillatorConfigError {}

/// The oscillator's learned and running state: what [`Oscillator::state`] saves and
/// [`Oscillator::set_state`] restores (serialised with the learned parameters).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OscillatorState {
    /// Phase φ, rad, in [0, 2π).
    pub phase_rad: f32,
    /// Frequency estimate ω̂, rad/s.
    pub omega_hat_rad_s: f32,
    /// Average phase φ̄ per leg, rad, in [0, 2π), [`Leg::BOTH`] order.
    pub phi_bar_rad: [f32; 2],
}

/// A rejected [`OscillatorState`]: a value is not finite, or ω̂ is not positive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct InvalidOscillatorState;

impl core::fmt::Display for InvalidOscillatorState {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("oscillator state must be finite with a positive frequency")
    }
}

impl core::error::Error for InvalidOscillatorState {}

/// Why a measured half period was not used by eq. (1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PeriodRejection {
    /// The period is NaN or infinite.
    NotFinite,
    /// Shorter than [`OscillatorConfig::min_half_period_s`] (or negative).
    TooShort,
    /// Longer than [`OscillatorConfig::max_half_period_s`].
    TooLong,
    /// The same leg touched down twice in a row: not a half cycle (a bounce, or a missed
    /// touchdown of the other leg).
    SameLeg,
}

/// What a touchdown did to ω̂ (eqs. 1–2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FrequencyUpdate {
    /// Frequency adaptation is off; ω̂ unchanged.
    Fixed,
    /// No period was given (the first touchdown of a run); ω̂ unchanged.
    NoPeriod,
    /// The period was spurious; ω̂ unchanged.
    Rejected(PeriodRejection),
    /// Eq. (2) ran.
    Adapted {
        /// ω* = π/T of eq. (1), rad/s.
        target_rad_s: f32,
        /// The new estimate ω̂, rad/s.
        omega_hat_rad_s: f32,
    },
}

/// What a touchdown did to φ and φ̄ (eqs. 3–4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PhaseUpdate {
    /// Phase resetting is off; φ runs on.
    Fixed,
    /// Eqs. (3)–(4) ran.
    Reset {
        /// The phase error wrap(φ − φ̄) ∈ (−π, π] before the update, rad; positive when the
        /// touchdown came late.
        error_rad: f32,
        /// The leg's new average phase φ̄, rad, which is also the new phase.
        phi_bar_rad: f32,
        /// The signed jump of the phase, −(1 − K_φ)·error, rad.
        jump_rad: f32,
    },
}

/// What [`Oscillator::on_touchdown`] changed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TouchdownUpdate {
    /// The leg that touched down.
    pub leg: Leg,
    /// The frequency update.
    pub frequency: FrequencyUpdate,
    /// The phase update.
    pub phase: PhaseUpdate,
    /// The expected section, if the reset jumped forwards past it (an early touchdown). The
    /// caller treats it as reached now.
    pub section: Option<Section>,
}

/// The phase oscillator of eqs. (1)–(4). Small and `Copy`; time is passed in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Oscillator {
    config: OscillatorConfig,
    state: OscillatorState,
    // The section that fires next; see the module doc.
    next_section: Section,
    // The leg of the previous touchdown, to reject same-leg "half periods".
    last_touchdown: Option<Leg>,
    // The rounding error of the last phase addition (compensated summation), rad.
    phase_carry_rad: f32,
}

impl Oscillator {
    /// An oscillator at φ = 0 (the right touchdown on the 5-link robot; t = 0 in II-B's
    /// φ = ω̂t) with ω̂ = ω̂₀ and φ̄ = φ̄₀.
    ///
    /// The configuration is trusted (the built-in constructors are valid); use
    /// [`Oscillator::try_new`] for one read from a file.
    pub fn new(config: OscillatorConfig) -> Self {
        Oscillator {
            config,
            state: OscillatorState {
                phase_rad: 0.0,
                omega_hat_rad_s: config.omega_init_rad_s,
                phi_bar_rad: config.phi_bar_init_rad.map(wrap_two_pi),
            },
            next_section: Section::next_after(0.0),
            last_touchdown: None,
            phase_carry_rad: 0.0,
        }
    }

    /// [`Oscillator::new`] after checking the configuration.
    pub fn try_new(config: OscillatorConfig) -> Result<Self, OscillatorConfigError> {
        config.validate()?;
        Ok(Self::new(config))
    }

    /// The configuration.
    pub fn config(&self) -> &OscillatorConfig {
        &self.config
    }

    /// The phase φ, rad, in [0, 2π).
    pub fn phase_rad(&self) -> f32 {
        self.state.phase_rad
    }

    /// The frequency estimate ω̂ = dφ/dt, rad/s.
    pub fn omega_hat_rad_s(&self) -> f32 {
        self.state.omega_hat_rad_s
    }

    /// The average phase φ̄ of `leg`, rad, in [0, 2π).
    pub fn phi_bar_rad(&self, leg: Leg) -> f32 {
        self.state.phi_bar_rad[leg.index()]
    }

    /// The section that will be reported next.
    pub fn next_section(&self) -> Section {
        self.next_section
    }

    /// The state to save.
    pub fn state(&self) -> OscillatorState {
        self.state
    }

    /// Restores a saved state (phases are wrapped into [0, 2π)). The next section is the first
    /// one ahead of the restored phase, and the next period is not checked against a previous
    /// touchdown leg. A state with a non-finite value or ω̂ ≤ 0 is refused and nothing changes.
    pub fn set_state(&mut self, state: OscillatorState) -> Result<(), InvalidOscillatorState> {
        let finite = state.phase_rad.is_finite()
            && state.omega_hat_rad_s.is_finite()
            && state.phi_bar_rad.iter().all(|p| p.is_finite());
        if !(finite && state.omega_hat_rad_s > 0.0) {
            return Err(InvalidOscillatorState);
        }
        self.state = OscillatorState {
            phase_rad: wrap_two_pi(state.phase_rad),
            omega_hat_rad_s: state.omega_hat_rad_s,
            phi_bar_rad: state.phi_bar_rad.map(wrap_two_pi),
        };
        self.next_section = Section::next_after(self.state.phase_rad);
        self.last_touchdown = None;
        self.phase_carry_rad = 0.0;
        Ok(())
    }

    /// Starts a new run at `phase_rad` (wrapped), keeping the learned ω̂ and φ̄. A non-finite
    /// phase starts at 0.
    pub fn restart(&mut self, phase_rad: f32) {
        let phase_rad = if phase_rad.is_finite() {
            wrap_two_pi(phase_rad)
        } else {
            0.0
        };
        self.state.phase_rad = phase_rad;
        self.next_section = Section::next_after(phase_rad);
        self.last_touchdown = None;
        self.phase_carry_rad = 0.0;
    }

    /// Advances the phase by ω̂·dt, wrapped into [0, 2π). Returns the expected section if the
    /// phase moved past it. A negative or non-finite `dt_s` changes nothing.
    ///
    /// At most one section is reported per call; ω̂·dt must stay below π for none to be
    /// skipped (at 1 kHz it is ~0.01 rad).
    pub fn advance(&mut self, dt_s: f32) -> Option<Section> {
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return None;
        }
        let delta_rad = self.state.omega_hat_rad_s * dt_s;
        let prev_rad = self.state.phase_rad;
        // Compensated (Kahan) summation: each addition's rounding error is carried into the
        // next, so φ stays ω̂t mod 2π to ~1e-5 rad over 20 s at 1 kHz instead of drifting by
        // ~1e-3 rad. The wrap, t − 2π for t in [2π, 4π), is exact (Sterbenz).
        let y = delta_rad - self.phase_carry_rad;
        let sum = prev_rad + y;
        self.phase_carry_rad = (sum - prev_rad) - y;
        // A step of many cycles (a stalled caller) leaves a meaningless carry: drop it.
        if self.phase_carry_rad.is_nan() || self.phase_carry_rad.abs() >= 1e-4 {
            self.phase_carry_rad = 0.0;
        }
        self.state.phase_rad = wrap_two_pi(sum);
        self.take_section(prev_rad, delta_rad)
    }

    /// Applies a touchdown of `leg`: eqs. (1)–(2) with the measured half period
    /// (`half_period_s`, the time since the other leg's touchdown; `None` if unknown) when
    /// frequency adaptation is on, then eqs. (3)–(4) when phase resetting is on.
    pub fn on_touchdown(&mut self, leg: Leg, half_period_s: Option<f32>) -> TouchdownUpdate {
        let same_leg = self.last_touchdown == Some(leg);
        self.last_touchdown = Some(leg);
        let frequency = if self.config.adapt_frequency {
            self.adapt_frequency(half_period_s, same_leg)
        } else {
            FrequencyUpdate::Fixed
        };
        let (phase, section) = if self.config.reset_phase {
            self.reset_phase(leg)
        } else {
            (PhaseUpdate::Fixed, None)
        };
        TouchdownUpdate {
            leg,
            frequency,
            phase,
            section,
        }
    }

    /// Eqs. (1)–(2).
    fn adapt_frequency(&mut self, half_period_s: Option<f32>, same_leg: bool) -> FrequencyUpdate {
        let Some(period_s) = half_period_s else {
            return FrequencyUpdate::NoPeriod;
        };
        let rejection = if !period_s.is_finite() {
            Some(PeriodRejection::NotFinite)
        } else if same_leg {
            Some(PeriodRejection::SameLeg)
        } else if period_s < self.config.min_half_period_s {
            Some(PeriodRejection::TooShort)
        } else if period_s > self.config.max_half_period_s {
            Some(PeriodRejection::TooLong)
        } else {
            None
        };
        if let Some(rejection) = rejection {
            return FrequencyUpdate::Rejected(rejection);
        }
        // Eq. (1): ω* = π/T. Eq. (2): ω̂ ← ω̂ + K_ω(ω* − ω̂); a convex combination, so ω̂
        // stays inside [π/max, π/min] once it starts there.
        let target_rad_s = PI / period_s;
        let omega = &mut self.state.omega_hat_rad_s;
        *omega += self.config.k_omega * (target_rad_s - *omega);
        FrequencyUpdate::Adapted {
            target_rad_s,
            omega_hat_rad_s: *omega,
        }
    }

    /// Eqs. (3)–(4).
    fn reset_phase(&mut self, leg: Leg) -> (PhaseUpdate, Option<Section>) {
        let k_phi = self.config.k_phi;
        let prev_rad = self.state.phase_rad;
        let phi_bar = &mut self.state.phi_bar_rad[leg.index()];
        // Eq. (3) with the error taken the short way round the circle.
        let error_rad = wrap_pi(prev_rad - *phi_bar);
        *phi_bar = wrap_two_pi(*phi_bar + k_phi * error_rad);
        let phi_bar_rad = *phi_bar;
        // Eq. (4).
        self.state.phase_rad = phi_bar_rad;
        self.phase_carry_rad = 0.0;
        // φ_new − φ_old = (φ̄ + K_φe) − (φ̄ + e): computed from e, it keeps its sign exactly.
        let jump_rad = -(1.0 - k_phi) * error_rad;
        let section = self.take_section(prev_rad, jump_rad);
        let update = PhaseUpdate::Reset {
            error_rad,
            phi_bar_rad,
            jump_rad,
        };
        (update, section)
    }

    /// Reports and flips the expected section if a forward motion of `delta_rad` from
    /// `from_rad` passed it.
    fn take_section(&mut self, from_rad: f32, delta_rad: f32) -> Option<Section> {
        let expected = self.next_section;
        if crossed_forward(from_rad, delta_rad, expected.phase_rad()) {
            self.next_section = expected.other();
            Some(expected)
        } else {
            None
        }
    }
}

impl Default for Oscillator {
    /// An oscillator with [`OscillatorConfig::default`].
    fn default() -> Self {
        Self::new(OscillatorConfig::default())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::vec::Vec;

    const TAU64: f64 = core::f64::consts::TAU;

    /// Independent reference for the wrapped error: the angle of e^{i·x}, in (−π, π].
    fn wrap_pi_ref(x: f64) -> f64 {
        let r = libm::atan2(libm::sin(x), libm::cos(x));
        if r <= -core::f64::consts::PI + 1e-12 {
            core::f64::consts::PI
        } else {
            r
        }
    }

    /// Bit equality: for values that are copies, not results of arithmetic.
    #[track_caller]
    fn same(a: f32, b: f32) {
        assert_eq!(a.to_bits(), b.to_bits(), "{a} is not exactly {b}");
    }

    fn alternate(n: usize) -> Leg {
        if n.is_multiple_of(2) {
            Leg::Right
        } else {
            Leg::Left
        }
    }

    #[test]
    fn an_angle_already_inside_is_returned_as_the_floor_formula_returns_it() {
        // The formula without the shortcut for [0, 2π).
        let by_floor = |a: f32| {
            let r = a - TAU * libm::floorf(a / TAU);
            if r >= TAU {
                r - TAU
            } else if r < 0.0 {
                0.0
            } else {
                r
            }
        };
        let tau_bits = TAU.to_bits();
        // Every f32 in [0, 2π) by bit pattern (they are ordered so): all of the last 2^20
        // below 2π, where a/2π is nearest 1, all of the first 2^20 (zero and the subnormals),
        // and every 997th of the rest.
        let near_tau = tau_bits - (1 << 20)..tau_bits;
        let near_zero = 0..1u32 << 20;
        let between = (1u32 << 20..tau_bits - (1 << 20)).step_by(997);
        let mut checked = 0u32;
        for bits in near_tau.chain(near_zero).chain(between) {
            let a = f32::from_bits(bits);
            assert!((0.0..TAU).contains(&a));
            assert_eq!(wrap_two_pi(a).to_bits(), by_floor(a).to_bits(), "{a:e}");
            checked += 1;
        }
        assert!(checked > 3_000_000);
        // And outside, where the formula runs.
        for a in [-1e-30, -0.5, TAU, 7.0, -7.0, 2.0 * TAU, 13.0, 1e6, -1e6] {
            assert_eq!(wrap_two_pi(a).to_bits(), by_floor(a).to_bits(), "{a:e}");
        }
    }

    #[test]
    fn built_in_configs_are_valid_and_match_the_paper() {
        let five = OscillatorConfig::five_link_fixed();
        assert_eq!(five, OscillatorConfig::default());
        // The paper's literals, copied exactly.
        same(five.omega_init_rad_s, 8.0);
        assert!(!five.adapt_frequency && !five.reset_phase);
        same(five.phi_bar_init_rad[Leg::Left.index()], PI);
        same(five.phi_bar_init_rad[Leg::Right.index()], 0.0);
        let three = OscillatorConfig::three_link_adaptive();
        same(three.omega_init_rad_s, 10.0);
        assert!(three.adapt_frequency && three.reset_phase);
        same(three.phi_bar_init_rad[Leg::Right.index()], 1.0);
        same(three.phi_bar_init_rad[Leg::Left.index()], PI + 1.0);
        for c in [
            OscillatorConfig::five_link_fixed(),
            OscillatorConfig::five_link_adaptive(),
            OscillatorConfig::three_link_fixed(),
            OscillatorConfig::three_link_adaptive(),
        ] {
            assert_eq!(c.validate(), Ok(()));
            same(c.k_omega, 0.3);
            same(c.k_phi, 0.3);
            // The nominal half period sits inside the window with room both ways.
            let t = c.nominal_half_period_s();
            assert!(c.min_half_period_s < 0.5 * t && c.max_half_period_s > 2.0 * t);
        }
    }

    #[test]
    fn invalid_configs_are_refused() {
        let good = OscillatorConfig::five_link_adaptive();
        let cases = [
            (
                OscillatorConfig {
                    omega_init_rad_s: f32::NAN,
                    ..good
                },
                OscillatorConfigError::Frequency,
            ),
            (
                OscillatorConfig {
                    omega_init_rad_s: -1.0,
                    ..good
                },
                OscillatorConfigError::Frequency,
            ),
            (
                OscillatorConfig {
                    k_omega: 1.5,
                    ..good
                },
                OscillatorConfigError::Gain,
            ),
            (
                OscillatorConfig {
                    k_phi: f32::NAN,
                    ..good
                },
                OscillatorConfigError::Gain,
            ),
            (
                OscillatorConfig {
                    phi_bar_init_rad: [0.0, f32::INFINITY],
                    ..good
                },
                OscillatorConfigError::AveragePhase,
            ),
            (
                OscillatorConfig {
                    min_half_period_s: 0.5,
                    max_half_period_s: 0.4,
                    ..good
                },
                OscillatorConfigError::PeriodWindow,
            ),
            (
                OscillatorConfig {
                    min_half_period_s: 0.5,
                    max_half_period_s: 0.9,
                    ..good
                },
                OscillatorConfigError::FrequencyOutsideWindow,
            ),
        ];
        for (config, err) in cases {
            assert_eq!(Oscillator::try_new(config), Err(err), "{config:?}");
        }
    }

    #[test]
    fn frequency_error_shrinks_by_one_minus_k_omega_per_touchdown() {
        let config = OscillatorConfig::five_link_adaptive();
        let mut osc = Oscillator::new(config);
        let period_s = 0.3_f32;
        let target = core::f64::consts::PI / f64::from(period_s);
        let e0 = f64::from(config.omega_init_rad_s) - target;
        let k = f64::from(config.k_omega);
        osc.on_touchdown(Leg::Right, None);
        for n in 1..=40 {
            let update = osc.on_touchdown(alternate(n), Some(period_s));
            assert!(matches!(update.frequency, FrequencyUpdate::Adapted { .. }));
            // Closed form of eq. (2) with constant ω*: e_n = (1 − K_ω)ⁿ e_0.
            let expected = target + (1.0 - k).powi(n as i32) * e0;
            let got = f64::from(osc.omega_hat_rad_s());
            assert!(
                (got - expected).abs() < 5e-5,
                "n = {n}: ω̂ = {got}, closed form {expected}"
            );
        }
        assert!((f64::from(osc.omega_hat_rad_s()) - target).abs() < 1e-4);
    }

    #[test]
    fn average_phase_moves_by_k_phi_of_the_wrapped_error() {
        let config = OscillatorConfig::five_link_adaptive();
        // (phase at touchdown, φ̄ of the leg): errors of both signs, and ones that wrap.
        let cases = [
            (0.3_f32, 0.0_f32),
            (6.0, 0.0),
            (0.2, 6.1),
            (PI + 0.5, PI),
            (PI - 0.7, PI),
            (0.1, PI + 0.3),
            (3.0, 0.0),
        ];
        for (phase, phi_bar) in cases {
            for leg in Leg::BOTH {
                let mut osc = Oscillator::new(config);
                let mut state = osc.state();
                state.phase_rad = phase;
                state.phi_bar_rad[leg.index()] = phi_bar;
                osc.set_state(state).unwrap();
                let other_before = osc.phi_bar_rad(leg.other());
                let update = osc.on_touchdown(leg, None);
                let e = wrap_pi_ref(f64::from(phase) - f64::from(phi_bar));
                let expected = (f64::from(phi_bar) + 0.3 * e).rem_euclid(TAU64);
                let got = f64::from(osc.phi_bar_rad(leg));
                let diff = wrap_pi_ref(got - expected).abs();
                assert!(
                    diff < 1e-5,
                    "φ={phase} φ̄={phi_bar}: φ̄ → {got}, expected {expected}"
                );
                // Eq. (4): the phase is the new average phase; the other leg is untouched.
                same(osc.phase_rad(), osc.phi_bar_rad(leg));
                same(osc.phi_bar_rad(leg.other()), other_before);
                let PhaseUpdate::Reset {
                    error_rad,
                    jump_rad,
                    ..
                } = update.phase
                else {
                    panic!("phase resetting is on");
                };
                assert!((f64::from(error_rad) - e).abs() < 1e-5);
                assert!((f64::from(jump_rad) + 0.7 * e).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn fixed_frequency_mode_never_changes_omega_nor_resets_phase() {
        let mut osc = Oscillator::new(OscillatorConfig::five_link_fixed());
        let omega_bits = osc.omega_hat_rad_s().to_bits();
        let mut expected_phase = 0.0_f64;
        for n in 0..200 {
            for _ in 0..7 {
                osc.advance(0.001);
                expected_phase += 8.0 * f64::from(0.001_f32);
            }
            let period = [0.2, 0.39, 0.5, 0.8, 0.01, 5.0][n % 6];
            let update = osc.on_touchdown(alternate(n), Some(period));
            assert_eq!(update.frequency, FrequencyUpdate::Fixed);
            assert_eq!(update.phase, PhaseUpdate::Fixed);
            assert_eq!(osc.omega_hat_rad_s().to_bits(), omega_bits);
        }
        let got = f64::from(osc.phase_rad());
        assert!(wrap_pi_ref(got - expected_phase).abs() < 1e-4);
    }

    #[test]
    fn spurious_periods_are_rejected_and_leave_omega_unchanged() {
        let config = OscillatorConfig::five_link_adaptive();
        let mut osc = Oscillator::new(config);
        assert_eq!(
            osc.on_touchdown(Leg::Right, None).frequency,
            FrequencyUpdate::NoPeriod
        );
        let omega = osc.omega_hat_rad_s();
        let bad = [
            (f32::NAN, PeriodRejection::NotFinite),
            (f32::INFINITY, PeriodRejection::NotFinite),
            (-0.3, PeriodRejection::TooShort),
            (0.0, PeriodRejection::TooShort),
            (0.005, PeriodRejection::TooShort),
            (config.min_half_period_s * 0.99, PeriodRejection::TooShort),
            (config.max_half_period_s * 1.01, PeriodRejection::TooLong),
            (10.0, PeriodRejection::TooLong),
        ];
        let mut leg = Leg::Left;
        for (period, why) in bad {
            let update = osc.on_touchdown(leg, Some(period));
            assert_eq!(
                update.frequency,
                FrequencyUpdate::Rejected(why),
                "T = {period}"
            );
            same(osc.omega_hat_rad_s(), omega);
            leg = leg.other();
        }
        // A plausible period from the same leg twice in a row is no half cycle.
        osc.on_touchdown(leg, Some(0.35));
        let update = osc.on_touchdown(leg, Some(0.35));
        assert_eq!(
            update.frequency,
            FrequencyUpdate::Rejected(PeriodRejection::SameLeg)
        );
        // The window edges themselves are accepted.
        for period in [config.min_half_period_s, config.max_half_period_s] {
            leg = leg.other();
            let update = osc.on_touchdown(leg, Some(period));
            assert!(matches!(update.frequency, FrequencyUpdate::Adapted { .. }));
        }
    }

    #[test]
    fn phase_advance_equals_omega_t_modulo_two_pi() {
        for omega in [8.0_f32, 10.0, 3.3] {
            let config = OscillatorConfig {
                omega_init_rad_s: omega,
                ..OscillatorConfig::five_link_fixed()
            };
            let mut osc = Oscillator::new(config);
            let dt_s = 0.001_f32;
            let steps = 20_000; // 20 s at 1 kHz
            let mut worst = 0.0_f64;
            for n in 1..=steps {
                osc.advance(dt_s);
                let phase = f64::from(osc.phase_rad());
                assert!((0.0..TAU64).contains(&phase));
                if n % 100 == 0 {
                    let exact = f64::from(omega) * f64::from(dt_s) * f64::from(n);
                    worst = worst.max(wrap_pi_ref(phase - exact).abs());
                }
            }
            // Bound: the rounding of ω̂·dt (½ε relative, every step), the excess of f32 2π
            // over 2π (1.8e-7 rad per wrap), and a few ulp of 2π from the compensated sum. An
            // uncompensated sum drifts by ~1.3e-3 rad here.
            let total = f64::from(omega) * f64::from(dt_s) * f64::from(steps);
            let wraps = total / TAU64;
            let bound = 0.5 * f64::from(f32::EPSILON) * total + 2e-7 * wraps + 4e-6;
            assert!(
                worst < bound,
                "ω = {omega}: drift {worst} rad ≥ bound {bound}"
            );
        }
    }

    #[test]
    fn bad_time_steps_change_nothing() {
        let mut osc = Oscillator::new(OscillatorConfig::five_link_fixed());
        osc.advance(0.1);
        let before = osc;
        for dt in [-0.001, f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            assert_eq!(osc.advance(dt), None);
            assert_eq!(osc, before);
        }
    }

    #[test]
    fn crossing_detection_across_wrap_around() {
        let (s0, s1) = (Section::Mid0.phase_rad(), Section::Mid1.phase_rad());
        assert!(crossed(1.5, 1.6, s0));
        assert!(!crossed(1.6, 1.5, s0), "backwards is no crossing");
        assert!(
            !crossed(s0, 1.6, s0),
            "starting on the target is no crossing"
        );
        assert!(crossed(1.5, s0, s0), "arriving on the target is a crossing");
        assert!(crossed(4.6, 4.8, s1));
        assert!(!crossed(1.5, 1.6, s1));
        // Across 2π → 0.
        assert!(crossed(6.2, 0.05, 0.0));
        assert!(crossed(6.2, 0.05, 6.25));
        assert!(crossed(6.2, 0.05, 0.02));
        assert!(!crossed(0.05, 6.2, 0.0), "a backward wrap crosses nothing");
        assert!(!crossed(6.2, 0.05, 0.1));
        // A backward reset over a section, then a forward one.
        assert!(!crossed(0.6 * PI, 0.18 * PI, s0));
        assert!(crossed(1.4 * PI, 1.82 * PI, s1));
    }

    proptest! {
        #[test]
        fn crossing_matches_unwrapped_interval(
            prev in 0.0_f64..TAU64,
            delta in -3.0_f64..3.0,
            target in 0.0_f64..TAU64,
        ) {
            let new = (prev + delta).rem_euclid(TAU64);
            // Reference on the real line: some target + 2πm lies in (prev, prev + delta].
            let m = ((prev - target) / TAU64).floor() + 1.0;
            let first_above = target + m * TAU64;
            let expected = delta > 0.0 && first_above <= prev + delta;
            // Skip cases within float resolution of an interval end.
            let margin = 1e-4;
            prop_assume!((first_above - prev).abs() > margin);
            prop_assume!((first_above - prev - delta).abs() > margin);
            prop_assume!((first_above - TAU64 - prev - delta).abs() > margin);
            prop_assert_eq!(crossed(prev as f32, new as f32, target as f32), expected);
        }

        #[test]
        fn wrapping_keeps_angles_in_range_and_equivalent(x in -100.0_f32..100.0) {
            let w = wrap_two_pi(x);
            prop_assert!((0.0..TAU).contains(&w));
            let p = wrap_pi(x);
            prop_assert!(p > -PI && p <= PI);
            prop_assert!(wrap_pi_ref(f64::from(w) - f64::from(x)).abs() < 1e-5);
            prop_assert!(wrap_pi_ref(f64::from(p) - f64::from(x)).abs() < 1e-5);
        }
    }

    #[test]
    fn sections_alternate_in_plain_running() {
        let mut osc = Oscillator::new(OscillatorConfig::five_link_fixed());
        let mut seen = Vec::new();
        for tick in 0..10_000 {
            if let Some(section) = osc.advance(0.001) {
                seen.push((tick, section));
            }
        }
        // 10 s at 8 rad/s is 80/π ≈ 25.5 half cycles, starting from φ = 0.
        assert_eq!(seen.len(), 25);
        for (i, &(tick, section)) in seen.iter().enumerate() {
            assert_eq!(section, Section::BOTH[i % 2]);
            // The k-th section is reached at t = (π/2 + kπ)/ω.
            let t_expected = (FRAC_PI_2 + i as f32 * PI) / 8.0;
            let t = (tick + 1) as f32 * 0.001;
            assert!(
                t >= t_expected - 1e-5 && t < t_expected + 0.001 + 1e-5,
                "section {i} at {t} s, expected within a tick after {t_expected} s"
            );
        }
    }

    #[test]
    fn a_backward_reset_over_a_fired_section_does_not_fire_it_again() {
        let mut osc = Oscillator::new(OscillatorConfig::five_link_adaptive());
        // Run past π/2 without the right touchdown having come: Mid0 fires.
        osc.restart(0.4 * PI);
        let fired: Vec<_> = (0..100).filter_map(|_| osc.advance(0.001)).collect();
        assert_eq!(fired, [Section::Mid0]);
        assert!(osc.phase_rad() > 0.6 * PI);
        // A late right touchdown: the phase jumps back over π/2.
        let update = osc.on_touchdown(Leg::Right, None);
        assert_eq!(update.section, None);
        assert!(osc.phase_rad() < FRAC_PI_2);
        // Re-crossing π/2 fires nothing; the next section is Mid1.
        let mut fired = Vec::new();
        while osc.phase_rad() < PI {
            fired.extend(osc.advance(0.001));
        }
        assert!(fired.is_empty());
        assert_eq!(osc.next_section(), Section::Mid1);
    }

    #[test]
    fn a_forward_reset_over_the_pending_section_reports_it() {
        let mut osc = Oscillator::new(OscillatorConfig::five_link_adaptive());
        osc.restart(1.4 * PI);
        assert_eq!(osc.next_section(), Section::Mid1);
        // An early right touchdown: φ̄_R = 0, error −0.6π, jump +0.42π past 3π/2.
        let update = osc.on_touchdown(Leg::Right, None);
        assert_eq!(update.section, Some(Section::Mid1));
        assert!(osc.phase_rad() > 1.5 * PI);
        assert_eq!(osc.next_section(), Section::Mid0);
        let fired: Vec<_> = (0..400).filter_map(|_| osc.advance(0.001)).collect();
        assert_eq!(fired, [Section::Mid0]);
    }

    // The adaptation about the nominal touchdown phases (φ̄ = π, 0), as the gaits these tests
    // make are centred on them.
    fn nominal_adaptive() -> OscillatorConfig {
        OscillatorConfig {
            phi_bar_init_rad: [PI, 0.0],
            ..OscillatorConfig::five_link_adaptive()
        }
    }

    /// Runs touchdowns of alternating legs whose half periods are `mean_s · (1 + spread·u)`,
    /// u uniform in [−1, 1], for `duration_s` at 1 kHz, with both adaptations on.
    fn jittered_gait(mean_s: f32, spread: f32, duration_s: f32) -> JitteredRun {
        let mut osc = Oscillator::new(nominal_adaptive());
        let mut rng_state = 0x2545_f491_u32;
        let mut next_rand = move || {
            rng_state ^= rng_state << 13;
            rng_state ^= rng_state >> 17;
            rng_state ^= rng_state << 5;
            2.0 * (rng_state as f32 / u32::MAX as f32) - 1.0
        };
        let mut run = JitteredRun::default();
        let (mut unwrapped, mut leg) = (0.0_f64, Leg::Right);
        let (mut countdown_ms, mut half_period_s) = (0_i32, 0.0_f32);
        for _ in 0..(duration_s * 1000.0) as usize {
            if countdown_ms == 0 {
                let before = osc.phase_rad();
                let update = osc.on_touchdown(leg, Some(half_period_s).filter(|&t| t > 0.0));
                let after = osc.phase_rad();
                if let PhaseUpdate::Reset { jump_rad, .. } = update.phase {
                    unwrapped += f64::from(jump_rad);
                }
                for s in Section::BOTH.map(Section::phase_rad) {
                    run.over_back += usize::from(crossed(after, before, s));
                    run.over_forward += usize::from(crossed(before, after, s));
                }
                run.events.push(Err(leg));
                run.events.extend(update.section.map(Ok));
                leg = leg.other();
                half_period_s = mean_s * (1.0 + spread * next_rand());
                countdown_ms = (half_period_s * 1000.0) as i32;
            }
            countdown_ms -= 1;
            unwrapped += f64::from(osc.omega_hat_rad_s()) * f64::from(0.001_f32);
            run.max_unwrapped_rad = run.max_unwrapped_rad.max(unwrapped);
            run.events.extend(osc.advance(0.001).map(Ok));
        }
        let drift = wrap_pi_ref(unwrapped - f64::from(osc.phase_rad()));
        assert!(drift.abs() < 1e-2, "f64 tracking drifted by {drift} rad");
        run
    }

    #[derive(Default)]
    struct JitteredRun {
        /// In order: each touchdown (`Err(leg)`) and each section reported (`Ok`).
        events: Vec<Result<Section, Leg>>,
        /// The maximum of the unwrapped phase, integrated independently in f64 from ω̂·dt and
        /// the reported reset jumps.
        max_unwrapped_rad: f64,
        /// Resets that jumped backwards over a section phase.
        over_back: usize,
        /// Resets that jumped forwards over a section phase.
        over_forward: usize,
    }

    #[test]
    fn resets_over_section_phases_keep_one_section_per_half_cycle_of_phase() {
        // Half periods of 0.3–1.7× a gait slower than ω̂₀: resets jump both ways, many of them
        // over a section phase. Some periods fall below the window and are rejected.
        let run = jittered_gait(0.45, 0.7, 120.0);
        assert!(
            run.over_back > 5 && run.over_forward > 5,
            "too few jumps over a section"
        );
        let sections: Vec<Section> = run.events.iter().filter_map(|e| e.ok()).collect();
        for pair in sections.windows(2) {
            assert_eq!(pair[1], pair[0].other(), "sections must alternate");
        }
        // One section per section phase the unwrapped phase has reached: π/2 + kπ ≤ max φ.
        let reached = ((run.max_unwrapped_rad - core::f64::consts::FRAC_PI_2)
            / core::f64::consts::PI)
            .floor()
            + 1.0;
        let diff = (sections.len() as f64 - reached).abs();
        assert!(
            diff <= 1.0,
            "{} sections, {reached} section phases",
            sections.len()
        );
    }

    #[test]
    fn a_moderately_irregular_gait_has_one_section_between_touchdowns() {
        // ±15 % jitter about the nominal half period: after the first two touchdowns, each half
        // cycle from one touchdown to the next holds exactly one section, the one of its
        // stance leg.
        let run = jittered_gait(PI / 8.0, 0.15, 60.0);
        let mut current: Option<(Leg, usize)> = None;
        let mut half_cycles = 0;
        for (i, event) in run.events.iter().enumerate().skip(2) {
            match *event {
                Err(leg) => {
                    if let Some((stance, count)) = current {
                        assert_eq!(
                            count, 1,
                            "half cycle on {stance:?} had {count} sections at event {i}"
                        );
                        half_cycles += 1;
                    }
                    current = Some((leg, 0));
                }
                Ok(section) => {
                    let (stance, count) = current.as_mut().unwrap();
                    assert_eq!(section.stance_leg(), *stance, "event {i}");
                    *count += 1;
                }
            }
        }
        assert!(half_cycles > 100);
    }

    #[test]
    fn steady_gait_drives_the_reset_error_to_zero() {
        // Constant half period T, frequency and phase adaptation on: ω̂ → π/T and the legs'
        // average phases settle π apart, so touchdowns arrive exactly at φ̄ (zero error).
        let mut osc = Oscillator::new(OscillatorConfig::three_link_adaptive());
        let period_ms = 350;
        let mut last_error = f32::INFINITY;
        for n in 0..60 {
            let update = osc.on_touchdown(alternate(n), (n > 0).then_some(0.35));
            if let PhaseUpdate::Reset { error_rad, .. } = update.phase {
                last_error = error_rad;
            }
            for _ in 0..period_ms {
                osc.advance(0.001);
            }
        }
        assert!((osc.omega_hat_rad_s() - PI / 0.35).abs() < 1e-4);
        assert!(last_error.abs() < 1e-3, "error {last_error}");
        let gap = wrap_two_pi(osc.phi_bar_rad(Leg::Left) - osc.phi_bar_rad(Leg::Right));
        assert!((gap - PI).abs() < 1e-3, "φ̄_L − φ̄_R = {gap}");
    }

    #[test]
    fn state_round_trips_through_postcard_and_bad_states_are_refused() {
        let mut osc = Oscillator::new(OscillatorConfig::five_link_adaptive());
        osc.advance(0.123);
        osc.on_touchdown(Leg::Left, None);
        osc.on_touchdown(Leg::Right, Some(0.41));
        let state = osc.state();
        let mut buf = [0u8; 32];
        let bytes = postcard::to_slice(&state, &mut buf).unwrap();
        let back: OscillatorState = postcard::from_bytes(bytes).unwrap();
        assert_eq!(back.phase_rad.to_bits(), state.phase_rad.to_bits());
        assert_eq!(
            back.omega_hat_rad_s.to_bits(),
            state.omega_hat_rad_s.to_bits()
        );
        let mut other = Oscillator::new(OscillatorConfig::five_link_adaptive());
        other.set_state(back).unwrap();
        assert_eq!(other.state(), state);
        let before = other;
        for bad in [
            OscillatorState {
                phase_rad: f32::NAN,
                ..state
            },
            OscillatorState {
                omega_hat_rad_s: 0.0,
                ..state
            },
            OscillatorState {
                omega_hat_rad_s: -8.0,
                ..state
            },
            OscillatorState {
                phi_bar_rad: [0.0, f32::INFINITY],
                ..state
            },
        ] {
            assert_eq!(other.set_state(bad), Err(InvalidOscillatorState));
            assert_eq!(other, before);
        }
    }

    #[test]
    fn next_section_after_a_phase() {
        let cases = [
            (0.0, Section::Mid0),
            (1.0, Section::Mid0),
            (FRAC_PI_2, Section::Mid1),
            (PI, Section::Mid1),
            (3.0 * FRAC_PI_2, Section::Mid0),
            (6.0, Section::Mid0),
        ];
        for (phase, section) in cases {
            assert_eq!(Section::next_after(phase), section, "φ = {phase}");
        }
        assert_eq!(Section::Mid0.swing_leg(), Leg::Left);
        assert_eq!(Section::Mid1.swing_leg(), Leg::Right);
    }
}
