//! One named configuration of the controller and the learner: what a policy is learned with and
//! what it must run with, everywhere.
//!
//! A policy's numbers mean something only with the servo, the exploration and the priors it was
//! learned with, so the learning setup lives here once, in the no_std crate that every program
//! links: `footfall-sim learn`, `simulate` (a scenario's `profile`), `timing`, `stability`, the
//! Linux runner with and without `--learn`, the board and the QEMU replay all take it from
//! [`Profile::named`]. A blob's fingerprint ([`Profile::fingerprint`]) covers the whole profile,
//! and a blob refused for another profile is explained by [`Profile::explain_fingerprint`],
//! which names the known profile the blob was learned with.
//!
//! | profile | servo (eq. 8) | exploration σ (eqs. 13–14) | P₀ of V and A | |
//! |---|---|---|---|---|
//! | `learning` (default) | the paper's k × 5.25, b × √5.25 | 0.2·(50 − N)/50 + 0.01 rad | 10 | what learns here (docs/choices.md, "Learning on this plant") |
//! | `as-printed` | the paper's k, b | (100 − N)/100 + 0.1 rad | 1e4 | Section IV-A as printed; no seed learns with it here |
//!
//! Both: the 5-link robot of Table II, ω = 8 rad/s, the paper's 20 × 20 and 20 × 20 × 20 grids,
//! γ = 0.9, α = β = 0.2 and θ_act ∈ [−0.7, 0.7] rad as [`LearnerConfig::default`] has them. The
//! torque limits are the robot's drives' ([`ROBOT_TORQUE_LIMIT_NM`], or another robot's through
//! [`Profile::with_torque_limits`]): the servo saturates where the motors do and reports it.

use core::fmt;

use crate::controller::ControllerConfig;
use crate::learner::{Exploration, LearnerConfig, Policy};
use crate::params;
use crate::rfwr::ConfigError;
use crate::servo::ServoConfig;

/// The servo gain scale of the `learning` profile: every stiffness of eq. (8) × 5.25 and every
/// damping × √5.25 ([`ServoConfig::with_gains_scaled`]). The paper's gains cannot carry or swing
/// the legs of the paper's 5-link model; at × 5.25 the untrained policy falls within a few steps
/// (as in the paper's Fig. 8, top) while a walk exists for the learner to find.
pub const LEARNING_GAIN_SCALE: f32 = crate::servo::LEARNING_GAIN_SCALE;

/// The exploration schedule of the `learning` profile: σ falls from 0.21 rad by 0.2 rad over 50
/// trials to 0.01 rad (the paper: from 1.1 by 1 over 100 to 0.1). This robot falls under the
/// paper's noise whatever the policy (docs/choices.md).
pub const LEARNING_EXPLORATION: Exploration = Exploration {
    decay_trials: 50,
    decay_std_rad: 0.2,
    min_std_rad: 0.01,
};

/// `P₀ = p_init · I` of the value function's and the policy's fields in the `learning` profile
/// (the paper gives none; the map keeps the firmware's 1e4).
///
/// Their targets are bootstrapped (V̂ + βδ, A + α ∂V̂/∂x ∂f̂/∂u) and noisy. Under a weak prior
/// the first samples of a field fix steep local slopes that λ = 0.999 keeps for hundreds of
/// updates; 10 acts as a ridge penalty that keeps the fields' slopes modest until the data agree.
pub const LEARNING_VALUE_POLICY_P_INIT: f32 = 10.0;

/// The torque the built-in boom robot's drives deliver, N·m, per joint in [`Joint::ALL`] order:
/// the simulated motors' saturation (`footfall-sim`'s `RobotModel`, 5 N·m at hips and knees).
/// Every profile's servo saturates here, so that no drive ever clips a command the controller
/// did not know about; a robot with other drives gives its own ([`Profile::with_torque_limits`],
/// the runner's `--torque-limit-nm`).
///
/// [`Joint::ALL`]: footfall_hal::types::Joint::ALL
pub const ROBOT_TORQUE_LIMIT_NM: [f32; 4] = [5.0; 4];

/// The longest trial, s: a trial that neither falls nor reaches the step limit is stopped after
/// this long — three times the 20 s that 50 steps take at T = 0.79 s — by `footfall-sim learn`
/// and by the Linux runner alike, counted in whole control periods (60 000 at 1 kHz).
pub const TRIAL_TIME_LIMIT_S: f32 = 60.0;

/// Which profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ProfileName {
    /// What learns to walk on this project's plant (the default).
    Learning,
    /// Section IV-A with the paper's printed gains, exploration and priors.
    AsPrinted,
}

impl ProfileName {
    /// Every profile, the default first.
    pub const ALL: [ProfileName; 2] = [ProfileName::Learning, ProfileName::AsPrinted];

    /// The name on command lines and in files.
    pub const fn as_str(self) -> &'static str {
        match self {
            ProfileName::Learning => "learning",
            ProfileName::AsPrinted => "as-printed",
        }
    }

    /// The profile called `name`, if there is one.
    pub fn parse(name: &str) -> Option<ProfileName> {
        ProfileName::ALL.into_iter().find(|p| p.as_str() == name)
    }
}

impl fmt::Display for ProfileName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A name that is no profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownProfile;

impl fmt::Display for UnknownProfile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("no such profile: give `learning` (the default) or `as-printed`")
    }
}

/// The controller and learner configuration of a profile, with the servo gain scale it was made
/// with (for messages; the gains themselves are in `controller.servo`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Profile {
    /// Which profile this is (before any override).
    pub name: ProfileName,
    /// The servo gain scale over the paper's gains.
    pub servo_gain_scale: f32,
    /// The controller: oscillator, pattern, servo, safety, gait.
    pub controller: ControllerConfig,
    /// The learner: grids, γ, α, β, exploration, seed.
    pub learner: LearnerConfig,
}

impl Profile {
    /// The profile `name` on the 5-link robot of Table II.
    pub fn named(name: ProfileName) -> Profile {
        let as_printed = Profile {
            name: ProfileName::AsPrinted,
            servo_gain_scale: 1.0,
            controller: ControllerConfig::five_link(),
            learner: LearnerConfig::default(),
        }
        .with_torque_limits(ROBOT_TORQUE_LIMIT_NM);
        match name {
            ProfileName::AsPrinted => as_printed,
            ProfileName::Learning => {
                let mut p = as_printed.with_servo_gain_scale(LEARNING_GAIN_SCALE);
                p.name = ProfileName::Learning;
                p.learner.exploration = LEARNING_EXPLORATION;
                p.learner.state_grid.p_init = LEARNING_VALUE_POLICY_P_INIT;
                p
            }
        }
    }

    /// The profile of a `controller` and `learner` assembled elsewhere: named as the known
    /// profile with the same fingerprint, if there is one (else `learning` at an unknown scale,
    /// NaN); messages describe it by its fingerprint either way.
    pub fn of(controller: ControllerConfig, learner: LearnerConfig) -> Profile {
        let mine = Profile {
            name: ProfileName::Learning,
            servo_gain_scale: f32::NAN,
            controller,
            learner,
        };
        let fp = mine.fingerprint();
        mine.candidates()
            .find(|c| c.fingerprint() == fp)
            .map_or(mine, |known| Profile {
                controller,
                learner,
                ..known
            })
    }

    /// The `learning` profile (the default everywhere).
    pub fn learning() -> Profile {
        Profile::named(ProfileName::Learning)
    }

    /// The `as-printed` profile.
    pub fn as_printed() -> Profile {
        Profile::named(ProfileName::AsPrinted)
    }

    /// This profile with the paper's servo gains × `scale` (stiffness × `scale`, damping ×
    /// √`scale`, [`ServoConfig::with_gains_scaled`]), keeping its torque limits (the robot's).
    /// `scale` must be finite and > 0 (the caller says so in its own words).
    pub fn with_servo_gain_scale(mut self, scale: f32) -> Profile {
        let base = match self.controller.topology {
            footfall_hal::types::Topology::HipsAndKnees => ServoConfig::five_link(),
            footfall_hal::types::Topology::HipsOnly => ServoConfig::three_link(),
        };
        let limits = self.controller.servo.torque_limit_nm;
        self.controller.servo = base.with_gains_scaled(scale);
        self.controller.servo.torque_limit_nm = limits;
        self.servo_gain_scale = scale;
        self
    }

    /// This profile with the robot's torque limit per joint, N·m, in [`Joint::ALL`] order: what
    /// the drives deliver, so that the servo saturates where the motors do.
    ///
    /// [`Joint::ALL`]: footfall_hal::types::Joint::ALL
    pub fn with_torque_limits(mut self, limits_nm: [f32; 4]) -> Profile {
        self.controller.servo.torque_limit_nm = limits_nm;
        self
    }

    /// The fingerprint a blob learned with this profile carries ([`params::fingerprint`]).
    pub fn fingerprint(&self) -> u32 {
        params::fingerprint(&self.controller, &self.learner)
    }

    /// Checks `blob` against this profile and loads it into `target` ([`params::decode`]); a
    /// blob of another configuration is refused with [`LoadError::Profile`], which says which.
    pub fn decode(
        &self,
        blob: &[u8],
        target: params::Target<'_>,
    ) -> Result<params::Loaded, LoadError> {
        params::decode(blob, self.fingerprint(), target).map_err(|e| match e {
            params::ParamsError::FingerprintMismatch { blob, .. } => {
                LoadError::Profile(self.explain_fingerprint(blob))
            }
            other => LoadError::Params(other),
        })
    }

    /// Loads the policy of `blob`, learned with this profile, into `policy`: installs the
    /// profile's state grid, then [`Profile::decode`]s the blob into [`params::Target::Policy`].
    /// What every program that walks a saved policy loads it with. On an error `policy` holds
    /// nothing learned (or, with an invalid grid, what it held).
    pub fn load_policy(
        &self,
        blob: &[u8],
        policy: &mut Policy,
    ) -> Result<params::Loaded, LoadError> {
        policy
            .reset(self.learner.state_grid)
            .map_err(LoadError::Grid)?;
        self.decode(blob, params::Target::Policy(policy))
    }

    /// Why a blob with fingerprint `blob` is not for this profile, in words: which known profile
    /// (at the usual gain scales) it was learned with, and what differs; or that it matches none
    /// that this build knows. `Display` it.
    pub fn explain_fingerprint(&self, blob: u32) -> FingerprintMismatch {
        let own = self.fingerprint();
        let learned_with = self.candidates().find(|c| c.fingerprint() == blob);
        let differs = learned_with.map_or(Differences::default(), |other| {
            let bits = |limits: [f32; 4]| limits.map(f32::to_bits);
            Differences {
                servo_gains: other.servo_gain_scale.to_bits() != self.servo_gain_scale.to_bits(),
                exploration: other.learner.exploration != self.learner.exploration,
                priors: other.learner.state_grid.p_init.to_bits()
                    != self.learner.state_grid.p_init.to_bits(),
                torque_limits: bits(other.controller.servo.torque_limit_nm)
                    != bits(self.controller.servo.torque_limit_nm),
            }
        });
        FingerprintMismatch {
            blob,
            expected: own,
            this: self
                .candidates()
                .find(|c| c.fingerprint() == own)
                .map(Known::of),
            learned_with: learned_with.map(Known::of),
            differs,
        }
    }

    /// The known configurations a blob may come from: each profile at each common gain scale,
    /// on this profile's robot geometry, oscillator and torque limits.
    fn candidates(&self) -> impl Iterator<Item = Profile> + '_ {
        const SCALES: [f32; 8] = [LEARNING_GAIN_SCALE, 1.0, 4.0, 4.5, 5.0, 5.5, 6.0, 7.0];
        ProfileName::ALL.into_iter().flat_map(move |name| {
            SCALES.into_iter().flat_map(move |scale| {
                // With this profile's torque limits, and with the profile's own.
                let own = Profile::named(name).with_servo_gain_scale(scale);
                let mut mine = own;
                mine.controller.geometry = self.controller.geometry;
                mine.controller.oscillator = self.controller.oscillator;
                mine.controller.servo.torque_limit_nm = self.controller.servo.torque_limit_nm;
                [mine, own]
            })
        })
    }
}

impl Default for Profile {
    fn default() -> Self {
        Profile::learning()
    }
}

/// Why [`Profile::decode`] or [`Profile::load_policy`] refused a blob.
#[derive(Debug, Clone, Copy)]
pub enum LoadError {
    /// The blob is damaged, truncated, of another format or holds invalid values.
    Params(params::ParamsError),
    /// The blob is sound but was learned with another configuration.
    Profile(FingerprintMismatch),
    /// The profile's own state grid is invalid ([`Profile::load_policy`]).
    Grid(ConfigError),
}

impl fmt::Display for LoadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LoadError::Params(e) => e.fmt(f),
            LoadError::Profile(m) => write!(f, "blob learned for another configuration: {m}"),
            LoadError::Grid(e) => write!(f, "the profile's state grid: {e}"),
        }
    }
}

impl core::error::Error for LoadError {}

impl core::error::Error for FingerprintMismatch {}

/// A known profile at a gain scale: what a message names.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Known {
    /// The profile.
    pub name: ProfileName,
    /// Its servo gain scale.
    pub servo_gain_scale: f32,
}

impl Known {
    fn of(p: Profile) -> Known {
        Known {
            name: p.name,
            servo_gain_scale: p.servo_gain_scale,
        }
    }
}

/// What differs between a blob's known profile and the one that refused it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Differences {
    /// The servo gain scale.
    pub servo_gains: bool,
    /// The exploration schedule.
    pub exploration: bool,
    /// P₀ of the value function and the policy.
    pub priors: bool,
    /// The torque limits.
    pub torque_limits: bool,
}

/// A blob's fingerprint against a profile's, explained ([`Profile::explain_fingerprint`]).
#[derive(Debug, Clone, Copy)]
pub struct FingerprintMismatch {
    /// The blob's fingerprint.
    pub blob: u32,
    /// The fingerprint of the configuration that refused it.
    pub expected: u32,
    /// The known profile that configuration is, if it is one.
    pub this: Option<Known>,
    /// The known profile the blob was learned with, if any.
    pub learned_with: Option<Known>,
    /// What differs between the two, if the blob's is known.
    pub differs: Differences,
}

impl fmt::Display for FingerprintMismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.this {
            Some(this) => write!(
                f,
                "this controller runs profile `{}` at servo gain scale {} (fingerprint {:#010x}); ",
                this.name, this.servo_gain_scale, self.expected
            )?,
            None => write!(
                f,
                "this controller runs a configuration of its own (fingerprint {:#010x}); ",
                self.expected
            )?,
        }
        let Some(other) = self.learned_with else {
            return write!(
                f,
                "the blob (fingerprint {:#010x}) was learned with a configuration this build does \
                 not know: another robot geometry, grid, ω or learner setting, or an older \
                 build. Run it with the configuration it was learned with, or learn it anew \
                 (`footfall-sim learn`)",
                self.blob
            );
        };
        write!(
            f,
            "the blob was learned with profile `{}` at servo gain scale {}",
            other.name, other.servo_gain_scale
        )?;
        let d = self.differs;
        for (differs, what) in [
            (d.servo_gains, "the servo gains"),
            (d.exploration, "the exploration schedules"),
            (d.priors, "the value and policy priors (P₀)"),
            (d.torque_limits, "the torque limits"),
        ] {
            if differs {
                write!(f, "; {what} differ")?;
            }
        }
        write!(
            f,
            ". Run it with profile `{0}` and servo gain scale {1} (`--profile {0} \
             --servo-gain-scale {1}`, or `profile = \"{0}\"` and `servo_gain_scale = {1}` in a \
             scenario)",
            other.name, other.servo_gain_scale
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::string::ToString;

    #[test]
    fn the_profiles_are_what_their_documentation_says() {
        let learning = Profile::learning();
        let printed = Profile::as_printed();
        // The paper's 5-link gains (Section III-A.2) and their × 5.25 reading.
        let paper = ServoConfig::five_link();
        assert_eq!(
            (
                printed.controller.servo.hip,
                printed.controller.servo.stance_knee
            ),
            (paper.hip, paper.stance_knee)
        );
        assert!((learning.controller.servo.hip.k_nm_per_rad - 2.0 * 5.25).abs() < 1e-6);
        let b = learning.controller.servo.hip.b_nm_s_per_rad;
        assert!((b - 0.05 * libm::sqrtf(5.25)).abs() < 1e-7, "{b}");
        // The paper's σ at trial 1 is (100 − 1)/100 + 0.1; the learning profile's 0.2·49/50 + 0.01.
        assert!((printed.learner.exploration.std_rad(1) - 1.09).abs() < 1e-6);
        assert!((learning.learner.exploration.std_rad(1) - 0.206).abs() < 1e-6);
        assert!((learning.learner.state_grid.p_init - 10.0).abs() < 1e-6);
        assert_eq!(printed.learner, LearnerConfig::default());
        assert_eq!(
            ProfileName::parse("as-printed"),
            Some(ProfileName::AsPrinted)
        );
        assert_eq!(ProfileName::parse("paper"), None);
    }

    #[test]
    fn a_blob_of_another_profile_is_explained_by_name_and_difference() {
        let learning = Profile::learning();
        let printed = Profile::as_printed();
        assert_ne!(learning.fingerprint(), printed.fingerprint());
        let text = learning
            .explain_fingerprint(printed.fingerprint())
            .to_string();
        assert!(
            text.contains("learned with profile `as-printed` at servo gain scale 1"),
            "{text}"
        );
        assert!(
            text.contains("servo gains differ") && text.contains("exploration"),
            "{text}"
        );
        assert!(
            text.contains("--profile as-printed --servo-gain-scale 1"),
            "{text}"
        );

        // The learning profile at another scale: only the gains differ.
        let six = learning.with_servo_gain_scale(6.0);
        let text = learning.explain_fingerprint(six.fingerprint()).to_string();
        assert!(
            text.contains("profile `learning` at servo gain scale 6"),
            "{text}"
        );
        assert!(!text.contains("exploration"), "{text}");

        // Another robot: nothing this build knows.
        let mut other = learning;
        other.controller.geometry.thigh_m = 0.25;
        let text = learning
            .explain_fingerprint(other.fingerprint())
            .to_string();
        assert!(
            text.contains("a configuration this build does not know"),
            "{text}"
        );
    }

    #[test]
    fn the_fingerprint_covers_every_setting_of_the_profile() {
        let base = Profile::learning();
        let fp = base.fingerprint();
        let changed: [fn(&mut Profile); 9] = [
            |p| p.controller.servo.hip.k_nm_per_rad *= 1.01,
            |p| p.controller.servo.stance_knee.b_nm_s_per_rad *= 1.01,
            |p| p.controller.servo.torque_limit_nm[1] = 4.0,
            |p| p.learner.exploration.min_std_rad = 0.02,
            |p| p.learner.exploration.decay_trials = 100,
            |p| p.learner.state_grid.p_init = 1e4,
            |p| p.learner.gamma = 0.95,
            |p| p.learner.alpha = 0.1,
            |p| p.learner.map_grid.axes[2].max = 0.5,
        ];
        for (i, change) in changed.iter().enumerate() {
            let mut p = base;
            change(&mut p);
            assert_ne!(p.fingerprint(), fp, "change {i} kept the fingerprint");
        }
        // The seed is a run's, not the profile's.
        let mut p = base;
        p.learner.seed = 99;
        assert_eq!(p.fingerprint(), fp);
    }
}
