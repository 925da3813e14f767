//! An independent check through the command line: the stand-mode, zero-torque scenario's trace
//! conserves the legs' energy, computed here from Table II and the trace alone.
//!
//! The tolerance is the physics tests' (tests/physics_stand.rs): relative drift < 1e-3 and
//! largest excursion < 2e-3 of the swing energy over 10 s at the default step.

use std::path::PathBuf;

use assert_cmd::Command;
use footfall_sim::trace::Trace;

const G_M_S2: f64 = 9.81;
// Table II, the 5-link robot's leg.
const THIGH_KG: f64 = 0.64;
const THIGH_M: f64 = 0.2;
const THIGH_KG_M2: f64 = 6.9e-4;
const SHIN_KG: f64 = 0.15;
const SHIN_M: f64 = 0.2;
const SHIN_KG_M2: f64 = 1.4e-4;

/// Energy of one leg hanging from a fixed hip (a double pendulum with centres of mass at
/// mid-length), J, with potential energy zero at the hip: `hip`, `knee` in rad (Table III:
/// angles from the downward vertical, knee relative to the thigh), rates in rad/s.
fn leg_energy_j(hip: f64, knee: f64, hip_dot: f64, knee_dot: f64) -> f64 {
    let (a1, w1) = (hip, hip_dot);
    let (a2, w2) = (hip + knee, hip_dot + knee_dot);
    // Point at distance l along a link at angle a: (−l sin a, −l cos a).
    let thigh_com_v = [
        -0.5 * THIGH_M * a1.cos() * w1,
        0.5 * THIGH_M * a1.sin() * w1,
    ];
    let knee_v = [-THIGH_M * a1.cos() * w1, THIGH_M * a1.sin() * w1];
    let shin_com_v = [
        knee_v[0] - 0.5 * SHIN_M * a2.cos() * w2,
        knee_v[1] + 0.5 * SHIN_M * a2.sin() * w2,
    ];
    let sq = |v: [f64; 2]| v[0] * v[0] + v[1] * v[1];
    let kinetic = 0.5 * THIGH_KG * sq(thigh_com_v)
        + 0.5 * THIGH_KG_M2 * w1 * w1
        + 0.5 * SHIN_KG * sq(shin_com_v)
        + 0.5 * SHIN_KG_M2 * w2 * w2;
    let thigh_com_z = -0.5 * THIGH_M * a1.cos();
    let shin_com_z = -THIGH_M * a1.cos() - 0.5 * SHIN_M * a2.cos();
    let potential = G_M_S2 * (THIGH_KG * thigh_com_z + SHIN_KG * shin_com_z);
    kinetic + potential
}

#[test]
fn the_stand_swing_trace_conserves_energy() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("swing.csv");
    let scenario = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios/stand-swing.toml");
    Command::cargo_bin("footfall-sim")
        .unwrap()
        .arg("simulate")
        .arg(&scenario)
        .arg("--out")
        .arg(&csv)
        .assert()
        .success();
    let trace = Trace::read_path(&csv).unwrap();
    assert_eq!(trace.rows.len(), 10_000, "10 s at 1 ms");
    let energy = |q: &[f64], qd: &[f64]| {
        leg_energy_j(q[2], q[3], qd[2], qd[3]) + leg_energy_j(q[4], q[5], qd[4], qd[5])
    };
    let rest_j = 2.0 * leg_energy_j(0.0, 0.0, 0.0, 0.0);
    let first = &trace.rows[0];
    let e0 = energy(&first.q, &first.qd);
    let swing_j = e0 - rest_j;
    assert!(swing_j > 0.05, "the scenario swings: {swing_j} J");
    let mut worst = 0.0f64;
    for row in &trace.rows {
        // Zero torque and a hip held still: nothing does work on the legs.
        assert!(row.torque_nm.iter().all(|&t| t == 0.0));
        assert_eq!(
            (row.q[0], row.q[1], row.qd[0], row.qd[1]),
            (0.0, 0.6, 0.0, 0.0)
        );
        worst = worst.max((energy(&row.q, &row.qd) - e0).abs());
    }
    let last = trace.rows.last().unwrap();
    let drift = (energy(&last.q, &last.qd) - e0).abs() / swing_j;
    let excursion = worst / swing_j;
    eprintln!(
        "swing energy {swing_j:.4} J; relative drift over 10 s {drift:.2e}, excursion {excursion:.2e}"
    );
    assert!(drift < 1e-3, "drift {drift:e}");
    assert!(excursion < 2e-3, "excursion {excursion:e}");
}
