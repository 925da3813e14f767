//! Tests of the bus description.

use super::*;

fn odrive(node_id: u8, bus: u8) -> JointDrive {
    JointDrive {
        drive: Drive::ODrive { node_id },
        bus,
        ..JointDrive::FOOTFALL
    }
}

fn all_odrive() -> RobotBus {
    RobotBus {
        joints: [odrive(2, 0), odrive(3, 0), odrive(4, 0), odrive(5, 0)],
        foot_switches: FootSwitches::Boom,
        ..RobotBus::builtin(Topology::HipsAndKnees)
    }
}

#[test]
fn the_builtin_robot_is_valid_and_all_footfall() {
    for t in [Topology::HipsOnly, Topology::HipsAndKnees] {
        let b = RobotBus::builtin(t);
        assert_eq!(b.validate(), Ok(()));
        assert!(b.all_footfall());
    }
    assert_eq!(all_odrive().validate(), Ok(()));
    assert!(!all_odrive().all_footfall());
}

#[test]
fn odrive_ids_that_hold_footfall_identifiers_are_refused() {
    // Node 1 owns 0x020..=0x03F: the drive feedback and the boom's.
    for (node, id) in [(0, 0x000), (1, 0x020), (0x38, 0x701), (0x3C, 0x780)] {
        let mut b = all_odrive();
        b.joints[0] = odrive(node, 0);
        assert_eq!(
            b.validate(),
            Err(DescriptionError::FootfallCollision {
                joint: Joint::HipL,
                bus: 0,
                id
            }),
            "node {node}"
        );
    }
    // On a bus with no Footfall node, node 1 is fine: Footfall sends no feedback there.
    let mut b = all_odrive();
    b.buses = 2;
    b.joints[2] = odrive(1, 1);
    assert_eq!(b.validate(), Ok(()));
    // But the controller's e-stop (0x000) and heartbeat (0x701) go on every bus.
    for (node, id) in [(0, 0x000), (0x38, 0x701)] {
        b.joints[2] = odrive(node, 1);
        assert_eq!(
            b.validate(),
            Err(DescriptionError::FootfallCollision {
                joint: Joint::HipR,
                bus: 1,
                id
            }),
            "node {node} on the second bus"
        );
    }
    // Two axes with one id on one bus collide; on two buses they are two joints: the client
    // and the routing tell drives apart by bus and identifier.
    let mut b = all_odrive();
    b.joints[1] = odrive(2, 0);
    let e = b.validate().unwrap_err();
    assert_eq!(
        e,
        DescriptionError::Collision {
            first: Joint::HipL,
            second: Joint::KneeL,
            bus: 0,
            id: 0x040
        }
    );
    let text = message(e);
    assert!(
        text.starts_with("joints.hip_l and joints.knee_l are both on bus 0")
            && text.contains("0x040")
            && text.contains("joints.knee_l.node_id")
            && text.contains("joints.knee_l.bus"),
        "{text}"
    );
    b.buses = 2;
    b.joints[1].bus = 1;
    assert_eq!(b.validate(), Ok(()));
    // A MIT drive of one id on each bus, the same.
    let mit = |bus| JointDrive {
        drive: Drive::Mit {
            drive_id: 0x102,
            reply_id: 0x1F2,
            ranges: MitRanges::MINI_CHEETAH,
        },
        bus,
        ..JointDrive::FOOTFALL
    };
    b.joints = [mit(0), odrive(3, 0), mit(1), odrive(5, 1)];
    assert_eq!(b.validate(), Ok(()));
    b.joints[2].bus = 0;
    assert!(matches!(
        b.validate(),
        Err(DescriptionError::Collision {
            bus: 0,
            id: 0x102,
            ..
        })
    ));
}

#[test]
fn footfalls_identifiers_are_refused_with_the_bus_and_the_fix_named() {
    // COMMAND's 0x010 on the boom's bus: another id, or the bus without the boom.
    let mut b = all_odrive();
    b.buses = 2;
    b.joints[3].drive = Drive::Mit {
        drive_id: 0x010,
        reply_id: 0x0F5,
        ranges: MitRanges::MINI_CHEETAH,
    };
    let text = message(b.validate().unwrap_err());
    assert!(
        text.starts_with("joints.knee_r: its drive on bus 0 uses identifier 0x010")
            && text.contains("COMMAND")
            && text.ends_with("or put it on a bus without the boom (joints.knee_r.bus)"),
        "{text}"
    );
    b.joints[3].bus = 1;
    assert_eq!(b.validate(), Ok(()));
    // The controller's heartbeat goes on every bus: no other bus helps.
    b.joints[3].drive = Drive::ODrive { node_id: 0x38 };
    let e = b.validate().unwrap_err();
    assert_eq!(
        e,
        DescriptionError::FootfallCollision {
            joint: Joint::KneeR,
            bus: 1,
            id: 0x701
        }
    );
    let text = message(e);
    assert!(
        text.contains("on bus 1 uses identifier 0x701") && !text.contains("without the boom"),
        "{text}"
    );
}

#[test]
fn a_mit_drive_answering_on_the_e_stop_identifier_is_refused_with_the_fix() {
    let mut b = all_odrive();
    b.joints[0].drive = Drive::Mit {
        drive_id: 0x102,
        reply_id: 0,
        ranges: MitRanges::MINI_CHEETAH,
    };
    let e = b.validate().unwrap_err();
    assert!(matches!(e, DescriptionError::MitId { id: 0, .. }));
    let mut text = heapless::String::<512>::new();
    core::fmt::Write::write_fmt(&mut text, format_args!("{e}")).unwrap();
    assert!(text.contains("master id"), "{text}");
}

#[test]
fn mit_ranges_must_carry_the_joint_limits_through_the_gear() {
    let mut b = all_odrive();
    b.joints[0] = JointDrive {
        drive: Drive::Mit {
            drive_id: 0x102,
            reply_id: 0x1F2,
            ranges: MitRanges {
                torque_nm: 4.0,
                ..MitRanges::MINI_CHEETAH
            },
        },
        ..JointDrive::FOOTFALL
    };
    // 5 N·m at the joint, direct: over 4 N·m.
    assert!(matches!(
        b.validate(),
        Err(DescriptionError::MitRange {
            field: "t_max_nm",
            ..
        })
    ));
    // Through a 6:1 gear, 0.83 N·m at the motor; the velocity 240 rad/s is then too fast.
    b.joints[0].gear_ratio = 6.0;
    assert!(matches!(
        b.validate(),
        Err(DescriptionError::MitRange {
            field: "v_max_rad_s",
            ..
        })
    ));
    b.joints[0].velocity_limit_rad_s = 10.0;
    assert_eq!(b.validate(), Ok(()));
}

fn mit_joint(ranges: MitRanges) -> RobotBus {
    let mut b = all_odrive();
    b.joints[1] = JointDrive {
        drive: Drive::Mit {
            drive_id: 0x103,
            reply_id: 0x1F3,
            ranges,
        },
        ..JointDrive::FOOTFALL
    };
    assert_eq!(b.validate(), Ok(()));
    b
}

const KNEE: JointDemand = JointDemand {
    angle_min_rad: -0.9,
    angle_max_rad: 2.3,
    k_max_nm_per_rad: 42.0,
    b_max_nm_s_per_rad: 0.2,
};

fn message(e: DescriptionError) -> heapless::String<512> {
    let mut text = heapless::String::<512>::new();
    core::fmt::Write::write_fmt(&mut text, format_args!("{e}")).unwrap();
    text
}

#[test]
fn p_max_must_carry_the_joint_angle_limits_to_the_motor() {
    let mut b = mit_joint(MitRanges::AK80_9);
    let demands = [KNEE; 4];
    // Direct: 2.3 rad within ±12.5.
    assert_eq!(b.check_mit_demands(&demands), Ok(()));
    // Through a 6:1 gear the farther limit is 13.8 rad at the motor.
    b.joints[1].gear_ratio = 6.0;
    b.joints[1].velocity_limit_rad_s = 5.0;
    let e = b.check_mit_demands(&demands).unwrap_err();
    let DescriptionError::MitPosition {
        joint, needed_rad, ..
    } = e
    else {
        panic!("{e:?}");
    };
    assert_eq!(joint, Joint::KneeL);
    assert!((needed_rad - 13.8).abs() < 1e-4, "{needed_rad}");
    let text = message(e);
    assert!(
        text.starts_with("joints.knee_l:")
            && text.contains("P_MAX = 12.5")
            && text.contains("13.800 rad")
            && text.contains("zero_offset_rad"),
        "{text}"
    );
    // A zero offset centred on the limits: |−0.9 − 0.7|·6 = |2.3 − 0.7|·6 = 9.6 rad.
    b.joints[1].zero_offset_rad = 0.7;
    assert_eq!(b.check_mit_demands(&demands), Ok(()));
    // A NaN limit is refused, not passed.
    let nan = [JointDemand {
        angle_max_rad: f32::NAN,
        ..KNEE
    }; 4];
    assert!(matches!(
        b.check_mit_demands(&nan),
        Err(DescriptionError::MitPosition { .. })
    ));
}

#[test]
fn servo_gains_at_the_motor_must_be_within_kp_max_and_kd_max_when_the_drive_servos() {
    // A firmware with KP_MAX 50, KD_MAX 0.5 (a mini-cheetah build with smaller gain ranges).
    let small = MitRanges {
        kp_max_nm_per_rad: 50.0,
        kd_max_nm_s_per_rad: 0.5,
        ..MitRanges::MINI_CHEETAH
    };
    let mut b = mit_joint(small);
    let stiff = [JointDemand {
        k_max_nm_per_rad: 60.0,
        b_max_nm_s_per_rad: 0.6,
        ..KNEE
    }; 4];
    // The controller servos: the gains never reach the drive.
    assert_eq!(b.check_mit_demands(&stiff), Ok(()));
    b.joints[1].servo_in_drive = true;
    let e = b.check_mit_demands(&stiff).unwrap_err();
    assert_eq!(
        e,
        DescriptionError::MitGain {
            joint: Joint::KneeL,
            field: "kp_max",
            gain: 60.0,
            motor: 60.0,
            range: 50.0
        }
    );
    let text = message(e);
    assert!(
        text.contains("servo = \"drive\" sends the servo's k = 60")
            && text.contains("kp = k/gear_ratio² = 60")
            && text.contains("kp_max = 50")
            && text.contains("servo = \"controller\""),
        "{text}"
    );
    // Through a 1.2:1 gear: kp 60/1.44 = 41.7 fits, kd 0.6/1.44 = 0.42 too.
    b.joints[1].gear_ratio = 1.2;
    assert_eq!(b.check_mit_demands(&stiff), Ok(()));
    // Damping alone over: b 0.8 → kd 0.556 at the motor.
    let damped = [JointDemand {
        b_max_nm_s_per_rad: 0.8,
        ..stiff[0]
    }; 4];
    assert!(matches!(
        b.check_mit_demands(&damped),
        Err(DescriptionError::MitGain {
            field: "kd_max",
            ..
        })
    ));
}

#[test]
fn the_unit_maps_invert_each_other_and_follow_sign_and_gear() {
    let d = JointDrive {
        drive: Drive::ODrive { node_id: 2 },
        sign: -1.0,
        zero_offset_rad: 0.3,
        gear_ratio: 9.0,
        torque_constant_nm_per_a: Some(0.05),
        ..JointDrive::FOOTFALL
    };
    let s = d.joint_state(9.0, 18.0);
    assert!((s.angle_rad - (-1.0 + 0.3)).abs() < 1e-6);
    assert!((s.velocity_rad_s + 2.0).abs() < 1e-6);
    let (p, v) = d.motor_state(s);
    assert!((p - 9.0).abs() < 1e-5 && (v - 18.0).abs() < 1e-5);
    // 4.5 N·m at the joint is 0.5 N·m at the motor, the other way: −10 A.
    assert!((d.drive_torque(4.5) + 10.0).abs() < 1e-5);
    assert!((d.joint_torque(-10.0) - 4.5).abs() < 1e-5);
}

#[test]
fn a_torque_constant_is_refused_for_drives_that_take_newton_metres() {
    // An ODrive axis in torque control and a MIT drive both take N·m: dividing by a torque
    // constant would send amps where the drive reads N·m.
    let mit = Drive::Mit {
        drive_id: 0x102,
        reply_id: 0x1F2,
        ranges: MitRanges::MINI_CHEETAH,
    };
    for drive in [Drive::ODrive { node_id: 2 }, mit] {
        let mut b = all_odrive();
        b.joints[0].drive = drive;
        assert_eq!(b.validate(), Ok(()), "{drive:?}");
        b.joints[0].torque_constant_nm_per_a = Some(0.083);
        let e = b.validate().unwrap_err();
        assert_eq!(e, DescriptionError::TorqueConstant { joint: Joint::HipL });
        let mut text = heapless::String::<512>::new();
        core::fmt::Write::write_fmt(&mut text, format_args!("{e}")).unwrap();
        assert!(
            text.contains("joints.hip_l.torque_constant_nm_per_a") && text.contains("remove"),
            "{text}"
        );
    }
}

#[test]
fn switches_in_the_drives_need_footfall_switch_drives() {
    let mut b = all_odrive();
    b.foot_switches = FootSwitches::Drives;
    assert!(matches!(
        b.validate(),
        Err(DescriptionError::SwitchesOnForeignDrive { .. })
    ));
}
