//! The ground: a sloped plane, and the compliant contact law at each sphere that touches it.
//!
//! The ground is the plane through the world origin that falls by `tan(slope)` per metre of
//! forward travel (a positive slope is downhill in +x). A contact sphere of radius `r` whose
//! centre is `d` above the plane (along its normal) penetrates by `δ = r − d`. While `δ > 0`:
//!
//! ```text
//! normal:      F_n = max(0, k δ (1 − d v_n))             (Hunt–Crossley, never pulls)
//! tangential:  F_t = −μ F_n · v_t / max(|v_t|, v_s)      (Coulomb, regularised below v_s)
//! ```
//!
//! where `v_n` and `v_t` are the normal (positive = separating) and downhill-tangential velocities
//! of the body point at the bottom of the sphere (so a rolling foot has no slip). The normal
//! damping `k d δ` grows with the penetration (Hunt and Crossley, 1975), so the force is
//! continuous at touchdown and fades to zero at lift-off instead of jumping. The world integrates
//! both damping terms implicitly (see [`crate::world`]): the law is handed over as a spring force
//! and two damping coefficients, [`ContactLaw`], and the new velocities give the forces applied.
//! Written with the secant coefficient `μ F_n / max(|v_t|, v_s)`, friction can slow a sliding
//! foot to rest within one step but never reverse it, however stiff the regularisation.
//!
//! # Parameters ([`ContactParams::default`])
//!
//! The robots weigh `W ≈ 35 N` (3.58 kg five-link, 3.6 kg three-link).
//!
//! - Stiffness `k = 35 kN/m`: the whole weight on one foot compresses it by `W/k ≈ 1.0 mm`
//!   (0.5 mm in double support): stiff enough that the leg geometry is that of a rigid floor,
//!   soft enough for the explicit spring at the 1 ms default step: the robot bounces on it at
//!   `√(k/m) ≈ 99 rad/s`, and the lightest effective mass at a foot or knee (36 g, a shin swung
//!   on a free thigh) at ~990 rad/s, `ω h ≈ 1`, inside explicit stability `ω h < 2`.
//! - Dissipation `d = 20 s/m`: at the static penetration the damping `k d δ = W d ≈ 700 N·s/m`
//!   is `2√(k m)`, critical for the whole robot on one foot, so a stance settles in ~20 ms; a
//!   landing faster than `1/d = 5 cm/s` does not bounce (restitution ≈ 0, the inelastic foot
//!   impact of walking models).
//! - Friction `μ = 0.8`: rubber foot pads on a floor or a treadmill belt (0.6–1.0); the paper gives
//!   none, and walking needs far less (a stance foot uses `|F_t/F_n| ≲ 0.3`).
//! - Regularisation `v_s = 1 mm/s`: a stuck foot creeps at `v_s · (F_t / μ F_n)`, < 0.3 mm over
//!   a 0.3 s stance; lower values only cost conditioning, since the damping is implicit.

use serde::{Deserialize, Serialize};

/// Parameters of the contact law, shared by every contact sphere (feet, knees, hip).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactParams {
    /// Normal stiffness `k`, N/m.
    pub stiffness_n_per_m: f64,
    /// Hunt–Crossley dissipation `d`, s/m: the normal damping is `k d δ`.
    pub dissipation_s_per_m: f64,
    /// Coulomb friction coefficient `μ` (static = kinetic).
    pub friction_coefficient: f64,
    /// Slip speed `v_s` below which friction grows linearly with the speed, m/s.
    pub stiction_velocity_m_s: f64,
}

impl Default for ContactParams {
    /// The values derived in the module documentation.
    fn default() -> Self {
        ContactParams {
            // W / k ≈ 1 mm with the whole 35 N robot on one foot.
            stiffness_n_per_m: 3.5e4,
            // k d δ_static = W d = 2 √(k m): critical for the 3.58 kg robot resting on one foot.
            dissipation_s_per_m: 20.0,
            // Rubber pad on floor; the paper gives no value.
            friction_coefficient: 0.8,
            // Stuck-foot creep < 0.3 mm per stance.
            stiction_velocity_m_s: 1.0e-3,
        }
    }
}

impl ContactParams {
    /// The static penetration, m, when `load_n` rests on `feet` contacts.
    pub fn static_penetration_m(&self, load_n: f64, feet: usize) -> f64 {
        load_n / (self.stiffness_n_per_m * feet.max(1) as f64)
    }

    /// Checks that every parameter is physical; the error names the field and the allowed values.
    pub fn validate(&self) -> Result<(), (&'static str, f64, &'static str)> {
        let fields = [
            ("contact.stiffness_n_per_m", self.stiffness_n_per_m, true),
            (
                "contact.dissipation_s_per_m",
                self.dissipation_s_per_m,
                false,
            ),
            (
                "contact.friction_coefficient",
                self.friction_coefficient,
                false,
            ),
            (
                "contact.stiction_velocity_m_s",
                self.stiction_velocity_m_s,
                true,
            ),
        ];
        for (field, value, strictly) in fields {
            let ok = value.is_finite() && if strictly { value > 0.0 } else { value >= 0.0 };
            if !ok {
                let allowed = if strictly {
                    "a finite number > 0"
                } else {
                    "a finite number >= 0"
                };
                return Err((field, value, allowed));
            }
        }
        Ok(())
    }

    /// The contact law at penetration `penetration_m` with the contact point's normal velocity
    /// `normal_velocity_m_s` (positive = separating) and tangential slip speed
    /// `slip_speed_m_s` (magnitude). `None` when there is no force: no penetration, or the
    /// spring-damper would pull.
    pub fn law(
        &self,
        penetration_m: f64,
        normal_velocity_m_s: f64,
        slip_speed_m_s: f64,
    ) -> Option<ContactLaw> {
        if penetration_m <= 0.0 {
            return None;
        }
        let spring_n = self.stiffness_n_per_m * penetration_m;
        let damping_n_s_per_m = spring_n * self.dissipation_s_per_m;
        let normal_n = spring_n - damping_n_s_per_m * normal_velocity_m_s;
        if normal_n <= 0.0 {
            return None;
        }
        let slip = slip_speed_m_s.abs().max(self.stiction_velocity_m_s);
        Some(ContactLaw {
            spring_n,
            normal_damping_n_s_per_m: damping_n_s_per_m,
            tangential_damping_n_s_per_m: self.friction_coefficient * normal_n / slip,
        })
    }
}

/// The contact law at one point, linear in the contact point's velocity `(v_n, v_t)`:
/// `F_n = spring_n − normal_damping · v_n`, `F_t = −tangential_damping · v_t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactLaw {
    /// The spring force `k δ`, N.
    pub spring_n: f64,
    /// The Hunt–Crossley damping `k d δ`, N·s/m.
    pub normal_damping_n_s_per_m: f64,
    /// The secant friction coefficient `μ F_n / max(|v_t|, v_s)`, N·s/m.
    pub tangential_damping_n_s_per_m: f64,
}

/// A ground plane of constant slope through the world origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ground {
    slope_rad: f64,
    normal: [f64; 2],
    tangent: [f64; 2],
}

impl Ground {
    /// A plane with `slope_rad` (positive = downhill in +x).
    pub fn new(slope_rad: f64) -> Self {
        let (s, c) = slope_rad.sin_cos();
        Ground {
            slope_rad,
            normal: [s, c],
            tangent: [c, -s],
        }
    }

    /// The slope, rad.
    pub fn slope_rad(&self) -> f64 {
        self.slope_rad
    }

    /// The outward unit normal `(sin α, cos α)`.
    pub fn normal(&self) -> [f64; 2] {
        self.normal
    }

    /// The downhill unit tangent `(cos α, −sin α)`: "forward along the slope".
    pub fn tangent(&self) -> [f64; 2] {
        self.tangent
    }

    /// The height of the surface at `x_m`, m.
    pub fn height_at(&self, x_m: f64) -> f64 {
        -x_m * self.slope_rad.tan()
    }

    /// The vertical height of `point_m` above the surface, m.
    pub fn height_above(&self, point_m: [f64; 2]) -> f64 {
        point_m[1] - self.height_at(point_m[0])
    }

    /// The distance of `point_m` from the plane along its normal, m (negative below it).
    pub fn signed_distance(&self, point_m: [f64; 2]) -> f64 {
        self.normal[0] * point_m[0] + self.normal[1] * point_m[1]
    }

    /// The coordinate of `point_m` along the downhill tangent, m.
    pub fn along_slope(&self, point_m: [f64; 2]) -> f64 {
        self.tangent[0] * point_m[0] + self.tangent[1] * point_m[1]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_contact_never_pulls() {
        let p = ContactParams::default();
        assert!(p.law(-1e-3, 0.0, 0.0).is_none());
        // Separating faster than the spring pushes: no force.
        assert!(p.law(1e-3, 1.0, 0.0).is_none());
        let law = p.law(1e-3, 0.0, 0.0).unwrap();
        assert!((law.spring_n - 35.0).abs() < 1e-9);
    }

    #[test]
    fn friction_saturates_at_mu_times_normal_force() {
        let p = ContactParams::default();
        let slip_m_s = 0.5;
        let law = p.law(1e-3, 0.0, slip_m_s).unwrap();
        let friction_n = law.tangential_damping_n_s_per_m * slip_m_s;
        assert!((friction_n - p.friction_coefficient * 35.0).abs() < 1e-9);
    }

    #[test]
    fn the_ground_normal_points_up_the_downhill_slope() {
        let g = Ground::new(0.1);
        assert!(g.height_at(1.0) < 0.0, "positive slope falls in +x");
        let t = g.tangent();
        let n = g.normal();
        assert!((t[0] * n[0] + t[1] * n[1]).abs() < 1e-15);
        assert!(g.signed_distance([1.0, g.height_at(1.0)]).abs() < 1e-15);
    }
}
