//! The joint servo: the PD law of eq. (8) with torque saturation.
//!
//! Eq. (8): τ_j = k(θ_j^d(φ) − θ_j) − b·θ̇_j, the same law as the 3-link eqs. (5)–(6). The
//! damping acts on the measured velocity alone (not on a velocity error), as the paper writes
//! it. Gains (Section III-A.2): k = 2.0 N·m/rad except k = 8.0 for the stance knee, b = 0.05
//! N·m·s/rad on the 5-link robot; k = 5.0, b = 0.1 on the 3-link robot (Section II-B).
//!
//! Each torque is clamped to ±its joint's limit. A clamped torque is *limited*, reported in
//! [`ServoOutput::saturated`]; a non-finite target, angle or velocity is a *fault*: that joint
//! gets zero torque and is reported in [`ServoOutput::non_finite`]. The safety gate upstream
//! should have turned the robot off before either fault reaches here.
//!
//! # Torque limits
//!
//! The paper gives none. Each limit here is the PD torque at a tracking error of
//! [`MAX_TRACKED_ERROR_RAD`] against a joint speed of [`MAX_TRACKED_SPEED_RAD_S`], for the
//! joint's stiffest gain, so the paper's law is never clipped in walking and only a fault or a
//! fall saturates: 1 rad exceeds the largest step the pattern asks for (the push-off from
//! θ_act ∈ [−0.7, 0.7] rad) and the hips' ±10° sweep many times over, and 20 rad/s is twice
//! the fastest planned motion (60° of swing knee in 0.5π/8 s peaks at ~10 rad/s). 5-link: hips
//! 2·1 + 0.05·20 = 3.0 N·m, knees 8·1 + 0.05·20 = 9.0 N·m; 3-link hips 5·1 + 0.1·20 =
//! 7.0 N·m. A simulated or real actuator must deliver at least these.

use footfall_hal::types::{Joint, JointState, JointTorques, Leg, Topology};
use serde::{Deserialize, Serialize};

/// Tracking error the torque limits leave unclipped, rad (see the module doc).
pub const MAX_TRACKED_ERROR_RAD: f32 = 1.0;
/// Opposing joint speed the torque limits leave unclipped, rad/s (see the module doc).
pub const MAX_TRACKED_SPEED_RAD_S: f32 = 20.0;

/// The gains of one PD servo.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PdGains {
    /// Position gain k, N·m/rad.
    pub k_nm_per_rad: f32,
    /// Velocity gain b, N·m·s/rad.
    pub b_nm_s_per_rad: f32,
}

impl PdGains {
    /// The torque at [`MAX_TRACKED_ERROR_RAD`] and [`MAX_TRACKED_SPEED_RAD_S`], N·m.
    pub const fn tracking_torque_nm(self) -> f32 {
        self.k_nm_per_rad * MAX_TRACKED_ERROR_RAD + self.b_nm_s_per_rad * MAX_TRACKED_SPEED_RAD_S
    }
}

/// Eq. (8): τ = k(θ_d − θ) − b·θ̇, N·m, unclamped. Non-finite inputs give a non-finite torque.
pub fn pd(gains: PdGains, target_rad: f32, state: JointState) -> f32 {
    gains.k_nm_per_rad * (target_rad - state.angle_rad)
        - gains.b_nm_s_per_rad * state.velocity_rad_s
}

/// Configuration of the servos of all four joints (persisted).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ServoConfig {
    /// Gains of both hips.
    pub hip: PdGains,
    /// Gains of the swing leg's knee.
    pub swing_knee: PdGains,
    /// Gains of the stance leg's knee.
    pub stance_knee: PdGains,
    /// Torque limit per joint, N·m, ≥ 0, in [`Joint::ALL`] order; `f32::INFINITY` for none.
    pub torque_limit_nm: [f32; 4],
}

/// The servo gain scale that walking is learned with (`footfall-sim learn`) and that the Linux
/// runner and the board run by default ([`ServoConfig::with_gains_scaled`]): the paper's eq. (8)
/// gains cannot swing the legs of the paper's 5-link model. docs/choices.md, "Learning on this
/// plant", has the measurements. A blob's fingerprint holds the gains, so a policy learned at
/// one scale is refused at another.
pub const LEARNING_GAIN_SCALE: f32 = 5.25;

/// The torque limit of a servo with scaled gains ([`ServoConfig::with_gains_scaled`]), N·m: the
/// most a COMMAND frame carries (±32.767 N·m) less a margin; the drives' own limits bind first.
pub const SCALED_TORQUE_LIMIT_NM: f32 = 30.0;

impl ServoConfig {
    /// Every stiffness × `scale` and every damping × √`scale`, so that each joint's damping
    /// ratio stays, with the torque limits [`SCALED_TORQUE_LIMIT_NM`]: the stiffer readings of
    /// eq. (8) that docs/choices.md ("Learning on this plant") measures. `scale` = 1 gives `self` unchanged.
    pub fn with_gains_scaled(mut self, scale: f32) -> Self {
        if scale.to_bits() == 1.0f32.to_bits() {
            return self;
        }
        let damping_scale = libm::sqrtf(scale);
        for gains in [&mut self.hip, &mut self.swing_knee, &mut self.stance_knee] {
            gains.k_nm_per_rad *= scale;
            gains.b_nm_s_per_rad *= damping_scale;
        }
        self.torque_limit_nm = [SCALED_TORQUE_LIMIT_NM; 4];
        self
    }

    /// The 5-link robot (Section III-A.2): k = 2.0, stance knee k = 8.0, b = 0.05; limits
    /// 3.0 N·m at the hips and 9.0 N·m at the knees.
    pub const fn five_link() -> Self {
        let hip = PdGains {
            k_nm_per_rad: 2.0,
            b_nm_s_per_rad: 0.05,
        };
        let stance_knee = PdGains {
            k_nm_per_rad: 8.0,
            b_nm_s_per_rad: 0.05,
        };
        let hip_nm = hip.tracking_torque_nm();
        let knee_nm = stance_knee.tracking_torque_nm();
        ServoConfig {
            hip,
            swing_knee: hip,
            stance_knee,
            torque_limit_nm: [hip_nm, knee_nm, hip_nm, knee_nm],
        }
    }

    /// The 3-link robot (Section II-B): k = 5.0, b = 0.1, limit 7.0 N·m. It has no knees; the
    /// knee entries repeat the hip's so that the config is complete.
    pub const fn three_link() -> Self {
        let hip = PdGains {
            k_nm_per_rad: 5.0,
            b_nm_s_per_rad: 0.1,
        };
        let limit_nm = hip.tracking_torque_nm();
        ServoConfig {
            hip,
            swing_knee: hip,
            stance_knee: hip,
            torque_limit_nm: [limit_nm; 4],
        }
    }

    /// Checks that gains are finite and non-negative and limits non-negative (not NaN).
    pub fn validate(&self) -> Result<(), ServoConfigError> {
        let gains_ok = |g: PdGains| {
            let ok = |x: f32| x.is_finite() && x >= 0.0;
            ok(g.k_nm_per_rad) && ok(g.b_nm_s_per_rad)
        };
        if !(gains_ok(self.hip) && gains_ok(self.swing_knee) && gains_ok(self.stance_knee)) {
            return Err(ServoConfigError::Gain);
        }
        if !self.torque_limit_nm.iter().all(|&l| l >= 0.0) {
            return Err(ServoConfigError::Limit);
        }
        Ok(())
    }

    /// The gains of `joint` when `stance` is the stance leg.
    pub fn gains(&self, joint: Joint, stance: Leg) -> PdGains {
        match (joint.is_knee(), joint.leg() == stance) {
            (false, _) => self.hip,
            (true, true) => self.stance_knee,
            (true, false) => self.swing_knee,
        }
    }

    /// Eq. (8) for every joint present in `topology`, clamped to its limit. `targets_rad` and
    /// `joints` are in [`Joint::ALL`] order; absent joints get zero torque and are never
    /// reported. A joint with a non-finite input gets zero torque and is reported. A limit that
    /// is NaN or negative acts as zero (validate the config to refuse it).
    pub fn torques(
        &self,
        targets_rad: [f32; 4],
        joints: &[JointState; 4],
        stance: Leg,
        topology: Topology,
    ) -> ServoOutput {
        let mut out = ServoOutput::default();
        // Over a fixed four, skipping the absent joints: a loop the compiler unrolls.
        for joint in Joint::ALL {
            if !topology.has(joint) {
                continue;
            }
            let i = joint.index();
            let state = joints[i];
            if !(targets_rad[i].is_finite()
                & state.angle_rad.is_finite()
                & state.velocity_rad_s.is_finite())
            {
                out.non_finite[i] = true;
                continue;
            }
            let raw_nm = pd(self.gains(joint, stance), targets_rad[i], state);
            let limit_nm = self.torque_limit_nm[i];
            // Fail safe: a NaN or negative limit allows no torque.
            let limit_nm = if limit_nm >= 0.0 { limit_nm } else { 0.0 };
            let torque_nm = if raw_nm > limit_nm {
                out.saturated[i] = true;
                limit_nm
            } else if raw_nm < -limit_nm {
                out.saturated[i] = true;
                -limit_nm
            } else {
                raw_nm
            };
            out.torques.set(joint, torque_nm);
        }
        out
    }
}

impl Default for ServoConfig {
    /// [`ServoConfig::five_link`].
    fn default() -> Self {
        Self::five_link()
    }
}

/// What is wrong with a [`ServoConfig`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ServoConfigError {
    /// A gain is negative or not finite.
    Gain,
    /// A torque limit is negative or NaN.
    Limit,
}

impl core::fmt::Display for ServoConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            ServoConfigError::Gain => "servo gains must be finite and non-negative",
            ServoConfigError::Limit => "torque limits must be non-negative",
        })
    }
}

impl core::error::Error for ServoConfigError {}

/// The servo's output for one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ServoOutput {
    /// The torques to apply, N·m (zero for absent and faulty joints).
    pub torques: JointTorques,
    /// Per joint in [`Joint::ALL`] order: the PD torque exceeded the limit and was clamped.
    pub saturated: [bool; 4],
    /// Per joint: a target, angle or velocity was not finite; the torque is zero.
    pub non_finite: [bool; 4],
}

impl ServoOutput {
    /// Whether any joint was clamped.
    pub fn any_saturated(&self) -> bool {
        self.saturated.iter().any(|&s| s)
    }

    /// Whether any joint had a non-finite input.
    pub fn any_non_finite(&self) -> bool {
        self.non_finite.iter().any(|&s| s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scaled_gains_keep_each_damping_ratio() {
        // ζ = b / (2 √(k I)): with k × s and b × √s it is the same for any inertia I.
        let paper = ServoConfig::five_link();
        let scaled = paper.with_gains_scaled(10.0);
        let zeta = |g: PdGains| g.b_nm_s_per_rad / (2.0 * libm::sqrtf(g.k_nm_per_rad * 0.021));
        for (a, b) in [
            (paper.hip, scaled.hip),
            (paper.swing_knee, scaled.swing_knee),
            (paper.stance_knee, scaled.stance_knee),
        ] {
            assert!((b.k_nm_per_rad - 10.0 * a.k_nm_per_rad).abs() < 1e-5);
            assert!((zeta(a) - zeta(b)).abs() < 1e-6 * zeta(a));
        }
        assert!(
            scaled
                .torque_limit_nm
                .iter()
                .all(|l| l.to_bits() == SCALED_TORQUE_LIMIT_NM.to_bits())
        );
        assert_eq!(paper.with_gains_scaled(1.0), paper);
        assert!(scaled.validate().is_ok());
    }

    const HL: usize = Joint::HipL.index();
    const KL: usize = Joint::KneeL.index();
    const HR: usize = Joint::HipR.index();
    const KR: usize = Joint::KneeR.index();

    fn at(angle_rad: f32, velocity_rad_s: f32) -> JointState {
        JointState {
            angle_rad,
            velocity_rad_s,
        }
    }

    #[track_caller]
    fn same(a: f32, b: f32) {
        assert_eq!(a.to_bits(), b.to_bits(), "{a} is not exactly {b}");
    }

    #[test]
    fn configs_carry_the_paper_gains_and_derived_limits() {
        let five = ServoConfig::five_link();
        assert_eq!(five, ServoConfig::default());
        same(five.hip.k_nm_per_rad, 2.0);
        same(five.swing_knee.k_nm_per_rad, 2.0);
        same(five.stance_knee.k_nm_per_rad, 8.0);
        for g in [five.hip, five.swing_knee, five.stance_knee] {
            same(g.b_nm_s_per_rad, 0.05);
        }
        let three = ServoConfig::three_link();
        same(three.hip.k_nm_per_rad, 5.0);
        same(three.hip.b_nm_s_per_rad, 0.1);
        let close = |a: f32, b: f32| (a - b).abs() < 1e-6;
        assert!(close(five.torque_limit_nm[HL], 3.0) && close(five.torque_limit_nm[HR], 3.0));
        assert!(close(five.torque_limit_nm[KL], 9.0) && close(five.torque_limit_nm[KR], 9.0));
        assert!(three.torque_limit_nm.iter().all(|&l| close(l, 7.0)));
        assert_eq!(five.validate(), Ok(()));
        assert_eq!(three.validate(), Ok(()));
    }

    #[test]
    fn pd_follows_eq_8() {
        let g = PdGains {
            k_nm_per_rad: 2.0,
            b_nm_s_per_rad: 0.05,
        };
        // At the target and at rest: no torque.
        assert!(pd(g, 0.3, at(0.3, 0.0)).abs() < 1e-7);
        // The torque pushes towards the target and against the motion.
        assert!(pd(g, 0.3, at(0.1, 0.0)) > 0.0 && pd(g, 0.3, at(0.5, 0.0)) < 0.0);
        assert!(pd(g, 0.3, at(0.3, 2.0)) < 0.0);
        // Slopes −k in θ, +k in θ_d, −b in θ̇ (the law is affine, so a difference is exact
        // up to rounding).
        let base = pd(g, 0.2, at(-0.1, 1.5));
        let h = 0.25;
        assert!(((pd(g, 0.2, at(-0.1 + h, 1.5)) - base) / h + 2.0).abs() < 1e-5);
        assert!(((pd(g, 0.2 + h, at(-0.1, 1.5)) - base) / h - 2.0).abs() < 1e-5);
        assert!(((pd(g, 0.2, at(-0.1, 1.5 + h)) - base) / h + 0.05).abs() < 1e-5);
        // And the value, against f64 arithmetic.
        for (target, angle, velocity) in [(0.2, -0.1, 1.5), (-0.7, 0.4, -3.0), (1.0, 1.0, 9.0)] {
            let expected =
                2.0 * (f64::from(target) - f64::from(angle)) - 0.05 * f64::from(velocity);
            let got = f64::from(pd(g, target, at(angle, velocity)));
            assert!((got - expected).abs() < 1e-6, "{got} vs {expected}");
        }
    }

    #[test]
    fn saturation_is_exact_at_the_limit_and_reported() {
        let config = ServoConfig::five_link();
        let joints = [at(0.0, 0.0); 4];
        // Hip: k·1.5 rad = 3.0 N·m, exactly the limit: passed through, not reported.
        let out = config.torques(
            [1.5, 0.0, -1.5, 0.0],
            &joints,
            Leg::Right,
            Topology::HipsAndKnees,
        );
        same(out.torques.get(Joint::HipL), 3.0);
        same(out.torques.get(Joint::HipR), -3.0);
        assert!(!out.any_saturated());
        // Just beyond: clamped to exactly ±limit and reported for those joints only.
        let out = config.torques(
            [1.6, 0.0, -4.0, 0.1],
            &joints,
            Leg::Right,
            Topology::HipsAndKnees,
        );
        same(out.torques.get(Joint::HipL), config.torque_limit_nm[HL]);
        same(out.torques.get(Joint::HipR), -config.torque_limit_nm[HR]);
        assert_eq!(out.saturated, [true, false, true, false]);
        assert!(!out.any_non_finite());
        // Velocity alone can saturate: b·θ̇ = 0.05 · 200 = 10 N·m > 9 N·m at a knee.
        let mut fast = joints;
        fast[KL] = at(0.0, 200.0);
        let out = config.torques([0.0; 4], &fast, Leg::Left, Topology::HipsAndKnees);
        same(out.torques.get(Joint::KneeL), -config.torque_limit_nm[KL]);
        assert_eq!(out.saturated, [false, true, false, false]);
    }

    #[test]
    fn the_stance_knee_gets_the_stance_gain() {
        let config = ServoConfig::five_link();
        let joints = [at(0.1, 0.0); 4];
        let targets = [0.2; 4];
        let error = 0.2_f32 - 0.1;
        for (stance, stance_knee, swing_knee) in [(Leg::Right, KR, KL), (Leg::Left, KL, KR)] {
            let out = config.torques(targets, &joints, stance, Topology::HipsAndKnees);
            let t = out.torques.0;
            assert!((t[stance_knee] - 8.0 * error).abs() < 1e-6);
            assert!((t[swing_knee] - 2.0 * error).abs() < 1e-6);
            assert!((t[HL] - 2.0 * error).abs() < 1e-6 && (t[HR] - 2.0 * error).abs() < 1e-6);
        }
    }

    #[test]
    fn absent_joints_get_zero_torque_and_no_report() {
        let config = ServoConfig::three_link();
        let mut joints = [at(0.0, 0.0); 4];
        joints[KL] = at(f32::NAN, f32::INFINITY);
        let targets = [0.1, f32::NAN, -0.1, 5.0];
        let out = config.torques(targets, &joints, Leg::Left, Topology::HipsOnly);
        same(out.torques.get(Joint::KneeL), 0.0);
        same(out.torques.get(Joint::KneeR), 0.0);
        assert!((out.torques.get(Joint::HipL) - 0.5).abs() < 1e-6);
        assert!((out.torques.get(Joint::HipR) + 0.5).abs() < 1e-6);
        assert!(!out.any_saturated() && !out.any_non_finite());
    }

    #[test]
    fn a_non_finite_input_gives_zero_torque_and_is_reported() {
        let config = ServoConfig::five_link();
        let good = at(0.0, 0.0);
        for (j, target, state) in [
            (HL, f32::NAN, good),
            (KL, 0.1, at(f32::INFINITY, 0.0)),
            (HR, 0.1, at(0.0, f32::NAN)),
            (KR, f32::NEG_INFINITY, good),
        ] {
            let mut joints = [good; 4];
            joints[j] = state;
            let mut targets = [0.1; 4];
            targets[j] = target;
            let out = config.torques(targets, &joints, Leg::Right, Topology::HipsAndKnees);
            let mut expected = [false; 4];
            expected[j] = true;
            assert_eq!(out.non_finite, expected);
            same(out.torques.0[j], 0.0);
            // The other joints are served normally.
            for other in (0..4).filter(|&o| o != j) {
                assert!(out.torques.0[other] > 0.0);
            }
            assert!(!out.any_saturated());
        }
    }

    #[test]
    fn invalid_configs_are_refused_and_a_bad_limit_allows_no_torque() {
        let mut config = ServoConfig::five_link();
        config.swing_knee.b_nm_s_per_rad = -0.1;
        assert_eq!(config.validate(), Err(ServoConfigError::Gain));
        let mut config = ServoConfig::five_link();
        config.hip.k_nm_per_rad = f32::INFINITY;
        assert_eq!(config.validate(), Err(ServoConfigError::Gain));
        let mut config = ServoConfig::five_link();
        config.torque_limit_nm[HR] = f32::NAN;
        config.torque_limit_nm[HL] = -1.0;
        assert_eq!(config.validate(), Err(ServoConfigError::Limit));
        let out = config.torques(
            [0.5; 4],
            &[at(0.0, 0.0); 4],
            Leg::Left,
            Topology::HipsAndKnees,
        );
        same(out.torques.get(Joint::HipL).abs(), 0.0);
        same(out.torques.get(Joint::HipR).abs(), 0.0);
        assert_eq!(out.saturated, [true, false, true, false]);
        // No limit at all is allowed.
        let mut config = ServoConfig::five_link();
        config.torque_limit_nm = [f32::INFINITY; 4];
        assert_eq!(config.validate(), Ok(()));
        let out = config.torques(
            [100.0; 4],
            &[at(0.0, 0.0); 4],
            Leg::Left,
            Topology::HipsAndKnees,
        );
        assert!((out.torques.get(Joint::HipL) - 200.0).abs() < 1e-3 && !out.any_saturated());
    }

    /// A step response of the servo on a rigid body of inertia `inertia_kg_m2` (θ̈ = τ/I),
    /// integrated with classical RK4 in f64, the servo evaluated at every stage.
    struct StepResponse {
        /// Local maxima of the error θ − θ_d (overshoots and undershoots alternate in sign).
        peaks: std::vec::Vec<(f64, f64)>,
        final_error_rad: f64,
    }

    fn step_response(
        config: &ServoConfig,
        joint: Joint,
        stance: Leg,
        inertia_kg_m2: f64,
        step_rad: f32,
        duration_s: f64,
        dt_s: f64,
    ) -> StepResponse {
        let torque = |theta: f64, omega: f64| -> f64 {
            let mut joints = [at(0.0, 0.0); 4];
            joints[joint.index()] = at(theta as f32, omega as f32);
            let mut targets = [0.0; 4];
            targets[joint.index()] = step_rad;
            let out = config.torques(targets, &joints, stance, Topology::HipsAndKnees);
            assert!(!out.any_saturated(), "the test stays in the linear range");
            f64::from(out.torques.get(joint))
        };
        let accel = |theta: f64, omega: f64| torque(theta, omega) / inertia_kg_m2;
        let (mut theta, mut omega) = (0.0_f64, 0.0_f64);
        let target = f64::from(step_rad);
        let mut peaks = std::vec::Vec::new();
        let mut prev_omega = omega;
        let steps = (duration_s / dt_s) as usize;
        for n in 0..steps {
            let k1 = (omega, accel(theta, omega));
            let k2 = (
                omega + 0.5 * dt_s * k1.1,
                accel(theta + 0.5 * dt_s * k1.0, omega + 0.5 * dt_s * k1.1),
            );
            let k3 = (
                omega + 0.5 * dt_s * k2.1,
                accel(theta + 0.5 * dt_s * k2.0, omega + 0.5 * dt_s * k2.1),
            );
            let k4 = (
                omega + dt_s * k3.1,
                accel(theta + dt_s * k3.0, omega + dt_s * k3.1),
            );
            theta += dt_s / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
            omega += dt_s / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
            // An extremum of θ where the velocity changes sign.
            if n > 0 && prev_omega * omega < 0.0 {
                peaks.push(((n + 1) as f64 * dt_s, theta - target));
            }
            prev_omega = omega;
        }
        StepResponse {
            peaks,
            final_error_rad: theta - target,
        }
    }

    #[test]
    fn a_pd_controlled_inertia_settles_with_the_predicted_damping_ratio() {
        let five = ServoConfig::five_link();
        let three = ServoConfig::three_link();
        // (config, joint, stance, inertia): unit inertia; the 5-link shin about the knee
        // (Table II: 1.4e-4 + 0.15·0.1² kg·m²); the 3-link leg about the hip (Table I:
        // 0.01 + 0.8·0.2² kg·m²).
        let shin = 1.4e-4 + 0.15 * 0.1 * 0.1;
        let cases = [
            (five, Joint::HipR, Leg::Right, 1.0),
            (five, Joint::KneeR, Leg::Right, shin),
            (five, Joint::KneeR, Leg::Left, shin),
            (three, Joint::HipL, Leg::Left, 0.01 + 0.8 * 0.2 * 0.2),
        ];
        for (config, joint, stance, inertia) in cases {
            let g = config.gains(joint, stance);
            let (k, b) = (f64::from(g.k_nm_per_rad), f64::from(g.b_nm_s_per_rad));
            let omega_n = (k / inertia).sqrt();
            let zeta = b / (2.0 * (k * inertia).sqrt());
            let omega_d = omega_n * (1.0 - zeta * zeta).sqrt();
            let period_s = 2.0 * core::f64::consts::PI / omega_d;
            // Until the envelope e^(−ζω_n t) is below 1e-4, 2000 steps per period.
            let duration_s = (1e4_f64).ln() / (zeta * omega_n);
            let step = 0.2_f32;
            let r = step_response(
                &config,
                joint,
                stance,
                inertia,
                step,
                duration_s,
                period_s / 2000.0,
            );
            let what = std::format!("{joint:?} k = {k} b = {b} I = {inertia}: ζ = {zeta:.4}");
            // First overshoot: exp(−ζπ/√(1 − ζ²)) of the step, at t = π/ω_d.
            let (t1, x1) = r.peaks[0];
            let overshoot = x1 / f64::from(step);
            let predicted = (-zeta * core::f64::consts::PI / (1.0 - zeta * zeta).sqrt()).exp();
            assert!(
                (overshoot - predicted).abs() < 2e-4 * predicted,
                "{what}: overshoot {overshoot:.5}, predicted {predicted:.5}"
            );
            assert!(
                (t1 - 0.5 * period_s).abs() < 2e-3 * period_s,
                "{what}: peak at {t1}"
            );
            // Logarithmic decrement between overshoots one period apart gives ζ back.
            let (_, x3) = r.peaks[2];
            let delta = (x1 / x3).ln();
            let zeta_measured =
                delta / (4.0 * core::f64::consts::PI.powi(2) + delta * delta).sqrt();
            assert!(
                (zeta_measured - zeta).abs() < 2e-4 * zeta,
                "{what}: measured ζ = {zeta_measured:.5}"
            );
            // Settled: the error is inside the 1e-4 envelope.
            assert!(
                r.final_error_rad.abs() < 1.2e-4 * f64::from(step),
                "{what}: final error {}",
                r.final_error_rad
            );
        }
    }
}
