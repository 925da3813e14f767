//! Tests of the messages' codecs.

use super::super::{Message, RawFrame};
use super::*;

fn frame(id: u16, data: &[u8]) -> RawFrame {
    RawFrame::from_parts(id, data).unwrap()
}

// Fixtures: bytes written out by hand from the layout table in the module doc.

#[test]
fn command_fixture() {
    // HipL +1.5 N·m = 1500 = 0x05DC, KneeL off, HipR −0.25 N·m = −250 = 0xFF06,
    // KneeR +32.767 N·m = 0x7FFF.
    let bytes = [0xDC, 0x05, 0x00, 0x80, 0x06, 0xFF, 0xFF, 0x7F];
    let repr = CommandRepr {
        joints: [
            JointCommand::Torque(Torque::from_raw(1_500).unwrap()),
            JointCommand::Off,
            JointCommand::Torque(Torque::from_raw(-250).unwrap()),
            JointCommand::Torque(Torque::MAX),
        ],
    };
    assert_eq!(
        Message::parse(&frame(0x010, &bytes)),
        Ok(Message::Command(repr))
    );
    assert_eq!(Message::Command(repr).emit(), frame(0x010, &bytes));
}

#[test]
fn torque_off_is_all_slots_0x8000() {
    let f = Message::Command(CommandRepr::TORQUE_OFF).emit();
    assert_eq!(f.data(), &[0x00, 0x80, 0x00, 0x80, 0x00, 0x80, 0x00, 0x80]);
    assert!(CommandRepr::TORQUE_OFF.is_torque_off());
}

#[test]
fn command_from_torques_turns_absent_joints_off_and_refuses_nan() {
    let t = JointTorques([1.0, 2.0, -3.0, 4.0]);
    let c = CommandRepr::from_torques(&t, Topology::HipsOnly).unwrap();
    assert_eq!(c.joint(Joint::KneeL), JointCommand::Off);
    assert_eq!(
        c.joint(Joint::HipR),
        JointCommand::Torque(Torque::from_raw(-3_000).unwrap())
    );
    let bad = JointTorques([0.0, f32::NAN, 0.0, 0.0]);
    assert_eq!(
        CommandRepr::from_torques(&bad, Topology::HipsAndKnees),
        Err(Error::NonFinite { signal: "Torque" })
    );
    // The NaN sits on a knee, which the 3-link robot does not have: not sent, not an error.
    assert!(CommandRepr::from_torques(&bad, Topology::HipsOnly).is_ok());
}

#[test]
fn drive_feedback_fixture() {
    // KneeR (0x023): angle −1.0 rad = −10000 = 0xD8F0; velocity +12.34 rad/s = 1234 =
    // 0x04D2, switch closed (bit 14), no fault: 0x44D2.
    let bytes = [0xF0, 0xD8, 0xD2, 0x44];
    let feedback = DriveFeedbackRepr {
        angle: Angle::from_raw(-10_000).unwrap(),
        velocity: Velocity::from_raw(1_234).unwrap(),
        foot_switch: true,
        fault: false,
    };
    let msg = Message::DriveFeedback {
        joint: Joint::KneeR,
        feedback,
    };
    assert_eq!(Message::parse(&frame(0x023, &bytes)), Ok(msg));
    assert_eq!(msg.emit(), frame(0x023, &bytes));
    let s = feedback.state();
    assert!((s.angle_rad + 1.0).abs() < 1e-6 && (s.velocity_rad_s - 12.34).abs() < 1e-5);
}

#[test]
fn drive_feedback_negative_velocity_and_fault_fixture() {
    // HipL: angle 0; velocity −0.01 rad/s = −1 = 14-bit 0x3FFF; fault (bit 15): 0xBFFF.
    let bytes = [0x00, 0x00, 0xFF, 0xBF];
    let Ok(Message::DriveFeedback { joint, feedback }) = Message::parse(&frame(0x020, &bytes))
    else {
        panic!("not a drive feedback")
    };
    assert_eq!(joint, Joint::HipL);
    assert_eq!(feedback.velocity.raw(), -1);
    assert!(feedback.fault && !feedback.foot_switch);
}

#[test]
fn an_angle_beyond_pi_is_rejected() {
    // 31417 = 0x7AB9.
    let err = Message::parse(&frame(0x021, &[0xB9, 0x7A, 0, 0])).unwrap_err();
    assert_eq!(
        err,
        Error::OutOfRange {
            signal: "Angle",
            raw: 31_417
        }
    );
}

#[test]
fn boom_feedback_fixture() {
    // x = 2.5 m = 250000 = 0x0003D090; z = 0.4 m = 4000 = 0x0FA0.
    let bytes = [0x90, 0xD0, 0x03, 0x00, 0xA0, 0x0F];
    let repr = BoomFeedbackRepr {
        x: HipX::from_raw(250_000).unwrap(),
        z: HipZ::from_raw(4_000).unwrap(),
        foot_switches: None,
    };
    assert_eq!(
        Message::parse(&frame(0x028, &bytes)),
        Ok(Message::BoomFeedback(repr))
    );
    assert_eq!(Message::BoomFeedback(repr).emit(), frame(0x028, &bytes));
    let hip = repr.hip();
    assert!((hip.x_m - 2.5).abs() < 1e-6 && (hip.z_m - 0.4).abs() < 1e-6);
}

#[test]
fn heartbeat_fixture() {
    // Boom board (0x706): Fault, SensorFault (19), sequence 200, 7 frames lost on receive.
    let bytes = [3, 19, 200, 7];
    let msg = Message::Heartbeat {
        node: Node::Boom,
        heartbeat: HeartbeatRepr {
            state: NodeState::Fault,
            code: ErrorCode::SensorFault,
            sequence: 200,
            rx_lost: 7,
        },
    };
    assert_eq!(Message::parse(&frame(0x706, &bytes)), Ok(msg));
    assert_eq!(msg.emit(), frame(0x706, &bytes));
}

#[test]
fn heartbeat_with_unknown_state_or_code_is_rejected() {
    assert_eq!(
        Message::parse(&frame(0x701, &[5, 0, 0, 0])),
        Err(Error::OutOfRange {
            signal: "State",
            raw: 5
        })
    );
    assert_eq!(
        Message::parse(&frame(0x701, &[1, 8, 0, 0])),
        Err(Error::OutOfRange {
            signal: "ErrorCode",
            raw: 8
        })
    );
    assert_eq!(
        Message::parse(&frame(0x708, &[1, 0, 0, 0])),
        Err(Error::UnknownId(0x708))
    );
    // The old 3-byte heartbeat, without the count of frames lost: refused, named.
    assert!(matches!(
        Message::parse(&frame(0x701, &[1, 0, 0])),
        Err(Error::Length { .. })
    ));
}

#[test]
fn emergency_stop_fixture() {
    // From the tool (7), reason EmergencyStop (7).
    let msg = Message::EmergencyStop(EmergencyStopRepr {
        source: Some(Node::Tool),
        reason: ErrorCode::Gate(FaultCode::EmergencyStop),
    });
    assert_eq!(Message::parse(&frame(0x000, &[7, 7])), Ok(msg));
    assert_eq!(msg.emit(), frame(0x000, &[7, 7]));
    // No reason, or no such node: refused.
    assert!(Message::parse(&frame(0x000, &[7, 0])).is_err());
    assert!(Message::parse(&frame(0x000, &[0, 7])).is_err());
}

#[test]
fn error_codes_are_stable_and_round_trip() {
    for code in ErrorCode::ALL {
        assert_eq!(ErrorCode::from_code(code.code()), Some(code));
    }
    // The gate's numbers, fixed here so that a renumbering fails a test.
    let gate = [
        (FaultCode::NonFinite, 1),
        (FaultCode::OutOfRange, 2),
        (FaultCode::Stale, 3),
        (FaultCode::JointLimit, 4),
        (FaultCode::Fall, 5),
        (FaultCode::RobotError, 6),
        (FaultCode::EmergencyStop, 7),
    ];
    for (fault, number) in gate {
        assert_eq!(ErrorCode::Gate(fault).code(), number);
    }
    assert_eq!(
        (0..=255u8)
            .filter(|&c| ErrorCode::from_code(c).is_some())
            .count(),
        ErrorCode::ALL.len()
    );
}

#[test]
fn clear_fixture() {
    // From the tool (7): the e-stop (bit 0) and the faults (bit 1).
    let msg = Message::Clear(ClearRepr::TOOL_ALL);
    assert_eq!(Message::parse(&frame(0x001, &[7, 0x03])), Ok(msg));
    assert_eq!(msg.emit(), frame(0x001, &[7, 0x03]));
    // The e-stop alone, from the controller (1): valid on the wire (the receiver decides
    // whom it obeys).
    let estop_only = ClearRepr {
        source: Node::Controller,
        emergency_stop: true,
        faults: false,
    };
    assert_eq!(
        Message::parse(&frame(0x001, &[1, 0x01])),
        Ok(Message::Clear(estop_only))
    );
    assert_eq!(Message::Clear(estop_only).emit(), frame(0x001, &[1, 0x01]));
    let faults_only = ClearRepr {
        faults: true,
        emergency_stop: false,
        ..ClearRepr::TOOL_ALL
    };
    assert_eq!(Message::Clear(faults_only).emit(), frame(0x001, &[7, 0x02]));
}

#[test]
fn a_clear_of_nothing_of_a_reserved_bit_or_from_no_node_is_refused() {
    let flags = |raw| Error::OutOfRange {
        signal: "ClearFlags",
        raw,
    };
    assert_eq!(Message::parse(&frame(0x001, &[7, 0])), Err(flags(0)));
    assert_eq!(Message::parse(&frame(0x001, &[7, 0x07])), Err(flags(7)));
    assert_eq!(Message::parse(&frame(0x001, &[7, 0x80])), Err(flags(0x80)));
    assert_eq!(
        Message::parse(&frame(0x001, &[0, 0x03])),
        Err(Error::OutOfRange {
            signal: "Source",
            raw: 0
        })
    );
    assert!(matches!(
        Message::parse(&frame(0x001, &[7])),
        Err(Error::Length {
            message: "Clear",
            ..
        })
    ));
    assert!(matches!(
        Message::parse(&frame(0x001, &[7, 3, 0])),
        Err(Error::Length { .. })
    ));
}

#[test]
fn a_clear_covers_the_e_stop_by_one_flag_and_every_other_fault_by_the_other() {
    let estop_only = ClearRepr {
        faults: false,
        ..ClearRepr::TOOL_ALL
    };
    let faults_only = ClearRepr {
        emergency_stop: false,
        ..ClearRepr::TOOL_ALL
    };
    for code in FaultCode::ALL {
        let is_stop = code == FaultCode::EmergencyStop;
        assert!(ClearRepr::TOOL_ALL.covers(code), "{code:?}");
        assert_eq!(estop_only.covers(code), is_stop, "{code:?}");
        assert_eq!(faults_only.covers(code), !is_stop, "{code:?}");
    }
}
