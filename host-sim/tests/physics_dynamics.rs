//! The equations of motion against identities they must satisfy, at random configurations.
//!
//! - The composite-rigid-body mass matrix is symmetric positive definite and equals the
//!   independent sum `Σ m Jᵥᵀ Jᵥ + I J_ωᵀ J_ω` over the bodies' centres of mass.
//! - Newton–Euler inverse dynamics equals `M q̈ + b` (a second algorithm for `M`).
//! - The bias forces equal Lagrange's `Ṁ q̇ − ∂T/∂q + ∂V/∂q`, with the derivatives of `M` and `V`
//!   taken by central finite differences.

use footfall_sim::dynamics::{DofMatrix, DofVector, MAX_DOF, Multibody};
use footfall_sim::model::RobotModel;
use proptest::prelude::*;

const G: f64 = 9.81;

fn robots() -> [RobotModel; 2] {
    [RobotModel::three_link(), RobotModel::five_link()]
}

fn vector(values: &[f64], dof: usize) -> DofVector {
    let mut v = DofVector::zeros();
    for i in 0..dof {
        v[i] = values[i];
    }
    v
}

fn state() -> impl Strategy<Value = ([f64; MAX_DOF], [f64; MAX_DOF], [f64; MAX_DOF])> {
    // Hip anywhere within a few metres, joints anywhere, rates of a fast gait.
    let q = [
        -3.0..3.0,
        -1.0..2.0,
        -3.2..3.2,
        -3.2..3.2,
        -3.2..3.2,
        -3.2..3.2f64,
    ];
    let qd = [
        -2.0..2.0,
        -2.0..2.0,
        -8.0..8.0,
        -8.0..8.0,
        -8.0..8.0,
        -8.0..8.0f64,
    ];
    let qdd = [
        -20.0..20.0,
        -20.0..20.0,
        -50.0..50.0,
        -50.0..50.0,
        -50.0..50.0,
        -50.0..50.0f64,
    ];
    (q, qd, qdd)
}

/// `Σ m Jᵥᵀ Jᵥ + I J_ωᵀ J_ω`, from the point Jacobians of the bodies' centres of mass.
fn mass_matrix_from_jacobians(mb: &Multibody, q: &DofVector) -> DofMatrix {
    let kin = mb.kinematics(q);
    let mut m = DofMatrix::zeros();
    for (i, body) in mb.bodies().iter().enumerate() {
        let jv = mb.point_jacobian(&kin, i, kin.com_m[i]);
        let mut jw = DofVector::zeros();
        for j in 0..mb.dof() {
            let mut e = DofVector::zeros();
            e[j] = 1.0;
            jw[j] = mb.angular_velocity(&kin, i, &e);
        }
        m += jv.transpose() * jv * body.mass_kg + jw * jw.transpose() * body.inertia_kg_m2;
    }
    m
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn the_mass_matrix_is_symmetric_positive_definite((q, _, _) in state()) {
        for model in robots() {
            let mb = Multibody::from_model(&model);
            let n = mb.dof();
            let m = mb.mass_matrix(&mb.kinematics(&vector(&q, n)));
            let block = m.view((0, 0), (n, n)).into_owned();
            prop_assert!((block.clone() - block.transpose()).abs().max() < 1e-15);
            let eig = block.symmetric_eigenvalues();
            // The smallest eigenvalue is of the order of the shin's inertia about its knee.
            prop_assert!(eig.min() > 1e-5, "eigenvalues {eig}");
            // Entries beyond the robot's coordinates are zero.
            prop_assert!(m.abs().sum() - block.abs().sum() < 1e-15);
        }
    }

    #[test]
    fn the_mass_matrix_equals_the_sum_over_body_jacobians((q, _, _) in state()) {
        for model in robots() {
            let mb = Multibody::from_model(&model);
            let q = vector(&q, mb.dof());
            let crba = mb.mass_matrix(&mb.kinematics(&q));
            let reference = mass_matrix_from_jacobians(&mb, &q);
            prop_assert!((crba - reference).abs().max() < 1e-12, "{crba}{reference}");
        }
    }

    #[test]
    fn newton_euler_equals_mass_matrix_times_acceleration_plus_bias((q, qd, qdd) in state()) {
        for model in robots() {
            let mb = Multibody::from_model(&model);
            let n = mb.dof();
            let (q, qd, qdd) = (vector(&q, n), vector(&qd, n), vector(&qdd, n));
            let kin = mb.kinematics(&q);
            let rnea = mb.inverse_dynamics(&kin, &qd, &qdd, G);
            let crba = mb.mass_matrix(&kin) * qdd + mb.bias_forces(&kin, &qd, G);
            prop_assert!((rnea - crba).abs().max() < 1e-10, "{rnea}{crba}");
        }
    }

    #[test]
    fn the_bias_forces_are_those_of_the_lagrangian((q, qd, _) in state()) {
        for model in robots() {
            let mb = Multibody::from_model(&model);
            let n = mb.dof();
            let (q, qd) = (vector(&q, n), vector(&qd, n));
            let kin = mb.kinematics(&q);
            let bias = mb.bias_forces(&kin, &qd, G);
            // b = Ṁ q̇ − ½ ∂(q̇ᵀ M q̇)/∂q + ∂V/∂q, Ṁ = Σ_k ∂M/∂q_k q̇_k.
            let step = 1e-6;
            let mut m_dot = DofMatrix::zeros();
            let mut lagrange = DofVector::zeros();
            for k in 0..n {
                let mut plus = q;
                let mut minus = q;
                plus[k] += step;
                minus[k] -= step;
                let (kp, km) = (mb.kinematics(&plus), mb.kinematics(&minus));
                let dm = (mb.mass_matrix(&kp) - mb.mass_matrix(&km)) / (2.0 * step);
                let dv = (mb.potential_energy(&kp, G) - mb.potential_energy(&km, G)) / (2.0 * step);
                m_dot += dm * qd[k];
                lagrange[k] = -0.5 * qd.dot(&(dm * qd)) + dv;
            }
            let reference = m_dot * qd + lagrange;
            prop_assert!((bias - reference).abs().max() < 1e-6, "{bias}{reference}");
        }
    }

    #[test]
    fn kinetic_energy_from_the_bodies_equals_half_qd_m_qd((q, qd, _) in state()) {
        for model in robots() {
            let mb = Multibody::from_model(&model);
            let n = mb.dof();
            let (q, qd) = (vector(&q, n), vector(&qd, n));
            let kin = mb.kinematics(&q);
            let from_m = 0.5 * qd.dot(&(mb.mass_matrix(&kin) * qd));
            let from_bodies = mb.kinetic_energy(&kin, &qd);
            prop_assert!((from_m - from_bodies).abs() < 1e-12 * (1.0 + from_m));
        }
    }

    #[test]
    fn the_drawn_skeleton_is_where_the_dynamics_puts_the_joints((q, _, _) in state()) {
        for model in robots() {
            let mb = Multibody::from_model(&model);
            let n = mb.dof();
            let kin = mb.kinematics(&vector(&q, n));
            let skeleton = model.link_points(&q[..n]).unwrap();
            let tip = model.legs.shin.map_or(model.legs.thigh.length_m, |s| s.length_m);
            let feet = if n == 6 { [3, 5] } else { [2, 3] };
            for (leg, body) in feet.into_iter().enumerate() {
                let foot = mb.point_position(&kin, body, [0.0, -tip]);
                prop_assert!((foot[0] - skeleton.feet[leg].x_m).abs() < 1e-12);
                prop_assert!((foot[1] - skeleton.feet[leg].z_m).abs() < 1e-12);
                if let Some(knee) = skeleton.knees[leg] {
                    prop_assert!((kin.origin_m[body][0] - knee.x_m).abs() < 1e-12);
                    prop_assert!((kin.origin_m[body][1] - knee.z_m).abs() < 1e-12);
                }
            }
        }
    }
}
