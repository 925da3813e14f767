//! Equations of motion of a planar tree of rigid bodies in generalized coordinates.
//!
//! One algorithm for both robots: a [`Multibody`] is a list of bodies, each attached to its
//! parent (or the world) by one joint, a prismatic slide or a revolute hinge. The robots become
//! such trees in [`Multibody::from_model`]: world → x carriage (massless, prismatic x) → trunk
//! (prismatic z, the boom holds its pitch) → thigh (revolute hip) → shin (revolute knee), for
//! each leg. Body `i` is moved by coordinate `i`, so body and coordinate indices agree.
//!
//! The equations of motion are
//!
//! ```text
//! M(q) q̈ + b(q, q̇) = τ + Σ_c J_c(q)ᵀ f_c
//! ```
//!
//! with the mass matrix `M` from the composite-rigid-body algorithm, the bias forces `b`
//! (Coriolis, centrifugal, gravity) from the recursive Newton–Euler algorithm with gravity as
//! a fictitious upward acceleration of the base, and point Jacobians `J_c` for contact forces
//! (Featherstone, *Rigid Body Dynamics Algorithms*, 2008, ch. 5 and 6, in the planar form of
//! his Table 2.5).
//!
//! Spatial vectors are planar, `(ω, v_x, v_z)` for motion and `(n, f_x, f_z)` for force, all in
//! world axes and taken about one reference point per evaluation (the hip), chosen so that the
//! numbers stay small wherever the robot has walked to. Because all quantities share one frame,
//! no coordinate transforms between bodies are needed: the composite inertia of a subtree is the
//! plain sum of its bodies' inertias.
//!
//! Revolute coordinates are clockwise-positive as seen with x to the right and z up, so that a
//! positive angle swings the distal end backwards: exactly Table III's hip and knee convention.
//!
//! Everything is fixed-size ([`MAX_DOF`] = 6): a robot with fewer coordinates uses the leading
//! entries, the rest are zero. Nothing allocates.

use crate::model::RobotModel;
use nalgebra::{SMatrix, SVector, Vector3};

/// The largest number of generalized coordinates (the 5-link robot).
pub const MAX_DOF: usize = 6;
/// A vector of generalized coordinates, velocities or forces.
pub type DofVector = SVector<f64, MAX_DOF>;
/// A matrix over generalized coordinates (the mass matrix).
pub type DofMatrix = SMatrix<f64, MAX_DOF, MAX_DOF>;
/// The Jacobian of a point's world velocity `(v_x, v_z)` with respect to `q̇`.
pub type PointJacobian = SMatrix<f64, 2, MAX_DOF>;

/// How a body is attached to its parent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointKind {
    /// Slides along a unit `axis` fixed in the parent's frame; the coordinate is the travel, m.
    Prismatic {
        /// The sliding direction in the parent frame (unit length).
        axis: [f64; 2],
    },
    /// Turns about the out-of-plane axis through `offset_m` (parent frame); the coordinate is the
    /// clockwise angle, rad (a positive angle swings the distal end backwards, Table III).
    Revolute {
        /// The hinge position in the parent frame, m.
        offset_m: [f64; 2],
    },
}

/// One rigid body of the tree and the joint that carries it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodySpec {
    /// The parent body's index, smaller than this body's; `None` for a body attached to the world.
    pub parent: Option<usize>,
    /// The joint to the parent.
    pub joint: JointKind,
    /// Mass, kg (zero for a massless carriage).
    pub mass_kg: f64,
    /// Centre of mass in the body frame, m. A link's frame has its origin at the proximal joint
    /// and its y axis along the link pointing away from the distal end, so a link hanging straight
    /// down has its centre at `(0, -l/2)`.
    pub com_m: [f64; 2],
    /// Moment of inertia about the centre of mass, kg·m².
    pub inertia_kg_m2: f64,
}

impl BodySpec {
    const NONE: BodySpec = BodySpec {
        parent: None,
        joint: JointKind::Prismatic { axis: [1.0, 0.0] },
        mass_kg: 0.0,
        com_m: [0.0, 0.0],
        inertia_kg_m2: 0.0,
    };
}

/// A planar tree of rigid bodies, one joint per body.
#[derive(Debug, Clone, PartialEq)]
pub struct Multibody {
    bodies: [BodySpec; MAX_DOF],
    dof: usize,
    /// Per body, the coordinates that move it (its ancestors' and its own), ascending.
    support: [[usize; MAX_DOF]; MAX_DOF],
    support_len: [usize; MAX_DOF],
    /// Bodies `0..root_chain` form a chain of prismatic joints from the world (the boom's
    /// carriage): they translate without turning.
    root_chain: usize,
}

/// Where the bodies are at one configuration: the result of forward kinematics, shared by all
/// the dynamics functions evaluated at that configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    /// The point spatial quantities are taken about (world), m.
    pub reference_m: [f64; 2],
    /// Each body's orientation `(cos, sin)` of its counter-clockwise angle from the world axes.
    pub rotation: [[f64; 2]; MAX_DOF],
    /// Each body frame's origin (its joint) in the world, m.
    pub origin_m: [[f64; 2]; MAX_DOF],
    /// Each body's centre of mass in the world, m.
    pub com_m: [[f64; 2]; MAX_DOF],
    /// Each joint's motion subspace: the spatial velocity (about the reference point) of its body
    /// per unit rate of its coordinate.
    pub subspace: [Vector3<f64>; MAX_DOF],
}

impl Kinematics {
    /// Every body at the world origin, unrotated: a buffer for [`Multibody::kinematics_into`].
    pub const EMPTY: Kinematics = Kinematics {
        reference_m: [0.0; 2],
        rotation: [[1.0, 0.0]; MAX_DOF],
        origin_m: [[0.0; 2]; MAX_DOF],
        com_m: [[0.0; 2]; MAX_DOF],
        subspace: [Vector3::new(0.0, 0.0, 0.0); MAX_DOF],
    };
}

/// The errors of building a [`Multibody`] from a list of bodies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TreeError {
    /// More bodies than [`MAX_DOF`], or none.
    #[error("a tree needs 1 to {MAX_DOF} bodies, got {0}")]
    BodyCount(usize),
    /// A body's parent does not come before it.
    #[error("body {0}'s parent must be an earlier body")]
    ParentOrder(usize),
}

impl Multibody {
    /// A tree from bodies in topological order (each parent before its children).
    pub fn new(bodies: &[BodySpec]) -> Result<Self, TreeError> {
        if bodies.is_empty() || bodies.len() > MAX_DOF {
            return Err(TreeError::BodyCount(bodies.len()));
        }
        let mut all = [BodySpec::NONE; MAX_DOF];
        for (i, body) in bodies.iter().enumerate() {
            if body.parent.is_some_and(|p| p >= i) {
                return Err(TreeError::ParentOrder(i));
            }
            all[i] = *body;
        }
        Ok(Multibody::with_support(all, bodies.len()))
    }

    /// The robot as a tree: x carriage, trunk, then thigh (and shin) of the left leg, then of the
    /// right leg, matching the coordinate order of [`crate::model`].
    pub fn from_model(model: &RobotModel) -> Self {
        let carriage = BodySpec {
            parent: None,
            joint: JointKind::Prismatic { axis: [1.0, 0.0] },
            ..BodySpec::NONE
        };
        let trunk = BodySpec {
            parent: Some(0),
            joint: JointKind::Prismatic { axis: [0.0, 1.0] },
            mass_kg: model.trunk.mass_kg,
            com_m: [0.0, model.trunk.com_distance_m()],
            inertia_kg_m2: model.trunk.inertia_kg_m2,
        };
        let link = |parent: usize, offset_m: [f64; 2], link: &crate::model::Link| BodySpec {
            parent: Some(parent),
            joint: JointKind::Revolute { offset_m },
            mass_kg: link.mass_kg,
            com_m: [0.0, -link.com_distance_m()],
            inertia_kg_m2: link.inertia_kg_m2,
        };
        let thigh = &model.legs.thigh;
        let mut bodies = [BodySpec::NONE; MAX_DOF];
        bodies[0] = carriage;
        bodies[1] = trunk;
        let mut n = 2;
        for _leg in 0..2 {
            bodies[n] = link(1, [0.0, 0.0], thigh);
            n += 1;
            if let Some(shin) = &model.legs.shin {
                bodies[n] = link(n - 1, [0.0, -thigh.length_m], shin);
                n += 1;
            }
        }
        Multibody::with_support(bodies, n)
    }

    fn with_support(bodies: [BodySpec; MAX_DOF], dof: usize) -> Self {
        let mut support = [[0; MAX_DOF]; MAX_DOF];
        let mut support_len = [0; MAX_DOF];
        for i in 0..dof {
            let mut chain = [0; MAX_DOF];
            let mut len = 0;
            let mut j = Some(i);
            while let Some(jj) = j {
                chain[len] = jj;
                len += 1;
                j = bodies[jj].parent;
            }
            // Parents come before children, so the reversed chain is ascending.
            for k in 0..len {
                support[i][k] = chain[len - 1 - k];
            }
            support_len[i] = len;
        }
        let mut root_chain = 0;
        while root_chain < dof
            && matches!(bodies[root_chain].joint, JointKind::Prismatic { .. })
            && bodies[root_chain].parent == root_chain.checked_sub(1)
        {
            root_chain += 1;
        }
        Multibody {
            bodies,
            dof,
            support,
            support_len,
            root_chain,
        }
    }

    /// The coordinates that move body `body`: its ancestors' and its own, ascending. A point
    /// Jacobian of the body is zero outside them.
    pub fn support(&self, body: usize) -> &[usize] {
        &self.support[body][..self.support_len[body]]
    }

    /// Number of generalized coordinates (= bodies).
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// The bodies, in coordinate order.
    pub fn bodies(&self) -> &[BodySpec] {
        &self.bodies[..self.dof]
    }

    /// Forward kinematics at `q`, spatial quantities about `reference_m`.
    pub fn kinematics_about(&self, q: &DofVector, reference_m: [f64; 2]) -> Kinematics {
        let mut kin = Kinematics::EMPTY;
        self.kinematics_into(q, reference_m, &mut kin);
        kin
    }

    /// Forward kinematics at `q`, spatial quantities about the end of the root chain of
    /// prismatic joints (the hip on the robots), so the numbers stay small wherever the robot is.
    pub fn kinematics(&self, q: &DofVector) -> Kinematics {
        let mut kin = Kinematics::EMPTY;
        self.kinematics_into(q, self.reference_point(q), &mut kin);
        kin
    }

    /// The reference point [`Multibody::kinematics`] uses: where the root chain of prismatic
    /// joints (no rotation, no offsets) puts its last body.
    pub fn reference_point(&self, q: &DofVector) -> [f64; 2] {
        let mut origin = [0.0; 2];
        for i in 0..self.root_chain {
            if let JointKind::Prismatic { axis } = self.bodies[i].joint {
                origin[0] += q[i] * axis[0];
                origin[1] += q[i] * axis[1];
            }
        }
        origin
    }

    /// Forward kinematics into `kin`, without allocating or copying a result.
    pub fn kinematics_into(&self, q: &DofVector, reference_m: [f64; 2], kin: &mut Kinematics) {
        kin.reference_m = reference_m;
        let mut angle = [0.0; MAX_DOF];
        for i in 0..self.dof {
            let body = &self.bodies[i];
            let (parent_angle, parent_rot, parent_origin) = match body.parent {
                Some(p) => (angle[p], kin.rotation[p], kin.origin_m[p]),
                None => (0.0, [1.0, 0.0], [0.0, 0.0]),
            };
            let rotate = |v: [f64; 2]| {
                [
                    parent_rot[0] * v[0] - parent_rot[1] * v[1],
                    parent_rot[1] * v[0] + parent_rot[0] * v[1],
                ]
            };
            let (c, s) = match body.joint {
                JointKind::Prismatic { axis } => {
                    let d = rotate(axis);
                    angle[i] = parent_angle;
                    kin.rotation[i] = parent_rot;
                    kin.origin_m[i] = [
                        parent_origin[0] + q[i] * d[0],
                        parent_origin[1] + q[i] * d[1],
                    ];
                    kin.subspace[i] = Vector3::new(0.0, d[0], d[1]);
                    (parent_rot[0], parent_rot[1])
                }
                JointKind::Revolute { offset_m } => {
                    let o = rotate(offset_m);
                    let origin = [parent_origin[0] + o[0], parent_origin[1] + o[1]];
                    // Clockwise-positive coordinate: the body turns by −q relative to its parent.
                    angle[i] = parent_angle - q[i];
                    let (s, c) = sin_cos(angle[i]);
                    kin.rotation[i] = [c, s];
                    kin.origin_m[i] = origin;
                    let r = [origin[0] - reference_m[0], origin[1] - reference_m[1]];
                    // ω = −1 about `origin`: the reference point moves at ω × (ref − origin).
                    kin.subspace[i] = Vector3::new(-1.0, -r[1], r[0]);
                    (c, s)
                }
            };
            let [cx, cy] = body.com_m;
            kin.com_m[i] = [
                kin.origin_m[i][0] + c * cx - s * cy,
                kin.origin_m[i][1] + s * cx + c * cy,
            ];
        }
    }

    /// Body `i`'s spatial inertia about the reference point, world axes.
    fn spatial_inertia(&self, kin: &Kinematics, i: usize) -> PlanarInertia {
        let body = &self.bodies[i];
        let m = body.mass_kg;
        let cx = kin.com_m[i][0] - kin.reference_m[0];
        let cy = kin.com_m[i][1] - kin.reference_m[1];
        PlanarInertia {
            mass_kg: m,
            first_moment_kg_m: [m * cx, m * cy],
            inertia_kg_m2: body.inertia_kg_m2 + m * (cx * cx + cy * cy),
        }
    }

    /// The joint-space mass matrix `M(q)` by the composite-rigid-body algorithm; entries beyond
    /// [`Multibody::dof`] are zero.
    pub fn mass_matrix(&self, kin: &Kinematics) -> DofMatrix {
        let inertia = self.spatial_inertias(kin);
        self.composite_rigid_body(kin, &inertia)
    }

    /// Inverse dynamics by the recursive Newton–Euler algorithm: the generalized forces that give
    /// accelerations `qdd` at `(q, qd)` under gravity `gravity_m_s2` (pointing down, −z).
    pub fn inverse_dynamics(
        &self,
        kin: &Kinematics,
        qd: &DofVector,
        qdd: &DofVector,
        gravity_m_s2: f64,
    ) -> DofVector {
        let inertia = self.spatial_inertias(kin);
        self.newton_euler(kin, &inertia, qd, Some(qdd), gravity_m_s2)
    }

    /// `M(q)` and `b(q, q̇)` together, sharing the bodies' spatial inertias: what the integrator
    /// needs at each configuration.
    pub fn mass_matrix_and_bias(
        &self,
        kin: &Kinematics,
        qd: &DofVector,
        gravity_m_s2: f64,
    ) -> (DofMatrix, DofVector) {
        let mut mass = DofMatrix::zeros();
        let mut bias = DofVector::zeros();
        self.mass_matrix_and_bias_into(kin, qd, gravity_m_s2, &mut mass, &mut bias);
        (mass, bias)
    }

    /// [`Multibody::mass_matrix_and_bias`] into caller-owned buffers.
    pub fn mass_matrix_and_bias_into(
        &self,
        kin: &Kinematics,
        qd: &DofVector,
        gravity_m_s2: f64,
        mass: &mut DofMatrix,
        bias: &mut DofVector,
    ) {
        let inertia = self.spatial_inertias(kin);
        *mass = self.composite_rigid_body(kin, &inertia);
        *bias = self.newton_euler(kin, &inertia, qd, None, gravity_m_s2);
    }

    fn spatial_inertias(&self, kin: &Kinematics) -> [PlanarInertia; MAX_DOF] {
        let mut inertia = [PlanarInertia::ZERO; MAX_DOF];
        for (i, c) in inertia.iter_mut().enumerate().take(self.dof) {
            *c = self.spatial_inertia(kin, i);
        }
        inertia
    }

    fn composite_rigid_body(
        &self,
        kin: &Kinematics,
        inertia: &[PlanarInertia; MAX_DOF],
    ) -> DofMatrix {
        // All inertias are about one point in world axes, so a subtree's is the plain sum.
        let mut composite = *inertia;
        let mut h = DofMatrix::zeros();
        for i in (0..self.dof).rev() {
            let ci = composite[i];
            if let Some(p) = self.bodies[i].parent {
                composite[p].add(&ci);
            }
            // The force that accelerates body i's subtree by joint i, seen by each ancestor joint.
            let f = ci.apply(&kin.subspace[i]);
            for &j in self.support(i) {
                let hij = kin.subspace[j].dot(&f);
                h[(i, j)] = hij;
                h[(j, i)] = hij;
            }
        }
        h
    }

    fn newton_euler(
        &self,
        kin: &Kinematics,
        inertia: &[PlanarInertia; MAX_DOF],
        qd: &DofVector,
        qdd: Option<&DofVector>,
        gravity_m_s2: f64,
    ) -> DofVector {
        let mut v = [Vector3::zeros(); MAX_DOF];
        let mut a = [Vector3::zeros(); MAX_DOF];
        let mut f = [Vector3::zeros(); MAX_DOF];
        // Gravity as an upward acceleration of the world (Featherstone §5.3).
        let a_world = Vector3::new(0.0, 0.0, gravity_m_s2);
        for i in 0..self.dof {
            let s = kin.subspace[i];
            let (vp, ap) = match self.bodies[i].parent {
                Some(p) => (v[p], a[p]),
                None => (Vector3::zeros(), a_world),
            };
            let vj = s * qd[i];
            v[i] = vp + vj;
            a[i] = ap + cross_motion(&v[i], &vj);
            if let Some(qdd) = qdd {
                a[i] += s * qdd[i];
            }
            let momentum = inertia[i].apply(&v[i]);
            f[i] = inertia[i].apply(&a[i]) + cross_force(&v[i], &momentum);
        }
        let mut tau = DofVector::zeros();
        for i in (0..self.dof).rev() {
            tau[i] = kin.subspace[i].dot(&f[i]);
            if let Some(p) = self.bodies[i].parent {
                let fi = f[i];
                f[p] += fi;
            }
        }
        tau
    }

    /// The bias forces `b(q, q̇)`: Coriolis, centrifugal and gravity (inverse dynamics at q̈ = 0).
    pub fn bias_forces(&self, kin: &Kinematics, qd: &DofVector, gravity_m_s2: f64) -> DofVector {
        self.inverse_dynamics(kin, qd, &DofVector::zeros(), gravity_m_s2)
    }

    /// Kinetic energy, J, summed over the bodies from their centre-of-mass and angular velocities
    /// (not from `M`).
    pub fn kinetic_energy(&self, kin: &Kinematics, qd: &DofVector) -> f64 {
        let mut energy = 0.0;
        for (i, body) in self.bodies().iter().enumerate() {
            let v = self.point_jacobian(kin, i, kin.com_m[i]) * qd;
            let w = self.angular_velocity(kin, i, qd);
            energy += 0.5 * (body.mass_kg * v.norm_squared() + body.inertia_kg_m2 * w * w);
        }
        energy
    }

    /// Gravitational potential energy, J, zero at world height z = 0.
    pub fn potential_energy(&self, kin: &Kinematics, gravity_m_s2: f64) -> f64 {
        (0..self.dof)
            .map(|i| self.bodies[i].mass_kg * gravity_m_s2 * kin.com_m[i][1])
            .sum()
    }

    /// Linear momentum `(p_x, p_z)`, kg·m/s, summed over the bodies' centre-of-mass velocities.
    pub fn linear_momentum(&self, kin: &Kinematics, qd: &DofVector) -> [f64; 2] {
        let mut p = [0.0; 2];
        for i in 0..self.dof {
            let v = self.point_jacobian(kin, i, kin.com_m[i]) * qd;
            p[0] += self.bodies[i].mass_kg * v[0];
            p[1] += self.bodies[i].mass_kg * v[1];
        }
        p
    }

    /// The world position of a point given in body `body`'s frame, m.
    pub fn point_position(&self, kin: &Kinematics, body: usize, local_m: [f64; 2]) -> [f64; 2] {
        let [c, s] = kin.rotation[body];
        let o = kin.origin_m[body];
        [
            o[0] + c * local_m[0] - s * local_m[1],
            o[1] + s * local_m[0] + c * local_m[1],
        ]
    }

    /// The Jacobian of the world velocity of the point of body `body` that is at `world_m` now.
    pub fn point_jacobian(
        &self,
        kin: &Kinematics,
        body: usize,
        world_m: [f64; 2],
    ) -> PointJacobian {
        let mut jac = PointJacobian::zeros();
        let rx = world_m[0] - kin.reference_m[0];
        let ry = world_m[1] - kin.reference_m[1];
        let mut j = Some(body);
        while let Some(jj) = j {
            let s = kin.subspace[jj];
            // Velocity of the point from the spatial velocity about the reference: v + ω × r.
            jac[(0, jj)] = s[1] - s[0] * ry;
            jac[(1, jj)] = s[2] + s[0] * rx;
            j = self.bodies[jj].parent;
        }
        jac
    }

    /// The angular velocity of body `body`, rad/s, counter-clockwise.
    pub fn angular_velocity(&self, kin: &Kinematics, body: usize, qd: &DofVector) -> f64 {
        let mut w = 0.0;
        let mut j = Some(body);
        while let Some(jj) = j {
            w += kin.subspace[jj][0] * qd[jj];
            j = self.bodies[jj].parent;
        }
        w
    }
}

/// `(sin x, cos x)` from the `libm` crate (the musl/fdlibm algorithms in plain Rust), not the C
/// library: the step is then the same sequence of IEEE operations on every machine (glibc picks
/// an FMA variant where the CPU has one), so a trajectory is bit-identical across hosts.
pub fn sin_cos(x: f64) -> (f64, f64) {
    libm::sincos(x)
}

/// A planar spatial inertia about the reference point: mass, first moment `m c` and moment of
/// inertia about the point. Sums of such inertias (a subtree's) have the same form, so the
/// composite-rigid-body algorithm adds four numbers per body instead of a 3×3 matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PlanarInertia {
    mass_kg: f64,
    first_moment_kg_m: [f64; 2],
    inertia_kg_m2: f64,
}

impl PlanarInertia {
    const ZERO: PlanarInertia = PlanarInertia {
        mass_kg: 0.0,
        first_moment_kg_m: [0.0; 2],
        inertia_kg_m2: 0.0,
    };

    fn add(&mut self, other: &PlanarInertia) {
        self.mass_kg += other.mass_kg;
        self.first_moment_kg_m[0] += other.first_moment_kg_m[0];
        self.first_moment_kg_m[1] += other.first_moment_kg_m[1];
        self.inertia_kg_m2 += other.inertia_kg_m2;
    }

    /// The spatial force (momentum) `I v` for a motion `v = (ω, v_x, v_z)`: the matrix
    /// `[[I, −h_z, h_x], [−h_z, m, 0], [h_x, 0, m]]` with `h = m c`.
    fn apply(&self, v: &Vector3<f64>) -> Vector3<f64> {
        let [hx, hy] = self.first_moment_kg_m;
        let m = self.mass_kg;
        Vector3::new(
            self.inertia_kg_m2 * v[0] - hy * v[1] + hx * v[2],
            m * v[1] - hy * v[0],
            m * v[2] + hx * v[0],
        )
    }
}

/// Planar spatial cross product for motion vectors, `v ×ₘ m` (Featherstone Table 2.5).
fn cross_motion(v: &Vector3<f64>, m: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(0.0, v[2] * m[0] - v[0] * m[2], v[0] * m[1] - v[1] * m[0])
}

/// Planar spatial cross product for force vectors, `v ×_f f = −(v ×ₘ)ᵀ f`.
fn cross_force(v: &Vector3<f64>, f: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v[1] * f[2] - v[2] * f[1], -v[0] * f[2], v[0] * f[1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tree_with_a_parent_after_its_child_is_refused() {
        let b = BodySpec {
            parent: Some(1),
            ..BodySpec::NONE
        };
        assert_eq!(Multibody::new(&[b, b]), Err(TreeError::ParentOrder(0)));
        assert_eq!(Multibody::new(&[]), Err(TreeError::BodyCount(0)));
    }

    #[test]
    fn a_hanging_leg_has_the_mass_of_the_robot_on_the_carriage() {
        let model = RobotModel::five_link();
        let mb = Multibody::from_model(&model);
        let kin = mb.kinematics(&DofVector::zeros());
        let m = mb.mass_matrix(&kin);
        assert!((m[(0, 0)] - model.total_mass_kg()).abs() < 1e-12);
        assert!((m[(1, 1)] - model.total_mass_kg()).abs() < 1e-12);
        // Thigh about the hip, shin carried at the knee: I + m l_c² + shin(I + m (l + l_c)²).
        let thigh = model.legs.thigh;
        let shin = model.legs.shin.unwrap();
        let expected = thigh.inertia_kg_m2
            + thigh.mass_kg * 0.1f64.powi(2)
            + shin.inertia_kg_m2
            + shin.mass_kg * 0.3f64.powi(2);
        assert!((m[(2, 2)] - expected).abs() < 1e-12);
    }
}
