//! Desired joint angles θ_d(φ): the 5-link via-point pattern of Table III with minimum-jerk
//! interpolation and the stance-knee push-off (Section III-A.2), and the 3-link sinusoid of
//! eqs. (5)–(6).
//!
//! # The 5-link pattern (Table III)
//!
//! Each joint passes through four via-points per cycle; between them the desired angle follows
//! a minimum-jerk curve (Flash & Hogan), [`min_jerk`], which starts and ends with zero velocity
//! and acceleration, as the paper specifies at every via-point. The one exception is the stance
//! knee's push-off, where the desired angle changes instantaneously to a fixed target.
//!
//! Reading of Table III (φ = 0 is the right touchdown; degrees as in the table):
//!
//! | phase of the right leg | right hip | right knee |
//! | --- | --- | --- |
//! | [0, 0.7π] stance | min-jerk −10 → +10 | hold θ_act,R on [0, 0.5π] |
//! | [0.7π, π) stance | hold +10 | (0.5π, π): push-off, a step to 0 held until π |
//! | [π, 1.7π] swing | min-jerk +10 → −10 | min-jerk 0 → 60 on [π, 1.5π] |
//! | [1.7π, 2π) swing | hold −10 | min-jerk 60 → θ_act,R on [1.5π, 2π] |
//!
//! The left leg runs the same pattern shifted by π. Each table entry is met at its phase: the
//! holds are the rows whose two ends agree (the hip at 0.7π and π, the knee at 0 and 0.5π),
//! and the push-off is the segment of the stance knee between its θ_act entry (0.5π) and its
//! fixed 0.0 entry (π). The step happens at the start of that segment: stepping at its end
//! would give the push-off target zero duration, since the swing segment 0 → 60 starts there.
//! At exactly 0.5π the desired angle is still θ_act (the table's entry); just after it, 0.
//!
//! θ_act is per leg ([`Leg::BOTH`] order): the right leg's is chosen by the policy at the
//! section φ = 3π/2, when its knee starts the descent 60 → θ_act,R, and it holds through the
//! right stance until the push-off at 0.5π; the left leg's is chosen at π/2. A caller changes a
//! leg's θ_act only at its section, or the target jumps.
//!
//! # The 3-link pattern (eqs. 5–6)
//!
//! θ_d,l = a·sin φ, θ_d,r = −a·sin φ with a = 10°; the PD law of eq. (8) with the 3-link gains
//! turns them into eqs. (5)–(6).
//!
//! A non-finite phase gives non-finite targets for every joint, a non-finite θ_act for the knee
//! of its leg while that knee's segment uses it; the servo turns those into zero torque and
//! reports them.

use core::f32::consts::PI;

use footfall_hal::types::{Joint, Leg};
use serde::{Deserialize, Serialize};

use crate::oscillator::wrap_two_pi;

const RAD_PER_DEG: f32 = PI / 180.0;

/// The minimum-jerk blend 10s³ − 15s⁴ + 6s⁵ from `from` at s = 0 to `to` at s = 1, with `s`
/// clamped to [0, 1]. Exact at both ends, and constant when `from == to`.
pub fn min_jerk(from: f32, to: f32, s: f32) -> f32 {
    min_jerk_derivatives(from, to, s).0
}

/// The minimum-jerk curve and its analytic derivatives with respect to `s`:
/// (position, d/ds, d²/ds²). With `s` clamped to [0, 1], both derivatives are zero at and beyond
/// the ends.
///
/// p(s) = 10s³ − 15s⁴ + 6s⁵, p′(s) = 30s²(1 − s)², p″(s) = 60s(1 − s)(1 − 2s).
pub fn min_jerk_derivatives(from: f32, to: f32, s: f32) -> (f32, f32, f32) {
    let s = s.clamp(0.0, 1.0);
    let delta = to - from;
    let one_minus_s = 1.0 - s;
    // p(s) = 1 − p(1 − s): measure from the nearer end, so both ends (and a hold) are exact
    // and the curve keeps full relative accuracy as it settles onto a via-point.
    let position = if s <= 0.5 {
        from + delta * blend(s)
    } else {
        to - delta * blend(one_minus_s)
    };
    let dp = 30.0 * s * s * one_minus_s * one_minus_s;
    let ddp = 60.0 * s * one_minus_s * (1.0 - 2.0 * s);
    (position, delta * dp, delta * ddp)
}

/// p(s) = 10s³ − 15s⁴ + 6s⁵.
fn blend(s: f32) -> f32 {
    s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
}

/// Desired joint angles and their time derivatives, each in [`Joint::ALL`] order.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointTargets {
    /// Desired angle θ_d, rad.
    pub angle_rad: [f32; 4],
    /// dθ_d/dt at a constant ω̂, rad/s. Zero across the push-off step, whose instant has no
    /// finite derivative.
    pub velocity_rad_s: [f32; 4],
    /// d²θ_d/dt² at a constant ω̂, rad/s².
    pub acceleration_rad_s2: [f32; 4],
}

/// The stance leg of the 5-link pattern at `phase_rad` (wrapped): the right leg on [0, π), the
/// left on [π, 2π) (Section III: φ = 0 is the right touchdown).
pub fn stance_leg(phase_rad: f32) -> Leg {
    if wrap_two_pi(phase_rad) < PI {
        Leg::Right
    } else {
        Leg::Left
    }
}

/// The via-points of Table III (persisted configuration).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FiveLinkPatternConfig {
    /// Hip target with the foot ahead of the hip, rad: reached at the end of the swing
    /// (Table III: −10°).
    pub hip_front_rad: f32,
    /// Hip target with the foot behind the hip, rad: reached during the stance
    /// (Table III: +10°).
    pub hip_rear_rad: f32,
    /// Knee flexion at mid-swing, rad (Table III: 60°).
    pub swing_knee_rad: f32,
    /// The stance knee's push-off target, rad (Table III: 0°).
    pub push_off_knee_rad: f32,
    /// Phase after the leg's touchdown at which the stance knee pushes off and the swing knee
    /// peaks, rad, in (0, π) (Table III: 0.5π).
    pub knee_via_phase_rad: f32,
    /// Phase after the leg's touchdown at which its hip reaches the rear target (and, π later,
    /// the front one), rad, in (0, π] (Table III: 0.7π).
    pub hip_via_phase_rad: f32,
}

impl Default for FiveLinkPatternConfig {
    /// Table III.
    fn default() -> Self {
        FiveLinkPatternConfig {
            hip_front_rad: -10.0 * RAD_PER_DEG,
            hip_rear_rad: 10.0 * RAD_PER_DEG,
            swing_knee_rad: 60.0 * RAD_PER_DEG,
            push_off_knee_rad: 0.0,
            knee_via_phase_rad: 0.5 * PI,
            hip_via_phase_rad: 0.7 * PI,
        }
    }
}

/// What is wrong with a [`FiveLinkPatternConfig`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum PatternConfigError {
    /// A target angle is not finite.
    Angle,
    /// The knee via-phase is outside (0, π).
    KneePhase,
    /// The hip via-phase is outside (0, π].
    HipPhase,
}

impl core::fmt::Display for PatternConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            PatternConfigError::Angle => "target angles must be finite",
            PatternConfigError::KneePhase => "knee via-phase must be in (0, π)",
            PatternConfigError::HipPhase => "hip via-phase must be in (0, π]",
        })
    }
}

impl core::error::Error for PatternConfigError {}

/// One piece of a joint's pattern: a minimum-jerk move (a hold when `from == to`) over
/// `[start_rad, start_rad + length_rad]` of the leg's phase.
#[derive(Debug, Clone, Copy)]
struct Segment {
    from: f32,
    to: f32,
    start_rad: f32,
    length_rad: f32,
}

impl Segment {
    /// (θ, dθ/dψ, d²θ/dψ²) at the leg's phase `psi_rad`.
    fn eval(self, psi_rad: f32) -> (f32, f32, f32) {
        if self.length_rad > 0.0 {
            let inv_len = 1.0 / self.length_rad;
            let s = (psi_rad - self.start_rad) * inv_len;
            let (p, dp, ddp) = min_jerk_derivatives(self.from, self.to, s);
            (p, dp * inv_len, ddp * inv_len * inv_len)
        } else {
            (self.to, 0.0, 0.0)
        }
    }
}

/// The 5-link walking pattern of Table III.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FiveLinkPattern {
    config: FiveLinkPatternConfig,
}

impl FiveLinkPattern {
    /// A pattern with the given via-points, checked.
    pub fn new(config: FiveLinkPatternConfig) -> Result<Self, PatternConfigError> {
        let c = &config;
        let angles = [
            c.hip_front_rad,
            c.hip_rear_rad,
            c.swing_knee_rad,
            c.push_off_knee_rad,
        ];
        if !angles.iter().all(|a| a.is_finite()) {
            return Err(PatternConfigError::Angle);
        }
        if !(c.knee_via_phase_rad > 0.0 && c.knee_via_phase_rad < PI) {
            return Err(PatternConfigError::KneePhase);
        }
        if !(c.hip_via_phase_rad > 0.0 && c.hip_via_phase_rad <= PI) {
            return Err(PatternConfigError::HipPhase);
        }
        Ok(FiveLinkPattern { config })
    }

    /// The via-points.
    pub fn config(&self) -> &FiveLinkPatternConfig {
        &self.config
    }

    /// The stance leg at `phase_rad`; see [`stance_leg`].
    pub fn stance_leg(phase_rad: f32) -> Leg {
        stance_leg(phase_rad)
    }

    /// Desired joint angles at `phase_rad` (any value; wrapped), rad, in [`Joint::ALL`] order,
    /// with each leg's knee target θ_act in [`Leg::BOTH`] order.
    pub fn desired(&self, phase_rad: f32, theta_act_rad: [f32; 2]) -> [f32; 4] {
        let mut angle_rad = [0.0; 4];
        for leg in Leg::BOTH {
            let psi_rad = leg_phase(phase_rad, leg);
            let act = theta_act_rad[leg.index()];
            angle_rad[Joint::hip(leg).index()] = self.hip_segment(psi_rad).eval(psi_rad).0;
            angle_rad[Joint::knee(leg).index()] = self.knee_segment(psi_rad, act).eval(psi_rad).0;
        }
        angle_rad
    }

    /// Desired angles with their velocities and accelerations at the frequency
    /// `omega_hat_rad_s` (dφ/dt).
    pub fn targets(
        &self,
        phase_rad: f32,
        theta_act_rad: [f32; 2],
        omega_hat_rad_s: f32,
    ) -> JointTargets {
        let mut out = JointTargets::default();
        for leg in Leg::BOTH {
            let psi_rad = leg_phase(phase_rad, leg);
            let act = theta_act_rad[leg.index()];
            let hip = self.hip_segment(psi_rad).eval(psi_rad);
            let knee = self.knee_segment(psi_rad, act).eval(psi_rad);
            for (joint, (p, dp, ddp)) in [(Joint::hip(leg), hip), (Joint::knee(leg), knee)] {
                let i = joint.index();
                out.angle_rad[i] = p;
                out.velocity_rad_s[i] = dp * omega_hat_rad_s;
                out.acceleration_rad_s2[i] = ddp * omega_hat_rad_s * omega_hat_rad_s;
            }
        }
        out
    }

    /// The hip's segment at the leg's phase ψ ∈ [0, 2π).
    fn hip_segment(&self, psi_rad: f32) -> Segment {
        let c = &self.config;
        let h = c.hip_via_phase_rad;
        let (front, rear) = (c.hip_front_rad, c.hip_rear_rad);
        // Stance sweep front → rear, hold; swing sweep rear → front, hold.
        if psi_rad < h {
            seg(front, rear, 0.0, h)
        } else if psi_rad < PI {
            seg(rear, rear, h, PI - h)
        } else if psi_rad < PI + h {
            seg(rear, front, PI, h)
        } else {
            seg(front, front, PI + h, PI - h)
        }
    }

    /// The knee's segment at the leg's phase ψ ∈ [0, 2π), with the leg's θ_act.
    fn knee_segment(&self, psi_rad: f32, theta_act_rad: f32) -> Segment {
        let c = &self.config;
        let k = c.knee_via_phase_rad;
        let (push, swing) = (c.push_off_knee_rad, c.swing_knee_rad);
        // Stance: hold θ_act up to and including the via-point, then the push-off step.
        if psi_rad <= k {
            seg(theta_act_rad, theta_act_rad, 0.0, k)
        } else if psi_rad < PI {
            seg(push, push, k, PI - k)
        } else if psi_rad < PI + k {
            seg(push, swing, PI, k)
        } else {
            seg(swing, theta_act_rad, PI + k, PI - k)
        }
    }
}

const fn seg(from: f32, to: f32, start_rad: f32, length_rad: f32) -> Segment {
    Segment {
        from,
        to,
        start_rad,
        length_rad,
    }
}

/// The phase of `leg`'s own pattern, in [0, 2π): the right leg's is φ, the left leg's φ + π.
fn leg_phase(phase_rad: f32, leg: Leg) -> f32 {
    match leg {
        Leg::Right => wrap_two_pi(phase_rad),
        Leg::Left => wrap_two_pi(phase_rad + PI),
    }
}

/// The 3-link hip pattern of eqs. (5)–(6): θ_d,l = a·sin φ, θ_d,r = −a·sin φ, knees 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ThreeLinkPattern {
    /// Amplitude a, rad (Section II-B: 10°).
    pub amplitude_rad: f32,
}

impl Default for ThreeLinkPattern {
    /// a = 10° (Section II-B).
    fn default() -> Self {
        ThreeLinkPattern {
            amplitude_rad: 10.0 * RAD_PER_DEG,
        }
    }
}

impl ThreeLinkPattern {
    /// Desired joint angles at `phase_rad`, rad, in [`Joint::ALL`] order (knees 0).
    pub fn desired(&self, phase_rad: f32) -> [f32; 4] {
        let left = self.amplitude_rad * libm::sinf(phase_rad);
        [left, 0.0, -left, 0.0]
    }

    /// Desired angles with their velocities and accelerations at the frequency
    /// `omega_hat_rad_s`.
    pub fn targets(&self, phase_rad: f32, omega_hat_rad_s: f32) -> JointTargets {
        let a = self.amplitude_rad;
        let (sin, cos) = (libm::sinf(phase_rad), libm::cosf(phase_rad));
        let (p, v, acc) = (
            a * sin,
            a * cos * omega_hat_rad_s,
            -a * sin * omega_hat_rad_s * omega_hat_rad_s,
        );
        JointTargets {
            angle_rad: [p, 0.0, -p, 0.0],
            velocity_rad_s: [v, 0.0, -v, 0.0],
            acceleration_rad_s2: [acc, 0.0, -acc, 0.0],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::vec::Vec;

    const DEG: f32 = PI / 180.0;
    const HL: usize = Joint::HipL.index();
    const KL: usize = Joint::KneeL.index();
    const HR: usize = Joint::HipR.index();
    const KR: usize = Joint::KneeR.index();

    /// θ_act pairs (left, right) covering the policy's range [−0.7, 0.7] rad.
    const ACTS: [[f32; 2]; 5] = [
        [0.0, 0.0],
        [0.3, -0.2],
        [-0.7, 0.7],
        [0.7, 0.7],
        [-0.45, 0.05],
    ];

    /// The via-point phases of a joint in Table III, as fractions of π (the left leg's are the
    /// right leg's shifted by π, which gives the same sets).
    fn via_phases_pi(joint: usize) -> [f32; 4] {
        if joint == HL || joint == HR {
            [0.0, 0.7, 1.0, 1.7]
        } else {
            [0.0, 0.5, 1.0, 1.5]
        }
    }

    fn close(a: f32, b: f32, tol: f32) -> bool {
        (a - b).abs() <= tol
    }

    /// Whether `joint` pushes off at the via-point `phase_pi`·π (the right knee at 0.5π, the
    /// left at 1.5π).
    fn is_push_off(joint: usize, phase_pi: f32) -> bool {
        (joint == KR && close(phase_pi, 0.5, 1e-6)) || (joint == KL && close(phase_pi, 1.5, 1e-6))
    }

    #[test]
    fn min_jerk_meets_position_velocity_and_acceleration_at_both_ends() {
        for (from, to) in [
            (0.0, 1.0),
            (-0.17, 0.17),
            (1.047, -0.7),
            (0.3, 0.3),
            (5.0, -3.0),
        ] {
            let (p0, v0, a0) = min_jerk_derivatives(from, to, 0.0);
            let (p1, v1, a1) = min_jerk_derivatives(from, to, 1.0);
            assert_eq!(p0.to_bits(), from.to_bits(), "start is exact");
            assert_eq!(p1.to_bits(), to.to_bits(), "end is exact");
            for d in [v0, a0, v1, a1] {
                assert!(d.abs() < 1e-12, "{from} → {to}: derivative {d} at an end");
            }
            // Clamped outside [0, 1]: the curve holds its end values at rest.
            assert_eq!(min_jerk(from, to, -0.5).to_bits(), from.to_bits());
            let (p, v, a) = min_jerk_derivatives(from, to, 1.5);
            assert_eq!(p.to_bits(), to.to_bits());
            assert!(v.abs() < f32::MIN_POSITIVE && a.abs() < f32::MIN_POSITIVE);
        }
    }

    #[test]
    fn min_jerk_derivatives_match_central_differences() {
        // Each analytic derivative against the central difference of the one below it.
        for (from, to) in [(0.0_f32, 1.0_f32), (-0.17, 0.17), (1.047, -0.7)] {
            let delta = to - from;
            let scale = f32::max(from.abs(), to.abs());
            for i in 1..100 {
                let s = i as f32 / 100.0;
                let at = |s: f32| min_jerk_derivatives(from, to, s);
                let (_, v, a) = at(s);
                // Velocity, h = 3e-3: truncation h²/6·max|p‴| = 9e-5·Δ, rounding of the
                // positions ε·scale/h ≈ 4e-5·scale.
                let h = 3e-3;
                let fd_v = (at(s + h).0 - at(s - h).0) / (2.0 * h);
                let tol_v = 2e-4 * delta.abs() + 1e-4 * scale;
                assert!(close(v, fd_v, tol_v), "s = {s}: v = {v}, fd {fd_v}");
                // Acceleration, h = 1e-3: truncation h²/6·max|p⁗| = 6e-5·Δ, rounding of the
                // velocities (≤ 1.9Δ) ≈ 4ε·1.9Δ/h ≈ 5e-4·Δ.
                let h = 1e-3;
                let fd_a = (at(s + h).1 - at(s - h).1) / (2.0 * h);
                assert!(
                    close(a, fd_a, 1e-3 * delta.abs()),
                    "s = {s}: a = {a}, fd {fd_a}"
                );
            }
        }
    }

    #[test]
    fn min_jerk_peaks_match_flash_and_hogan() {
        // Known results for the minimum-jerk point-to-point move (Flash & Hogan 1985): mid-way
        // at s = 1/2 with the peak velocity 15/8·Δ, peak acceleration 10/√3·Δ at
        // s = (3 − √3)/6.
        let (from, to) = (-0.2_f32, 0.9_f32);
        let delta = to - from;
        let (p, v, _) = min_jerk_derivatives(from, to, 0.5);
        assert!(close(p, 0.5 * (from + to), 1e-6));
        assert!(close(v, 15.0 / 8.0 * delta, 2e-6));
        let s_acc = (3.0 - libm::sqrtf(3.0)) / 6.0;
        let (_, _, a) = min_jerk_derivatives(from, to, s_acc);
        assert!(close(a, 10.0 / libm::sqrtf(3.0) * delta, 1e-5));
        // Those are the maxima over a fine grid.
        let samples: Vec<_> = (0..=10_000)
            .map(|i| min_jerk_derivatives(from, to, i as f32 / 10_000.0))
            .collect();
        let v_max = samples.iter().map(|d| d.1).fold(f32::MIN, f32::max);
        let a_max = samples.iter().map(|d| d.2).fold(f32::MIN, f32::max);
        assert!(close(v_max, 15.0 / 8.0 * delta, 1e-5));
        assert!(close(a_max, 10.0 / libm::sqrtf(3.0) * delta, 1e-4));
    }

    /// Table III as printed, in degrees, as a fixture: `Some(value)`, `Act` for θ_act of that
    /// leg, `None` for a blank. Columns: right hip, right knee, left hip, left knee.
    #[derive(Clone, Copy)]
    enum Cell {
        Deg(f32),
        Act,
        Blank,
    }
    use Cell::{Act, Blank, Deg};

    const TABLE_III: [(f32, [Cell; 4]); 6] = [
        (0.0, [Deg(-10.0), Act, Deg(10.0), Deg(0.0)]),
        (0.5, [Blank, Act, Blank, Deg(60.0)]),
        (0.7, [Deg(10.0), Blank, Deg(-10.0), Blank]),
        (1.0, [Deg(10.0), Deg(0.0), Deg(-10.0), Act]),
        (1.5, [Blank, Deg(60.0), Blank, Act]),
        (1.7, [Deg(-10.0), Blank, Deg(10.0), Blank]),
    ];

    #[test]
    fn table_iii_via_points_are_hit_at_their_phases() {
        let pattern = FiveLinkPattern::default();
        // Table column → (joint index, leg of its θ_act).
        let columns = [
            (HR, Leg::Right),
            (KR, Leg::Right),
            (HL, Leg::Left),
            (KL, Leg::Left),
        ];
        let eps = 1e-4;
        for act in ACTS {
            for (phase_pi, row) in TABLE_III {
                let phase = phase_pi * PI;
                for ((joint, leg), cell) in columns.into_iter().zip(row) {
                    let expected = match cell {
                        Deg(d) => d * DEG,
                        Act => act[leg.index()],
                        Blank => continue,
                    };
                    // Approached from before the phase (the push-off steps just after its
                    // θ_act entry); zero velocity and acceleration at a via-point make the
                    // offset invisible (Δθ ≈ 10·(ε/len)³·Δ).
                    let before = pattern.desired(phase - eps, act)[joint];
                    assert!(
                        close(before, expected, 1e-6),
                        "φ = {phase_pi}π joint {joint} θ_act {act:?}: {before} ≠ {expected}"
                    );
                    if !is_push_off(joint, phase_pi) {
                        let after = pattern.desired(phase + eps, act)[joint];
                        assert!(
                            close(after, expected, 1e-6),
                            "after φ = {phase_pi}π: {after}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn push_off_is_a_step_to_the_fixed_target() {
        let pattern = FiveLinkPattern::default();
        let push = pattern.config().push_off_knee_rad;
        for act in ACTS {
            for (leg, knee, at) in [(Leg::Right, KR, 0.5 * PI), (Leg::Left, KL, 1.5 * PI)] {
                let before = pattern.desired(at - 1e-5, act)[knee];
                let after = pattern.desired(at + 1e-5, act)[knee];
                assert!(close(before, act[leg.index()], 1e-6));
                assert_eq!(
                    after.to_bits(),
                    push.to_bits(),
                    "exactly the target at once"
                );
                // Held at the target until the leg lifts off.
                for i in 1..100 {
                    let phase = at + (0.5 * PI - 1e-4) * i as f32 / 100.0;
                    assert_eq!(pattern.desired(phase, act)[knee].to_bits(), push.to_bits());
                }
                let t = pattern.targets(at + 1e-5, act, 8.0);
                assert!(t.velocity_rad_s[knee].abs() < f32::MIN_POSITIVE);
            }
        }
    }

    #[test]
    fn every_segment_starts_and_ends_at_rest_and_joins_continuously() {
        let pattern = FiveLinkPattern::default();
        let omega = 8.0;
        for act in ACTS {
            for (j, phase_pi) in (0..4).flat_map(|j| via_phases_pi(j).map(|p| (j, p))) {
                let phase = phase_pi * PI;
                let eps = 1e-5;
                let before = pattern.targets(phase - eps, act, omega);
                let after = pattern.targets(phase + eps, act, omega);
                for t in [before, after] {
                    // At ε = 1e-5 rad from a via-point: |v| ≲ 30(ε/len)²·Δ·ω̂/len ≈ 1e-8 rad/s
                    // and |a| ≲ 60(ε/len)·Δ·ω̂²/len² ≈ 2e-2 rad/s², against peaks of ~17 rad/s
                    // and ~260 rad/s² (Δ = 1.75 rad in len = 0.5π).
                    let (v, a) = (t.velocity_rad_s[j], t.acceleration_rad_s2[j]);
                    assert!(v.abs() < 1e-5, "v = {v} at {phase_pi}π, joint {j}");
                    assert!(a.abs() < 5e-2, "a = {a} at {phase_pi}π, joint {j}");
                }
                if !is_push_off(j, phase_pi) {
                    let jump = (after.angle_rad[j] - before.angle_rad[j]).abs();
                    assert!(jump < 1e-6, "joint {j} jumps by {jump} at {phase_pi}π");
                }
            }
        }
    }

    #[test]
    fn desired_is_continuous_everywhere_but_the_push_off() {
        let pattern = FiveLinkPattern::default();
        let act = [0.4, -0.3];
        let n = 20_000;
        let step = 2.0 * PI / n as f32;
        // The steepest segment (60° → −0.3 rad in 0.5π) moves 15/8·Δ/len ≈ 1.6 rad/rad, i.e.
        // 5e-4 rad per sample; the push-offs step by 0.4 and 0.3 rad.
        let max_jump = 0.01;
        let mut prev = pattern.desired(0.0, act);
        let mut steps = [0usize; 4];
        for i in 1..=n {
            let phase = i as f32 * step;
            let now = pattern.desired(phase, act);
            for j in 0..4 {
                if (now[j] - prev[j]).abs() > max_jump {
                    steps[j] += 1;
                }
            }
            prev = now;
        }
        // Exactly one step per knee per cycle, none at the hips.
        assert_eq!(steps, [0, 1, 0, 1]);
    }

    #[test]
    fn segments_are_monotone_between_via_points() {
        let pattern = FiveLinkPattern::default();
        for act in ACTS {
            let bounds = [0.0, 0.5, 0.7, 1.0, 1.5, 1.7, 2.0];
            for w in bounds.windows(2) {
                let (a, b) = (w[0] * PI, w[1] * PI);
                let samples: Vec<[f32; 4]> = (1..200)
                    .map(|i| pattern.desired(a + (b - a) * i as f32 / 200.0, act))
                    .collect();
                for j in 0..4 {
                    let rising = samples.windows(2).any(|p| p[1][j] > p[0][j] + 1e-6);
                    let falling = samples.windows(2).any(|p| p[1][j] < p[0][j] - 1e-6);
                    assert!(!(rising && falling), "joint {j} not monotone on [{a}, {b}]");
                }
            }
        }
    }

    #[test]
    fn left_leg_is_the_right_leg_half_a_cycle_later() {
        let pattern = FiveLinkPattern::default();
        for act in ACTS {
            let swapped = [act[1], act[0]];
            for i in 0..500 {
                let phase = 2.0 * PI * i as f32 / 500.0;
                let now = pattern.desired(phase, act);
                let later = pattern.desired(phase + PI, swapped);
                // Up to the rounding of φ + π (slope ≤ 1.25 rad/rad, except at a push-off).
                for (l, r) in [(HL, HR), (KL, KR)] {
                    let ok = close(now[l], later[r], 1e-5);
                    let at_push_off = (wrap_two_pi(phase + PI) - 0.5 * PI).abs() < 1e-5;
                    assert!(ok || at_push_off, "φ = {phase}: {} vs {}", now[l], later[r]);
                }
            }
        }
    }

    #[test]
    fn target_velocity_and_acceleration_match_finite_differences_in_time() {
        let pattern = FiveLinkPattern::default();
        let omega = 8.0_f32;
        let act = [0.5, -0.25];
        let dt = 2e-3_f32;
        for i in 0..400 {
            let phase = 2.0 * PI * (i as f32 + 0.5) / 400.0;
            // Skip the two push-off instants.
            if [0.5 * PI, 1.5 * PI]
                .iter()
                .any(|&p| (phase - p).abs() < 3.0 * omega * dt)
            {
                continue;
            }
            let at = |t: f32| pattern.desired(phase + omega * t, act);
            let (m, c, p) = (at(-dt), at(0.0), at(dt));
            let t = pattern.targets(phase, act, omega);
            for j in 0..4 {
                let fd_v = (p[j] - m[j]) / (2.0 * dt);
                let fd_a = (p[j] - 2.0 * c[j] + m[j]) / (dt * dt);
                // Truncation: v ≤ dt²/6·max|d³θ/dt³| ≈ 1e-2 rad/s (peak ~17 rad/s), a ≤
                // dt²/12·max|d⁴θ/dt⁴| ≈ 0.15 rad/s² (peak ~260). Rounding of φ (ulp 5e-7 rad,
                // slope ≤ 1.6) and θ: a ≤ 4·1e-6/dt² ≈ 1 rad/s².
                assert!(close(t.velocity_rad_s[j], fd_v, 2e-2), "v φ={phase} j{j}");
                assert!(
                    close(t.acceleration_rad_s2[j], fd_a, 2.0),
                    "a φ={phase} j{j}"
                );
            }
        }
    }

    #[test]
    fn stance_leg_follows_the_right_touchdown_at_zero() {
        for (phase, leg) in [
            (0.0, Leg::Right),
            (0.5 * PI, Leg::Right),
            (PI - 1e-4, Leg::Right),
            (PI, Leg::Left),
            (1.5 * PI, Leg::Left),
            (2.0 * PI + 0.1, Leg::Right),
            (-0.1, Leg::Left),
        ] {
            assert_eq!(stance_leg(phase), leg, "φ = {phase}");
            assert_eq!(FiveLinkPattern::stance_leg(phase), leg);
        }
    }

    #[test]
    fn bad_inputs_give_non_finite_targets_only_where_they_enter() {
        let pattern = FiveLinkPattern::default();
        assert!(
            pattern
                .desired(f32::NAN, [0.0; 2])
                .iter()
                .all(|a| a.is_nan())
        );
        assert!(
            pattern
                .desired(f32::INFINITY, [0.0; 2])
                .iter()
                .all(|a| a.is_nan())
        );
        // A NaN θ_act for the left leg reaches only the left knee, and only on its θ_act
        // segments (stance hold and the descent to θ_act).
        for i in 0..100 {
            let phase = 2.0 * PI * i as f32 / 100.0;
            let d = pattern.desired(phase, [f32::NAN, 0.1]);
            assert!(d[HL].is_finite() && d[HR].is_finite() && d[KR].is_finite());
            let psi = wrap_two_pi(phase + PI);
            if [0.5 * PI, 1.5 * PI].iter().any(|b| (psi - b).abs() < 1e-4) {
                continue; // on a segment boundary
            }
            let uses_act = !(0.5 * PI..=1.5 * PI).contains(&psi);
            assert_eq!(d[KL].is_nan(), uses_act, "φ = {phase}");
        }
    }

    #[test]
    fn invalid_pattern_configs_are_refused() {
        let good = FiveLinkPatternConfig::default();
        assert!(FiveLinkPattern::new(good).is_ok());
        let cases = [
            (
                FiveLinkPatternConfig {
                    swing_knee_rad: f32::NAN,
                    ..good
                },
                PatternConfigError::Angle,
            ),
            (
                FiveLinkPatternConfig {
                    knee_via_phase_rad: PI,
                    ..good
                },
                PatternConfigError::KneePhase,
            ),
            (
                FiveLinkPatternConfig {
                    knee_via_phase_rad: 0.0,
                    ..good
                },
                PatternConfigError::KneePhase,
            ),
            (
                FiveLinkPatternConfig {
                    hip_via_phase_rad: 3.5,
                    ..good
                },
                PatternConfigError::HipPhase,
            ),
        ];
        for (config, err) in cases {
            assert_eq!(FiveLinkPattern::new(config), Err(err));
        }
        // The hip may reach its target exactly at lift-off (no hold).
        let no_hold = FiveLinkPatternConfig {
            hip_via_phase_rad: PI,
            ..good
        };
        let p = FiveLinkPattern::new(no_hold).unwrap();
        assert!(close(p.desired(PI - 1e-4, [0.0; 2])[HR], 10.0 * DEG, 1e-6));
    }

    #[test]
    fn three_link_sinusoid_at_known_phases() {
        let pattern = ThreeLinkPattern::default();
        let a = 10.0 * DEG;
        assert!(close(pattern.amplitude_rad, a, 1e-9));
        for (phase, sin) in [
            (0.0, 0.0),
            (PI / 6.0, 0.5),
            (0.5 * PI, 1.0),
            (5.0 * PI / 6.0, 0.5),
            (PI, 0.0),
            (1.5 * PI, -1.0),
            (2.5 * PI, 1.0),
        ] {
            let d = pattern.desired(phase);
            // Eq. (5): left hip a·sin φ; eq. (6): right hip −a·sin φ; no knees.
            assert!(close(d[HL], a * sin, 1e-6), "φ = {phase}: {}", d[HL]);
            assert!(close(d[HR], -a * sin, 1e-6));
            assert!(d[KL].abs() < f32::MIN_POSITIVE && d[KR].abs() < f32::MIN_POSITIVE);
        }
        let omega = 10.0;
        let t = pattern.targets(0.0, omega);
        assert!(close(t.velocity_rad_s[HL], a * omega, 1e-6));
        assert!(close(t.velocity_rad_s[HR], -a * omega, 1e-6));
        let t = pattern.targets(0.5 * PI, omega);
        assert!(close(t.acceleration_rad_s2[HL], -a * omega * omega, 1e-4));
    }
}
