//! The ground contact against the physics it models: static penetration from the stiffness,
//! Coulomb's sliding threshold atan(μ) and the sliding deceleration, and falls seen at the knees
//! and the hip.
//!
//! Measured figures are printed; `cargo test -p footfall-sim --release --test physics_contact --
//! --nocapture` shows them.

use footfall_hal::types::Leg;
use footfall_sim::contact::ContactParams;
use footfall_sim::model::RobotModel;
use footfall_sim::world::{FootClearance, Site, State, World, WorldConfig};

/// Joint PD holding a posture: stiff enough that only the contact moves the robot.
fn hold(world: &mut World, target: &[f64; 4], ticks: usize) {
    // Hips 500 N·m/rad, 5 N·m·s/rad: the legs, cantilevered from the boom-held trunk, bend
    // < 0.02 rad under the downhill pull W sin α on a 30° slope. Knees 200 and 1: the light shin
    // (1.6e-3 kg·m² about the knee) keeps b T / I = 0.6 under the 1 ms torque hold.
    let model = world.model().clone();
    for _ in 0..ticks {
        let s = world.state();
        let mut tau = [0.0; 4];
        for joint in footfall_hal::types::Joint::ALL {
            if let Some(i) = model.coordinate_index(joint) {
                let (k, b) = if joint.is_knee() {
                    (50.0, 0.5)
                } else {
                    (500.0, 5.0)
                };
                let j = joint.index();
                tau[j] = k * (target[j] - s.q[i]) - b * s.qd[i];
            }
        }
        world.step_tick(&tau).unwrap();
    }
}

fn weight_n(model: &RobotModel, config: &WorldConfig) -> f64 {
    model.total_mass_kg() * config.gravity_m_s2
}

#[test]
fn the_robot_settles_at_the_penetration_the_stiffness_predicts() {
    let config = WorldConfig::default();
    for model in [RobotModel::five_link(), RobotModel::three_link()] {
        // Two feet: legs straight down side by side; one foot: the left shin folded back (5-link)
        // or the left leg swung forward (3-link, the foot then 1.5 cm above the ground).
        let five = model.legs.shin.is_some();
        let one_foot = if five {
            [0.0, 1.5, 0.0, 0.0]
        } else {
            [-0.3, 0.0, 0.0, 0.0]
        };
        for (target, feet) in [([0.0; 4], 2usize), (one_foot, 1)] {
            let mut world =
                World::new(model.clone(), config, State::standing(&model, 0.0)).unwrap();
            hold(&mut world, &target, 1500);
            let predicted_m = config
                .contact
                .static_penetration_m(weight_n(&model, &config), feet);
            let forces = world.contact_forces();
            let touching: Vec<_> = forces.iter().filter(|f| f.active).collect();
            assert_eq!(touching.len(), feet, "{}: feet on the ground", model.name);
            let support_n: f64 = touching.iter().map(|f| f.normal_n).sum();
            for f in &touching {
                let error = (f.penetration_m - predicted_m) / predicted_m;
                eprintln!(
                    "{} on {feet} foot/feet: penetration {:.5} mm, predicted W/(k n) {:.5} mm, error {error:+.2e}",
                    model.name,
                    f.penetration_m * 1e3,
                    predicted_m * 1e3
                );
                assert!(error.abs() < 1e-3, "penetration error {error:e}");
            }
            let w = weight_n(&model, &config);
            assert!(
                (support_n - w).abs() < 1e-3 * w,
                "the feet carry {support_n} N of {w} N"
            );
            // The hip sits a leg length and a foot radius above the ground, less the penetration
            // (the one-foot posture keeps the stance leg straight and vertical too).
            let expected_hip_m = model.leg_length_m() + model.foot_radius_m - predicted_m;
            let hip_error = world.hip_height_above_ground_m() - expected_hip_m;
            assert!(hip_error.abs() < 2e-5, "hip height off by {hip_error} m");
            assert!(!world.fallen());
        }
    }
}

/// Hip displacement along the downhill tangent over `[2 s, 3 s]` and the mean acceleration,
/// with the posture held (the legs relax onto their load in the first 2 s).
fn slide_on(slope_rad: f64, contact: ContactParams) -> (f64, f64) {
    let model = RobotModel::five_link();
    let config = WorldConfig {
        slope_rad,
        contact,
        ..WorldConfig::default()
    };
    // Both legs along the ground normal: each foot carries the same share, so each sees the
    // same force ratio tan(α), as a block would.
    let initial = State::double_support(&model, slope_rad, 0.0, 0.0);
    let mut world = World::new(model, config, initial).unwrap();
    let posture = [slope_rad, 0.0, slope_rad, 0.0];
    let along = |w: &World| {
        let s = w.state();
        let t = w.ground().tangent();
        (
            t[0] * s.q[0] + t[1] * s.q[1],
            t[0] * s.qd[0] + t[1] * s.qd[1],
        )
    };
    hold(&mut world, &posture, 2000);
    let (x1, v1) = along(&world);
    hold(&mut world, &posture, 1000);
    let (x2, v2) = along(&world);
    assert!(!world.fallen());
    (x2 - x1, v2 - v1)
}

#[test]
fn feet_stick_below_the_friction_angle_and_slide_above_it() {
    let contact = ContactParams {
        friction_coefficient: 0.5,
        ..ContactParams::default()
    };
    let mu = contact.friction_coefficient;
    let threshold_rad = mu.atan();
    let g = WorldConfig::default().gravity_m_s2;
    // Stuck: the regularised friction lets the feet creep at exactly v_s tan(α) / μ < v_s.
    let gentle = threshold_rad - 3f64.to_radians();
    let (creep_m, _) = slide_on(gentle, contact);
    let creep_law_m = contact.stiction_velocity_m_s * gentle.tan() / mu;
    let creep_error = (creep_m - creep_law_m) / creep_law_m;
    eprintln!(
        "slope {:.2}° (< atan μ = {:.2}°): crept {:.4} mm in 1 s, regularised law v_s tan α / μ {:.4} mm, error {creep_error:+.2e}",
        gentle.to_degrees(),
        threshold_rad.to_degrees(),
        creep_m * 1e3,
        creep_law_m * 1e3
    );
    assert!(creep_error.abs() < 1e-2, "crept {creep_m} m");
    // Sliding: a rigid block on an incline, a = g (sin α − μ cos α).
    let steep = threshold_rad + 5f64.to_radians();
    let (slid_m, accel_m_s2) = slide_on(steep, contact);
    let expected = g * (steep.sin() - mu * steep.cos());
    let error = (accel_m_s2 - expected) / expected;
    eprintln!(
        "slope {:.2}° (> atan μ): slid {:.3} m in 1 s at {accel_m_s2:.4} m/s², Coulomb block {expected:.4} m/s², error {error:+.2e}",
        steep.to_degrees(),
        slid_m
    );
    assert!(error.abs() < 5e-3, "sliding acceleration error {error:e}");
}

#[test]
fn the_slide_threshold_is_the_friction_angle() {
    let contact = ContactParams {
        friction_coefficient: 0.5,
        ..ContactParams::default()
    };
    // Bisect the slope between a surely stuck and a surely sliding one. Sliding = accelerating
    // downhill: just below the threshold a foot that slipped while the legs took the load
    // decelerates only slowly, g cos α (μ − tan α), and a creeping one moves at constant speed.
    let slides = |slope: f64| slide_on(slope, contact).1 > 5e-3;
    let (mut lo, mut hi) = (20f64.to_radians(), 35f64.to_radians());
    assert!(!slides(lo) && slides(hi));
    while hi - lo > 0.02f64.to_radians() {
        let mid = 0.5 * (lo + hi);
        if slides(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let found = 0.5 * (lo + hi);
    let expected = contact.friction_coefficient.atan();
    eprintln!(
        "slide threshold {:.3}°, atan(μ) = {:.3}°",
        found.to_degrees(),
        expected.to_degrees()
    );
    assert!((found - expected).abs() < 0.2f64.to_radians());
}

#[test]
fn a_collapsing_robot_is_seen_to_fall() {
    // Torque off from a standing start with bent knees: the 5-link robot folds onto its knees.
    let model = RobotModel::five_link();
    let mut s = State::standing(&model, 0.0);
    s.q[3] = 0.4;
    s.q[5] = 0.4;
    let mut world = World::new(model, WorldConfig::default(), s).unwrap();
    let mut knee_or_hip = false;
    for _ in 0..3000 {
        world.step_tick(&[0.0; 4]).unwrap();
        knee_or_hip |= world
            .site_forces()
            .iter()
            .any(|f| f.active && matches!(f.site, Site::Knee(_) | Site::Hip));
    }
    assert!(world.fallen() && knee_or_hip);
    // Lying on the ground, it rests on it rather than sinking through.
    let lowest = world
        .site_forces()
        .iter()
        .map(|f| f.penetration_m)
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(lowest < 5e-3, "penetration {lowest} m");
}

#[test]
fn a_straight_swing_leg_passes_through_the_ground_with_compass_gait_clearance() {
    // The 3-link robot rolling over its right foot kicks its left leg forward (−1 N·m for 60 ms):
    // the straight leg, hanging as low as the stance leg, digs up to 7 mm into the ground before
    // it is ahead, unless the clearance rule lets it pass.
    let model = RobotModel::three_link();
    for (clearance, scuffs) in [
        (FootClearance::Off, true),
        (FootClearance::CompassGait, false),
    ] {
        let config = WorldConfig {
            foot_clearance: clearance,
            ..WorldConfig::default()
        };
        let s = State::double_support(&model, 0.0, 0.4, 0.3);
        let mut world = World::new(model.clone(), config, s).unwrap();
        let (mut lifted, mut scuffed, mut rearmed_ahead) = (false, false, false);
        for tick in 0..400 {
            let kick_nm = if tick < 60 { -1.0 } else { 0.0 };
            world.step_tick(&[kick_nm, 0.0, 0.0, 0.0]).unwrap();
            let left = world.contact_forces()[0];
            let feet = world.skeleton().feet;
            let behind = feet[0].x_m < feet[1].x_m;
            lifted |= left.penetration_m < 0.0;
            scuffed |= lifted && left.active && behind;
            rearmed_ahead |= !behind && left.penetration_m < 0.0 && world.foot_can_touch(Leg::Left);
            // The stance foot always supports.
            assert!(world.foot_in_contact(Leg::Right), "{clearance:?}");
        }
        assert!(lifted, "{clearance:?}: the left foot left the ground");
        assert_eq!(scuffed, scuffs, "{clearance:?}: scuffed");
        if clearance == FootClearance::CompassGait {
            assert!(rearmed_ahead, "ahead and clear, the foot may land again");
        }
    }
}

#[test]
fn with_compass_gait_clearance_a_trailing_foot_still_on_the_ground_swings() {
    // Both feet down, 0.3 rad apart (a trailing foot must swing, not be dragged). The foot behind is the
    // swing foot from the first step, though it never lifted clear; the foot ahead supports.
    let model = RobotModel::three_link();
    let config = WorldConfig {
        foot_clearance: FootClearance::CompassGait,
        ..WorldConfig::default()
    };
    let s = State::double_support(&model, 0.0, 0.3, 0.0);
    let mut world = World::new(model.clone(), config, s).unwrap();
    world.step_tick(&[0.0; 4]).unwrap();
    let feet = world.skeleton().feet;
    let (behind, ahead) = if feet[0].x_m < feet[1].x_m {
        (Leg::Left, Leg::Right)
    } else {
        (Leg::Right, Leg::Left)
    };
    assert!(
        world.contact_forces()[behind.index()].penetration_m > 0.0,
        "still on the ground"
    );
    assert!(!world.foot_can_touch(behind), "the trailing foot swings");
    assert!(world.foot_can_touch(ahead) && world.foot_in_contact(ahead));
    // Without the rule both feet stand.
    let mut off = World::new(model, WorldConfig::default(), s).unwrap();
    off.step_tick(&[0.0; 4]).unwrap();
    assert!(off.foot_in_contact(Leg::Left) && off.foot_in_contact(Leg::Right));
}

#[test]
fn with_compass_gait_clearance_feet_side_by_side_both_stand() {
    // Legs vertical, both feet touching at t = 0: neither is behind, so neither swings.
    let model = RobotModel::three_link();
    let config = WorldConfig {
        foot_clearance: FootClearance::CompassGait,
        ..WorldConfig::default()
    };
    let s = State::double_support(&model, 0.0, 0.0, 0.0);
    let mut world = World::new(model, config, s).unwrap();
    world.step_tick(&[0.0; 4]).unwrap();
    for leg in Leg::BOTH {
        assert!(
            world.foot_can_touch(leg) && world.foot_in_contact(leg),
            "{leg:?}"
        );
    }
}

#[test]
fn the_contact_spring_is_inside_the_explicit_stability_limit_at_the_default_step() {
    // The spring force is explicit: stable while h √(k / m_eff) < 2, with m_eff the effective
    // mass of the robot along the ground normal at the contact point. Scan configurations of
    // the free robot for the lightest foot and knee.
    use footfall_sim::dynamics::{DofVector, Multibody};
    let config = WorldConfig::default();
    let h = config.substep_s();
    let k = config.contact.stiffness_n_per_m;
    let model = RobotModel::five_link();
    let mb = Multibody::from_model(&model);
    let mut lightest_kg = f64::INFINITY;
    let steps = 24;
    for a in 0..steps {
        for b in 0..steps {
            let hip = -1.6 + 3.2 * f64::from(a) / f64::from(steps - 1);
            let knee = -0.5 + 3.0 * f64::from(b) / f64::from(steps - 1);
            let mut q = DofVector::zeros();
            q[1] = 0.4;
            q[2] = hip;
            q[3] = knee;
            let kin = mb.kinematics(&q);
            let m = mb.mass_matrix(&kin);
            let inverse = m.try_inverse().unwrap();
            for (body, local) in [(3, [0.0, -0.2]), (3, [0.0, 0.0])] {
                let p = mb.point_position(&kin, body, local);
                let j = mb.point_jacobian(&kin, body, p);
                // Ground normal straight up (flat ground): the z row.
                let jn = j.row(1).into_owned();
                let inverse_mass = (jn * inverse * jn.transpose())[0];
                lightest_kg = lightest_kg.min(1.0 / inverse_mass);
            }
        }
    }
    let omega_h = h * (k / lightest_kg).sqrt();
    eprintln!(
        "lightest effective mass at a foot or knee {lightest_kg:.4} kg: ω h = {omega_h:.2} at h = {h} s (stable below 2)"
    );
    assert!(omega_h < 1.5, "ω h = {omega_h}");
}
