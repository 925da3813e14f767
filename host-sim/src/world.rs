//! The simulated world: one robot on its boom, the ground, and the integrator.
//!
//! [`World::step_tick`] advances one control period (1 ms) with the joint torques held, in
//! [`WorldConfig::substeps`] equal sub-steps of `h`. Each sub-step is a kick–drift–kick
//! (velocity Verlet) step whose kicks take the damping implicitly:
//!
//! ```text
//! (M + h/2 D) (q̇½ − q̇ₙ)   = h/2 (τ + f(qₙ)   − D q̇ₙ)        kick, forces at the start
//! q_{n+1} = qₙ + h q̇½                                         drift
//! (M + h/2 D) (q̇ₙ₊₁ − q̇½) = h/2 (τ + f(qₙ₊₁) − D q̇½)        kick, forces at the end
//! ```
//!
//! with `f = −b(q, q̇) + Σ J_nᵀ k δ`: the bias forces of [`crate::dynamics`] and the contact
//! springs of [`crate::contact`]; `D` gathers the contact damping (normal `c`, tangential secant
//! friction) and the joint damping. `M` and `D` are evaluated at each configuration, so the forces
//! at the end of one sub-step serve the first kick of the next: one dynamics evaluation and one
//! Cholesky factorization per sub-step. The Coriolis forces at the end are evaluated at the
//! velocity extrapolated to `2 q̇½ − q̇ₙ`, which keeps the scheme second order (with `q̇½`
//! instead, it is first order: at 0.2 ms steps an undamped swing gained 1.5 % of its energy in
//! 10 s; with the extrapolation, 1.6e-6).
//!
//! Taking the damping implicitly makes the stiff friction regularisation and the critically damped
//! contact stable for any effective mass (as MuJoCo's implicit damping and Drake's TAMSI do), so
//! the step is set by accuracy and the explicit contact spring (`ω h < 2`), see
//! [`DEFAULT_SUBSTEPS`].
//!
//! Modes: [`Mode::Ground`], the robot on the sloped ground, free in x and z; [`Mode::Stand`],
//! the hip held fixed in the air (the robot hanging on its boom), the legs swinging freely with no
//! ground, to try servo gains and trajectories.
//!
//! Contact spheres: a foot at each leg tip, and the knees and the hip, which touch the ground
//! only in a fall ([`World::fallen`]). The robot's links do not collide with each other.
//!
//! The same inputs give bit-identical trajectories: the step is a fixed sequence of f64
//! operations, with no threads, clocks, hashing or allocation.

use crate::contact::{ContactLaw, ContactParams, Ground};
use crate::dynamics::{DofMatrix, DofVector, Kinematics, MAX_DOF, Multibody};
use crate::model::{ModelError, RobotModel};
use footfall_hal::types::{Joint, Leg};

use serde::{Deserialize, Serialize};

mod measures;

/// What holds the robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum Mode {
    /// On the ground, free to move in x and z (the boom only holds the trunk's pitch).
    Ground,
    /// Hanging on the boom with the hip held at `(hip_x_m, hip_z_m)` (world), no ground.
    Stand {
        /// Hip x, m.
        hip_x_m: f64,
        /// Hip z, m.
        hip_z_m: f64,
    },
}

/// Feet closer than this along the slope, m, are side by side for [`FootClearance::CompassGait`]:
/// neither is behind the other.
const COINCIDENT_M: f64 = 1.0e-3;

/// Swing-foot clearance, for a robot whose straight swing leg would scuff the ground.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FootClearance {
    /// Feet touch the ground whenever they reach it.
    #[default]
    Off,
    /// The compass-gait convention for straight legs: a foot behind the other, supporting foot
    /// (along the slope, by more than 1 mm) is the swing foot, whether it has lifted clear or
    /// is still on the ground, and passes through the ground until it is ahead of the other foot
    /// and clear of the surface; from then on it lands normally. So at a touchdown the trailing
    /// foot swings at once, and a start with both feet down swings the one behind (feet side by
    /// side both stay down until one is behind). A robot with both feet in the air (dropped, or
    /// in flight) keeps both feet able to land. Knees and hip always touch. For the 3-link robot, whose straight swing leg would scuff at
    /// mid-swing; a robot with knees lifts its swing foot and needs none.
    CompassGait,
}

/// Everything about the world except the robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    /// Ground slope, rad; positive is downhill in +x.
    pub slope_rad: f64,
    /// What holds the robot.
    pub mode: Mode,
    /// Contact law parameters.
    pub contact: ContactParams,
    /// Gravitational acceleration, m/s², pointing down (−z).
    pub gravity_m_s2: f64,
    /// Control period: torques are held over it, s.
    pub control_period_s: f64,
    /// Integration sub-steps per control period.
    pub substeps: u32,
    /// Viscous friction at every hip and knee, N·m·s/rad.
    pub joint_damping_nm_s_per_rad: f64,
    /// Swing-foot clearance rule.
    pub foot_clearance: FootClearance,
}

/// Sub-steps per 1 ms tick: one, a 1 ms step. The scheme is second order in free motion and
/// first order through contact; at 1 ms a landing stays within 0.1 mm and 1.4 mrad of a 100×
/// finer solution, an undamped 10 s swing keeps its energy to 8e-5, and the lightest contact
/// (a 36 g effective mass at the foot) has `ω h ≈ 1`, inside the explicit-spring limit of 2
/// (`tests/physics_*.rs`). This is what lets the simulator run at over 1000× real time
/// (`benches/sim_step.rs`); 2–5 sub-steps halve to fifth the contact error where a study needs
/// it.
pub const DEFAULT_SUBSTEPS: u32 = 1;

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            slope_rad: 0.0,
            mode: Mode::Ground,
            contact: ContactParams::default(),
            gravity_m_s2: 9.81,
            // The paper's controller runs at 1 kHz.
            control_period_s: 1.0e-3,
            substeps: DEFAULT_SUBSTEPS,
            // The paper models no joint friction.
            joint_damping_nm_s_per_rad: 0.0,
            foot_clearance: FootClearance::Off,
        }
    }
}

impl WorldConfig {
    /// Checks every field; the error names the field and the allowed values.
    pub fn validate(&self) -> Result<(), WorldError> {
        let invalid = |field, value, allowed| WorldError::Config {
            field,
            value,
            allowed,
        };
        if !(self.slope_rad.is_finite() && self.slope_rad.abs() < 1.4) {
            return Err(invalid(
                "slope_rad",
                self.slope_rad,
                "a number in (-1.4, 1.4)",
            ));
        }
        if let Mode::Stand { hip_x_m, hip_z_m } = self.mode {
            if !hip_x_m.is_finite() {
                return Err(invalid("mode.stand.hip_x_m", hip_x_m, "a finite number"));
            }
            if !hip_z_m.is_finite() {
                return Err(invalid("mode.stand.hip_z_m", hip_z_m, "a finite number"));
            }
        }
        self.contact
            .validate()
            .map_err(|(field, value, allowed)| invalid(field, value, allowed))?;
        if !(self.gravity_m_s2.is_finite() && self.gravity_m_s2 >= 0.0) {
            return Err(invalid(
                "gravity_m_s2",
                self.gravity_m_s2,
                "a finite number >= 0",
            ));
        }
        if !(self.control_period_s.is_finite() && self.control_period_s > 0.0) {
            return Err(invalid(
                "control_period_s",
                self.control_period_s,
                "a finite number > 0",
            ));
        }
        if !(1..=100_000).contains(&self.substeps) {
            return Err(invalid(
                "substeps",
                f64::from(self.substeps),
                "an integer in 1..=100000",
            ));
        }
        if !(self.joint_damping_nm_s_per_rad.is_finite() && self.joint_damping_nm_s_per_rad >= 0.0)
        {
            return Err(invalid(
                "joint_damping_nm_s_per_rad",
                self.joint_damping_nm_s_per_rad,
                "a finite number >= 0",
            ));
        }
        Ok(())
    }

    /// The integration step, s.
    pub fn substep_s(&self) -> f64 {
        self.control_period_s / f64::from(self.substeps)
    }
}

/// The errors of the simulated world.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    /// The robot description is invalid.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A configuration field is out of range.
    #[error("world field `{field}` = {value}: must be {allowed}")]
    Config {
        /// The field, as a path (`contact.stiffness_n_per_m`).
        field: &'static str,
        /// The value found.
        value: f64,
        /// The values allowed.
        allowed: &'static str,
    },
    /// A state entry is not finite.
    #[error("state: `{coordinate}` is not finite")]
    NonFiniteState {
        /// The coordinate's name (`knee_l_dot` for a velocity).
        coordinate: String,
    },
    /// A torque command is not finite.
    #[error("torque of joint {joint:?} is not finite")]
    NonFiniteTorque {
        /// The joint.
        joint: Joint,
    },
    /// The integration produced a non-finite state; the world keeps the last finite one.
    #[error("the simulation diverged at t = {time_s} s")]
    Diverged {
        /// Simulated time of the failed tick, s.
        time_s: f64,
    },
}

/// Positions and velocities of every generalized coordinate, in the order of
/// [`RobotModel::coordinate_names`]. Entries beyond the robot's [`RobotModel::dof`] are zero.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct State {
    /// Coordinates: hip x and z, m; joint angles, rad.
    pub q: [f64; MAX_DOF],
    /// Their rates: m/s and rad/s.
    pub qd: [f64; MAX_DOF],
}

impl State {
    /// A state from slices in state order; `None` unless both hold exactly `model.dof()` values.
    pub fn from_slices(model: &RobotModel, q: &[f64], qd: &[f64]) -> Option<State> {
        let n = model.dof();
        if q.len() != n || qd.len() != n {
            return None;
        }
        let mut s = State::default();
        s.q[..n].copy_from_slice(q);
        s.qd[..n].copy_from_slice(qd);
        Some(s)
    }

    /// At rest with the hip at `(hip_x_m, hip_z_m)` and every joint straight: hanging on the boom.
    pub fn hanging(hip_x_m: f64, hip_z_m: f64) -> State {
        let mut s = State::default();
        s.q[0] = hip_x_m;
        s.q[1] = hip_z_m;
        s
    }

    /// At rest, legs straight and vertical, feet just touching the ground below the hip at x = 0.
    pub fn standing(model: &RobotModel, slope_rad: f64) -> State {
        // Foot centre (0, z − L) at distance r from the plane: (z − L) cos α = r.
        let z = model.leg_length_m() + model.foot_radius_m / slope_rad.cos();
        State::hanging(0.0, z)
    }

    /// Double support just after the right foot's touchdown: legs straight, `inter_leg_angle_rad`
    /// apart and symmetric about the ground normal (right leg ahead), both feet just touching the
    /// ground, hip at x = 0. The robot rolls forward over the right foot with the horizontal hip
    /// velocity `forward_velocity_m_s`, both legs turning at the same rate, so the left (trailing)
    /// foot lifts off at once.
    pub fn double_support(
        model: &RobotModel,
        slope_rad: f64,
        inter_leg_angle_rad: f64,
        forward_velocity_m_s: f64,
    ) -> State {
        let l = model.leg_length_m();
        let r = model.foot_radius_m;
        let half = 0.5 * inter_leg_angle_rad;
        let (hip_left, hip_right) = (slope_rad + half, slope_rad - half);
        // Hip at normal distance L cos(half) + r from the plane.
        let z = (l * half.cos() + r) / slope_rad.cos();
        // The right leg rolls on its foot: the hip turns about the ground contact point.
        let (s_a, c_a) = slope_rad.sin_cos();
        let (s_r, c_r) = hip_right.sin_cos();
        let rate = forward_velocity_m_s / (l * c_r + r * c_a);
        let mut s = State::hanging(0.0, z);
        s.qd[0] = rate * (l * c_r + r * c_a);
        s.qd[1] = -rate * (l * s_r + r * s_a);
        for (leg, angle) in [(Leg::Left, hip_left), (Leg::Right, hip_right)] {
            if let Some(i) = model.coordinate_index(Joint::hip(leg)) {
                s.q[i] = angle;
                s.qd[i] = rate;
            }
        }
        s
    }

    fn q_vector(&self) -> DofVector {
        DofVector::from_column_slice(&self.q)
    }

    fn qd_vector(&self) -> DofVector {
        DofVector::from_column_slice(&self.qd)
    }
}

/// A contact sphere on the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Site {
    /// A foot at a leg tip.
    Foot(Leg),
    /// A knee (5-link robot).
    Knee(Leg),
    /// The hip.
    Hip,
}

/// The force on one contact sphere over the last sub-step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactForce {
    /// Which sphere.
    pub site: Site,
    /// Whether the ground pushed on it.
    pub active: bool,
    /// Penetration into the ground, m (negative: above it).
    pub penetration_m: f64,
    /// Normal force, N (≥ 0 up to round-off).
    pub normal_n: f64,
    /// Friction force along the downhill tangent, N.
    pub tangential_n: f64,
    /// Where the sphere is nearest the ground, on the surface (world), m.
    pub point_m: [f64; 2],
}

impl ContactForce {
    fn idle(site: Site) -> Self {
        ContactForce {
            site,
            active: false,
            penetration_m: f64::NEG_INFINITY,
            normal_n: 0.0,
            tangential_n: 0.0,
            point_m: [0.0; 2],
        }
    }

    /// The force in world axes `(F_x, F_z)`, N.
    pub fn world_n(&self, ground: &Ground) -> [f64; 2] {
        let n = ground.normal();
        let t = ground.tangent();
        [
            self.normal_n * n[0] + self.tangential_n * t[0],
            self.normal_n * n[1] + self.tangential_n * t[1],
        ]
    }
}

const MAX_SITES: usize = 5;

#[derive(Debug, Clone, Copy, PartialEq)]
struct SiteSpec {
    site: Site,
    body: usize,
    local_m: [f64; 2],
    radius_m: f64,
}

/// What does not change while the world runs: the tree, the ground, the contact spheres, which
/// coordinates move.
#[derive(Debug, Clone)]
struct Plant {
    multibody: Multibody,
    ground: Ground,
    ground_mode: bool,
    compass_gait: bool,
    contact: ContactParams,
    gravity_m_s2: f64,
    sites: [SiteSpec; MAX_SITES],
    site_count: usize,
    /// 1 for the coordinates integrated (all of the robot's, less x and z in stand mode), 0 for
    /// those held still.
    free: [f64; MAX_DOF],
    /// Joint damping per coordinate, N·m·s/rad (zero for x and z).
    joint_damping: [f64; MAX_DOF],
}

/// The contact bookkeeping that evolves with the state.
#[derive(Debug, Clone, Copy)]
struct ContactBook {
    forces: [ContactForce; MAX_SITES],
    /// Compass-gait clearance: whether each foot may touch the ground.
    armed: [bool; 2],
    fallen: bool,
}

/// A contact pushing at one configuration: which site, its Jacobian rows, its law.
#[derive(Debug, Clone, Copy)]
struct ActiveContact {
    site: usize,
    normal_row: [f64; MAX_DOF],
    tangent_row: [f64; MAX_DOF],
    law: ContactLaw,
}

/// The forces at one configuration, factored for a half kick.
#[derive(Debug, Clone, Copy)]
struct Evaluation {
    /// Unit lower factor `L` of `M + h/2 D = L D Lᵀ` over the free coordinates (row-major).
    factor: [[f64; MAX_DOF]; MAX_DOF],
    /// The diagonal `D` of that factorization.
    diagonal: [f64; MAX_DOF],
    /// Its reciprocals.
    inverse_diagonal: [f64; MAX_DOF],
    /// Generalized forces except the joint torques and the damping: `−b + Σ J_nᵀ k δ`.
    force: [f64; MAX_DOF],
    active: [ActiveContact; MAX_SITES],
    active_count: usize,
    /// Scratch for the evaluation: kinematics, mass matrix, bias forces.
    kinematics: Kinematics,
    mass: DofMatrix,
    bias: DofVector,
}

impl Evaluation {
    const EMPTY: Evaluation = Evaluation {
        factor: [[0.0; MAX_DOF]; MAX_DOF],
        diagonal: [0.0; MAX_DOF],
        inverse_diagonal: [0.0; MAX_DOF],
        force: [0.0; MAX_DOF],
        active: [ActiveContact {
            site: 0,
            normal_row: [0.0; MAX_DOF],
            tangent_row: [0.0; MAX_DOF],
            law: ContactLaw {
                spring_n: 0.0,
                normal_damping_n_s_per_m: 0.0,
                tangential_damping_n_s_per_m: 0.0,
            },
        }; MAX_SITES],
        active_count: 0,
        kinematics: Kinematics::EMPTY,
        mass: DofMatrix::from_array_storage(nalgebra::ArrayStorage([[0.0; MAX_DOF]; MAX_DOF])),
        bias: DofVector::from_array_storage(nalgebra::ArrayStorage([[0.0; MAX_DOF]; 1])),
    };
}

fn dot(a: &[f64; MAX_DOF], b: &DofVector) -> f64 {
    let mut s = 0.0;
    for i in 0..MAX_DOF {
        s += a[i] * b[i];
    }
    s
}

// Index loops read as the matrix formulas they implement.
#[allow(clippy::needless_range_loop)]
impl Plant {
    /// Fills `out` with the forces at `q`: bias forces at `qd_bias`, the contact law at the
    /// contact points' velocities from `qd_contact`, and the factor of `M + h/2 D`. `false` if
    /// that matrix is not positive definite.
    fn evaluate(
        &self,
        q: &DofVector,
        qd_bias: &DofVector,
        qd_contact: &DofVector,
        h: f64,
        book: &mut ContactBook,
        out: &mut Evaluation,
    ) -> bool {
        let mb = &self.multibody;
        let kin = &mut out.kinematics;
        mb.kinematics_into(q, mb.reference_point(q), kin);
        let kin = &out.kinematics;
        if self.ground_mode && self.compass_gait {
            self.update_clearance(kin, book);
        }
        let (mass, bias) = (&mut out.mass, &mut out.bias);
        mb.mass_matrix_and_bias_into(kin, qd_bias, self.gravity_m_s2, mass, bias);
        // Symmetric, so the column-major storage reads as rows.
        let mut system = out.mass.data.0;
        for i in 0..MAX_DOF {
            out.force[i] = -out.bias[i];
        }
        let half_h = 0.5 * h;
        for i in 0..MAX_DOF {
            system[i][i] += half_h * self.joint_damping[i];
        }

        // Contacts: spring force explicit, damping implicit.
        out.active_count = 0;
        if self.ground_mode {
            let n = self.ground.normal();
            let t = self.ground.tangent();
            for k in 0..self.site_count {
                let spec = self.sites[k];
                let centre = mb.point_position(kin, spec.body, spec.local_m);
                let distance = self.ground.signed_distance(centre);
                let penetration_m = spec.radius_m - distance;
                let report = &mut book.forces[k];
                report.penetration_m = penetration_m;
                report.point_m = [centre[0] - distance * n[0], centre[1] - distance * n[1]];
                if penetration_m <= 0.0 {
                    continue;
                }
                match spec.site {
                    Site::Foot(leg) => {
                        if !book.armed[leg.index()] {
                            continue;
                        }
                    }
                    Site::Knee(_) | Site::Hip => book.fallen = true,
                }
                // The material point at the bottom of the sphere: a rolling foot does not slip.
                let bottom = [
                    centre[0] - spec.radius_m * n[0],
                    centre[1] - spec.radius_m * n[1],
                ];
                let jac = mb.point_jacobian(kin, spec.body, bottom);
                let support = mb.support(spec.body);
                let mut jn = [0.0; MAX_DOF];
                let mut jt = [0.0; MAX_DOF];
                for &j in support {
                    jn[j] = jac[(0, j)] * n[0] + jac[(1, j)] * n[1];
                    jt[j] = jac[(0, j)] * t[0] + jac[(1, j)] * t[1];
                }
                let vn = dot(&jn, qd_contact);
                let vt = dot(&jt, qd_contact);
                let Some(law) = self.contact.law(penetration_m, vn, vt) else {
                    continue;
                };
                let cn = half_h * law.normal_damping_n_s_per_m;
                let ct = half_h * law.tangential_damping_n_s_per_m;
                // Only the lower triangle is factored; the Jacobian is zero off the support.
                for (a, &i) in support.iter().enumerate() {
                    out.force[i] += jn[i] * law.spring_n;
                    let (ni, ti) = (cn * jn[i], ct * jt[i]);
                    for &j in &support[..=a] {
                        system[i][j] += ni * jn[j] + ti * jt[j];
                    }
                }
                out.active[out.active_count] = ActiveContact {
                    site: k,
                    normal_row: jn,
                    tangent_row: jt,
                    law,
                };
                out.active_count += 1;
            }
        }

        // Locked coordinates (x and z in stand mode, those the robot lacks): identity rows, so
        // every loop below runs over all MAX_DOF entries and unrolls.
        for i in 0..MAX_DOF {
            if self.free[i] == 0.0 {
                for j in 0..MAX_DOF {
                    system[i][j] = 0.0;
                    system[j][i] = 0.0;
                }
                system[i][i] = 1.0;
            }
        }
        // (Only the lower triangle of `system` is read from here on.)
        // L D Lᵀ (no square roots; one division per column); w = L D row by row.
        let l = &mut out.factor;
        let d = &mut out.diagonal;
        let inv = &mut out.inverse_diagonal;
        let mut w = [[0.0; MAX_DOF]; MAX_DOF];
        for j in 0..MAX_DOF {
            let mut dj = system[j][j];
            for k in 0..j {
                dj -= w[j][k] * l[j][k];
            }
            if dj.is_nan() || dj <= 0.0 {
                return false;
            }
            d[j] = dj;
            inv[j] = 1.0 / dj;
            for i in j + 1..MAX_DOF {
                let mut s = system[i][j];
                for k in 0..j {
                    s -= w[i][k] * l[j][k];
                }
                w[i][j] = s;
                l[i][j] = s * inv[j];
            }
        }
        true
    }

    /// The velocity change of a half kick from `qd`: `(M + h/2 D) Δ = h/2 (τ + f − D qd)`.
    fn kick(&self, e: &Evaluation, tau: &DofVector, qd: &DofVector, h: f64) -> DofVector {
        let half_h = 0.5 * h;
        let mut x = [0.0; MAX_DOF];
        for i in 0..MAX_DOF {
            x[i] = tau[i] + e.force[i] - self.joint_damping[i] * qd[i];
        }
        for c in &e.active[..e.active_count] {
            let sn = c.law.normal_damping_n_s_per_m * dot(&c.normal_row, qd);
            let st = c.law.tangential_damping_n_s_per_m * dot(&c.tangent_row, qd);
            for i in 0..MAX_DOF {
                x[i] -= c.normal_row[i] * sn + c.tangent_row[i] * st;
            }
        }
        // Solve L D Lᵀ Δ = h/2 x; locked coordinates get no force, so they stay at rest.
        let l = &e.factor;
        for i in 0..MAX_DOF {
            let mut s = half_h * self.free[i] * x[i];
            for k in 0..i {
                s -= l[i][k] * x[k];
            }
            x[i] = s;
        }
        for i in (0..MAX_DOF).rev() {
            let mut s = x[i] * e.inverse_diagonal[i];
            for k in i + 1..MAX_DOF {
                s -= l[k][i] * x[k];
            }
            x[i] = s;
        }
        DofVector::from(x)
    }

    /// Compass-gait clearance: a foot clear of the ground behind the other, supporting foot is
    /// disarmed (it swings through the ground) until it is ahead of the other foot along the slope
    /// and clear of the surface.
    fn update_clearance(&self, kin: &Kinematics, book: &mut ContactBook) {
        let mut along = [0.0; 2];
        let mut clear = [false; 2];
        for spec in &self.sites[..self.site_count] {
            if let Site::Foot(leg) = spec.site {
                let centre = self.multibody.point_position(kin, spec.body, spec.local_m);
                along[leg.index()] = self.ground.along_slope(centre);
                clear[leg.index()] = self.ground.signed_distance(centre) >= spec.radius_m;
            }
        }
        for leg in Leg::BOTH {
            let (i, o) = (leg.index(), leg.other().index());
            let other_supports = book.armed[o] && !clear[o];
            // Behind a supporting foot, a foot swings, whatever its height: lifted clear, or
            // still on the ground (dragged after the other's touchdown, or both feet down at the
            // start). Feet within COINCIDENT_M of each other stay as they are.
            if book.armed[i] && other_supports && along[i] < along[o] - COINCIDENT_M {
                book.armed[i] = false;
            }
            if !book.armed[i] && clear[i] && along[i] > along[o] {
                book.armed[i] = true;
            }
        }
    }
}

/// The robot, the ground and the integrator.
#[derive(Debug, Clone)]
pub struct World {
    model: RobotModel,
    config: WorldConfig,
    plant: Plant,
    q: DofVector,
    qd: DofVector,
    ticks: u64,
    book: ContactBook,
    /// Two evaluation buffers: the forces at the current state (`current`, computed at the end of
    /// the last sub-step and reused by the first half kick of the next) and the one being filled.
    evaluations: [Evaluation; 2],
    current: usize,
    /// Whether `evaluations[current]` belongs to the current state (not after a state change).
    evaluated: bool,
}

impl World {
    /// A world holding `model`, configured by `config`, starting from `initial`. In stand mode the
    /// hip is placed at the mode's position with zero velocity.
    pub fn new(model: RobotModel, config: WorldConfig, initial: State) -> Result<Self, WorldError> {
        model.validate()?;
        config.validate()?;
        let multibody = Multibody::from_model(&model);
        let mut sites = [SiteSpec {
            site: Site::Hip,
            body: 1,
            local_m: [0.0; 2],
            radius_m: model.joint_radius_m,
        }; MAX_SITES];
        let mut site_count = 1;
        let leg_bodies: [(Leg, usize); 2] = match model.legs.shin {
            Some(_) => [(Leg::Left, 3), (Leg::Right, 5)],
            None => [(Leg::Left, 2), (Leg::Right, 3)],
        };
        let tip_m = model
            .legs
            .shin
            .map_or(model.legs.thigh.length_m, |s| s.length_m);
        for (leg, body) in leg_bodies {
            sites[site_count] = SiteSpec {
                site: Site::Foot(leg),
                body,
                local_m: [0.0, -tip_m],
                radius_m: model.foot_radius_m,
            };
            site_count += 1;
            if model.legs.shin.is_some() {
                // The knee is the shin's origin.
                sites[site_count] = SiteSpec {
                    site: Site::Knee(leg),
                    body,
                    local_m: [0.0, 0.0],
                    radius_m: model.joint_radius_m,
                };
                site_count += 1;
            }
        }
        let ground_mode = matches!(config.mode, Mode::Ground);
        let mut forces = [ContactForce::idle(Site::Hip); MAX_SITES];
        for (c, s) in forces.iter_mut().zip(&sites) {
            *c = ContactForce::idle(s.site);
        }
        let plant = Plant {
            multibody,
            ground: Ground::new(config.slope_rad),
            ground_mode,
            compass_gait: config.foot_clearance == FootClearance::CompassGait,
            contact: config.contact,
            gravity_m_s2: config.gravity_m_s2,
            sites,
            site_count,
            free: core::array::from_fn(|i| {
                let moves = i < model.dof() && (ground_mode || i >= 2);
                if moves { 1.0 } else { 0.0 }
            }),
            joint_damping: core::array::from_fn(|i| {
                if (2..model.dof()).contains(&i) {
                    config.joint_damping_nm_s_per_rad
                } else {
                    0.0
                }
            }),
        };
        let mut world = World {
            model,
            config,
            plant,
            q: DofVector::zeros(),
            qd: DofVector::zeros(),
            ticks: 0,
            book: ContactBook {
                forces,
                armed: [true; 2],
                fallen: false,
            },
            evaluations: [Evaluation::EMPTY; 2],
            current: 0,
            evaluated: false,
        };
        world.set_state(initial)?;
        Ok(world)
    }

    /// Replaces the state (keeping the time). Entries beyond the robot's dof are ignored; in stand
    /// mode the hip is put back at the mode's position at rest. Clears the fall flag and arms
    /// both feet.
    pub fn set_state(&mut self, state: State) -> Result<(), WorldError> {
        let names = self.model.coordinate_names();
        for (i, name) in names.iter().enumerate() {
            if !state.q[i].is_finite() {
                return Err(WorldError::NonFiniteState {
                    coordinate: (*name).to_string(),
                });
            }
            if !state.qd[i].is_finite() {
                return Err(WorldError::NonFiniteState {
                    coordinate: format!("{name}_dot"),
                });
            }
        }
        let mut q = state.q_vector();
        let mut qd = state.qd_vector();
        for i in self.model.dof()..MAX_DOF {
            q[i] = 0.0;
            qd[i] = 0.0;
        }
        if let Mode::Stand { hip_x_m, hip_z_m } = self.config.mode {
            q[0] = hip_x_m;
            q[1] = hip_z_m;
            qd[0] = 0.0;
            qd[1] = 0.0;
        }
        self.q = q;
        self.qd = qd;
        self.book.armed = [true; 2];
        self.book.fallen = false;
        for i in 0..self.plant.site_count {
            self.book.forces[i] = ContactForce::idle(self.plant.sites[i].site);
        }
        self.evaluated = false;
        Ok(())
    }

    /// Advances one control period with `torques_nm` (hip_l, knee_l, hip_r, knee_r; knees are
    /// ignored without knees) held. On divergence the state stays at its last finite value.
    pub fn step_tick(&mut self, torques_nm: &[f64; 4]) -> Result<(), WorldError> {
        let tau = self.tau_of(torques_nm)?;
        self.step_tick_tau(|_, _, _| Ok(tau))
    }

    /// Advances one control period with the torques `torques_nm(joint_angles_rad,
    /// joint_velocities_rad_s)` gives at the start of each substep (in [`Joint::ALL`] order;
    /// absent joints' entries are zero): a drive that runs its own servo faster than the
    /// control period (a MIT drive's PD at its rate, here the substep's).
    pub fn step_tick_with(
        &mut self,
        mut torques_nm: impl FnMut(&[f64; 4], &[f64; 4]) -> [f64; 4],
    ) -> Result<(), WorldError> {
        self.step_tick_tau(|world, q, qd| {
            let (mut angles, mut rates) = ([0.0; 4], [0.0; 4]);
            for joint in Joint::ALL {
                if let Some(i) = world.model.coordinate_index(joint) {
                    angles[joint.index()] = q[i];
                    rates[joint.index()] = qd[i];
                }
            }
            world.tau_of(&torques_nm(&angles, &rates))
        })
    }

    fn tau_of(&self, torques_nm: &[f64; 4]) -> Result<DofVector, WorldError> {
        let mut tau = DofVector::zeros();
        for joint in Joint::ALL {
            let t = torques_nm[joint.index()];
            if !t.is_finite() {
                return Err(WorldError::NonFiniteTorque { joint });
            }
            if let Some(i) = self.model.coordinate_index(joint) {
                tau[i] = t;
            }
        }
        Ok(tau)
    }

    fn step_tick_tau(
        &mut self,
        mut tau_of: impl FnMut(&World, &DofVector, &DofVector) -> Result<DofVector, WorldError>,
    ) -> Result<(), WorldError> {
        let (q0, qd0, book0) = (self.q, self.qd, self.book);
        let h = self.config.substep_s();
        for _ in 0..self.config.substeps {
            let tau = match tau_of(self, &self.q, &self.qd) {
                Ok(tau) => tau,
                Err(e) => {
                    self.q = q0;
                    self.qd = qd0;
                    self.book = book0;
                    self.evaluated = false;
                    return Err(e);
                }
            };
            let finite = self.substep(&tau, h)
                && self.q.iter().all(|v| v.is_finite())
                && self.qd.iter().all(|v| v.is_finite());
            if !finite {
                self.q = q0;
                self.qd = qd0;
                self.book = book0;
                self.evaluated = false;
                return Err(WorldError::Diverged {
                    time_s: self.time_s(),
                });
            }
        }
        self.ticks += 1;
        Ok(())
    }

    /// One kick–drift–kick step of `h` seconds; `false` if a system matrix was not positive
    /// definite.
    fn substep(&mut self, tau: &DofVector, h: f64) -> bool {
        let plant = &self.plant;
        if !self.evaluated {
            let e = &mut self.evaluations[self.current];
            if !plant.evaluate(&self.q, &self.qd, &self.qd, h, &mut self.book, e) {
                return false;
            }
            self.evaluated = true;
        }
        let next = 1 - self.current;
        // Half kick with the forces at the start, damping at the half-step velocity.
        let half = self.qd + plant.kick(&self.evaluations[self.current], tau, &self.qd, h);
        // Drift.
        self.q += half * h;
        // The Coriolis forces at the end want the velocity there: extrapolate it (second order).
        // The contact law, not smooth, takes the last velocity known.
        let predicted = half * 2.0 - self.qd;
        let e = &mut self.evaluations[next];
        if !plant.evaluate(&self.q, &predicted, &half, h, &mut self.book, e) {
            return false;
        }
        self.current = next;
        // Half kick with the forces at the end.
        let end = &self.evaluations[next];
        self.qd = half + plant.kick(end, tau, &half, h);
        // The contact forces applied at the end of the step, with the damping at the new velocity.
        for f in self.book.forces[..plant.site_count].iter_mut() {
            f.active = false;
            f.normal_n = 0.0;
            f.tangential_n = 0.0;
        }
        for c in &end.active[..end.active_count] {
            let f = &mut self.book.forces[c.site];
            f.active = true;
            f.normal_n =
                c.law.spring_n - c.law.normal_damping_n_s_per_m * dot(&c.normal_row, &self.qd);
            f.tangential_n = -c.law.tangential_damping_n_s_per_m * dot(&c.tangent_row, &self.qd);
        }
        true
    }
}
