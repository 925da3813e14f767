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
mod tests;
