//! E-stops from the bus and from the controller, drive faults and heartbeats.

use super::*;

#[test]
fn any_frame_on_the_emergency_stop_identifier_stops_the_robot_in_the_same_poll() {
    use embedded_can::Frame as _;
    let e_stop_id = StandardId::new(0x000).unwrap();
    let tool = Node::Tool.id();
    let stop_code = ErrorCode::Gate(FaultCode::EmergencyStop).code();
    // (frame, the stop it must latch, whether it is malformed), the rule of docs/protocol.md
    // written out: two bytes say source and reason where they decode; any other length
    // says neither.
    let mut cases: Vec<(MemoryFrame, (Option<Node>, ErrorCode), bool)> = Vec::new();
    for len in 0..=8usize {
        for fill in [0x00u8, 0xFF, tool] {
            let data = [fill; 8];
            let frame = MemoryFrame::new(e_stop_id, &data[..len]).unwrap();
            cases.push((frame, (None, ErrorCode::Unknown), true));
        }
    }
    let two = |data: [u8; 2]| MemoryFrame::new(e_stop_id, &data).unwrap();
    cases[2 * 3 + 2] = (
        two([tool, tool]),
        (Some(Node::Tool), ErrorCode::Gate(FaultCode::EmergencyStop)),
        false,
    );
    cases.extend([
        (
            two([tool, stop_code]),
            (Some(Node::Tool), ErrorCode::Gate(FaultCode::EmergencyStop)),
            false,
        ),
        (two([tool, 0]), (Some(Node::Tool), ErrorCode::Unknown), true),
        (
            two([tool, 99]),
            (Some(Node::Tool), ErrorCode::Unknown),
            true,
        ),
        (
            two([0, stop_code]),
            (None, ErrorCode::Gate(FaultCode::EmergencyStop)),
            true,
        ),
        (two([42, 99]), (None, ErrorCode::Unknown), true),
        (
            MemoryFrame::new_remote(e_stop_id, 2).unwrap(),
            (None, ErrorCode::Unknown),
            true,
        ),
    ]);
    for (frame, (source, reason), malformed) in cases {
        let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
        let mut nodes = Nodes::new(Topology::HipsAndKnees);
        tick(&mut robot, &mut nodes, 0);
        robot.can_mut().inbox.push_back(Ok((frame, None)));
        robot.poll(at_ms(1)).unwrap();
        let what = std::format!("{frame:?}");
        assert_eq!(
            robot.emergency_stop(),
            Some(EmergencyStopRepr { source, reason }),
            "{what}"
        );
        assert_eq!(robot.stats().malformed, u32::from(malformed), "{what}");
        // Torque-off went out in the same poll, and no torque command gets through.
        let sent = robot.can_mut().wire();
        assert_eq!(sent[0], Message::Command(CommandRepr::TORQUE_OFF), "{what}");
        assert!(
            matches!(
                robot.set_torques(&JointTorques::ZERO),
                Err(BusError::EmergencyStop(_))
            ),
            "{what}"
        );
    }
    // An extended identifier 0 is not the e-stop's: it is refused, and nothing stops.
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    let extended = embedded_can::ExtendedId::new(0).unwrap();
    robot.can_mut().inbox.push_back(Ok((
        MemoryFrame::new(extended, &[tool, stop_code]).unwrap(),
        None,
    )));
    robot.poll(at_ms(1)).unwrap();
    assert_eq!(robot.emergency_stop(), None);
    assert_eq!(robot.stats().malformed, 1);
}

#[test]
fn an_emergency_stop_frame_latches_torque_off() {
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    let mut nodes = Nodes::new(Topology::HipsAndKnees);
    tick(&mut robot, &mut nodes, 0);
    let stop = EmergencyStopRepr {
        source: Some(Node::Tool),
        reason: ErrorCode::Gate(FaultCode::EmergencyStop),
    };
    robot.can_mut().push(Message::EmergencyStop(stop).emit());
    robot.poll(at_ms(1)).unwrap();
    // Torque-off went out in the same poll, before any further command.
    let sent = robot.can_mut().wire();
    assert_eq!(sent[0], Message::Command(CommandRepr::TORQUE_OFF));
    let err = robot.set_torques(&JointTorques::ZERO).unwrap_err();
    assert_eq!(err, BusError::EmergencyStop(stop));
    assert_eq!(err.kind(), ErrorKind::DeviceFault);
    assert_eq!(
        robot.can_mut().wire(),
        [Message::Command(CommandRepr::TORQUE_OFF)]
    );
    assert_eq!(
        read_sensors(&mut robot).unwrap_err().kind(),
        ErrorKind::DeviceFault
    );
    // The controller's own heartbeat says so.
    assert_eq!(robot.own_heartbeat().state, NodeState::EmergencyStop);
    robot.clear_emergency_stop();
    assert!(robot.set_torques(&JointTorques::ZERO).is_ok());
}

#[test]
fn the_controllers_own_emergency_stop_is_repeated_until_cleared() {
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    robot.poll(at_ms(0)).unwrap();
    robot
        .send_emergency_stop(ErrorCode::Gate(FaultCode::Fall))
        .unwrap();
    let mut stops = Vec::new();
    for ms in 0..=350 {
        if ms == 250 {
            robot.clear_emergency_stop();
        }
        robot.poll(at_ms(ms)).unwrap();
        for m in robot.can_mut().wire() {
            if let Message::EmergencyStop(e) = m {
                assert_eq!(
                    (e.source, e.reason),
                    (Some(Node::Controller), ErrorCode::Gate(FaultCode::Fall))
                );
                stops.push(ms);
            }
        }
    }
    // Sent at 0 (by send_emergency_stop, wired at the first poll), repeated at 100 and 200.
    assert_eq!(stops, [0, 100, 200]);
}

#[test]
fn a_drive_fault_bit_fails_reads_of_that_joint() {
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    let feedback = DriveFeedbackRepr::from_state(JointState::default(), false, true).unwrap();
    let joint = Joint::HipR;
    robot
        .can_mut()
        .push(Message::DriveFeedback { joint, feedback }.emit());
    robot.poll(at_ms(1)).unwrap();
    assert_eq!(
        robot.read_joint(joint).unwrap_err(),
        BusError::DriveFault(joint)
    );
    assert!(robot.read_joint(Joint::HipL).is_ok());
}

#[test]
fn heartbeats_go_out_every_100_ms_with_state_and_sequence() {
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    let mut beats = Vec::new();
    for ms in 0..=250 {
        robot.poll(at_ms(ms)).unwrap();
        if ms == 120 {
            robot.set_torques(&JointTorques::ZERO).unwrap();
        }
        if ms == 180 {
            robot.set_fault(ErrorCode::Gate(FaultCode::Stale));
        }
        for m in robot.can_mut().wire() {
            if let Message::Heartbeat { node, heartbeat } = m {
                assert_eq!(node, Node::Controller);
                beats.push((ms, heartbeat));
            }
        }
    }
    let times: Vec<u64> = beats.iter().map(|b| b.0).collect();
    assert_eq!(times, [0, 100, 200]);
    let states: Vec<(NodeState, ErrorCode, u8)> = beats
        .iter()
        .map(|(_, h)| (h.state, h.code, h.sequence))
        .collect();
    assert_eq!(
        states,
        [
            (NodeState::Ready, ErrorCode::None, 0),
            (NodeState::Ready, ErrorCode::None, 1),
            (NodeState::Fault, ErrorCode::Gate(FaultCode::Stale), 2)
        ]
    );
}

#[test]
fn other_nodes_heartbeats_are_kept_with_their_stamps() {
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    let hb = HeartbeatRepr {
        state: NodeState::Fault,
        code: ErrorCode::OverTemperature,
        sequence: 12,
        rx_lost: 3,
    };
    robot.can_mut().push(
        Message::Heartbeat {
            node: Node::Drive(Joint::KneeL),
            heartbeat: hb,
        }
        .emit(),
    );
    robot.poll(at_ms(7)).unwrap();
    assert_eq!(
        robot.heartbeat(Node::Drive(Joint::KneeL)),
        Some(Sample {
            value: hb,
            stamp: at_ms(7)
        })
    );
}

#[test]
fn the_client_s_heartbeat_reports_the_frames_its_driver_lost() {
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    let own = |robot: &mut BusRobot<Loopback>| {
        robot.can_mut().wire().into_iter().find_map(|m| match m {
            Message::Heartbeat {
                node: Node::Controller,
                heartbeat,
            } => Some(heartbeat),
            _ => None,
        })
    };
    robot.poll(at_ms(0)).unwrap();
    assert_eq!(own(&mut robot).unwrap().rx_lost, 0);
    robot.can_mut().lost = 7;
    robot.poll(at_ms(100)).unwrap();
    assert_eq!(robot.stats().receive_lost, 7);
    assert_eq!(own(&mut robot).unwrap().rx_lost, 7);
    // Saturated, not wrapped.
    robot.can_mut().lost = 300;
    robot.poll(at_ms(200)).unwrap();
    assert_eq!(own(&mut robot).unwrap().rx_lost, 255);
}

#[test]
fn a_drive_whose_heartbeat_sequence_starts_again_is_refused_as_restarted() {
    // Sequences 254, 255, 0 (the counter wraps), 3 (two heartbeats lost): one drive's life.
    // Then 0 again: it rebooted. A drive that says Boot after being heard: the same.
    let heartbeat = |sequence, state| {
        Message::Heartbeat {
            node: Node::Drive(Joint::HipL),
            heartbeat: HeartbeatRepr {
                state,
                code: ErrorCode::None,
                sequence,
                rx_lost: 0,
            },
        }
        .emit()
    };
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    let mut nodes = Nodes::new(Topology::HipsAndKnees);
    tick(&mut robot, &mut nodes, 0);
    for (ms, sequence) in [(1, 254), (2, 255), (3, 0), (4, 3)] {
        robot
            .can_mut()
            .push(heartbeat(sequence, NodeState::Operational));
        robot.poll(at_ms(ms)).unwrap();
        assert!(robot.read_joint(Joint::HipL).is_ok(), "sequence {sequence}");
    }
    assert_eq!(robot.stats().node_restarts, 0);
    robot.can_mut().push(heartbeat(0, NodeState::Ready));
    robot.poll(at_ms(5)).unwrap();
    assert_eq!(
        robot.read_joint(Joint::HipL),
        Err(BusError::DriveRestarted(Joint::HipL))
    );
    // Latched: later feedback without a fault bit does not clear it; other joints read on.
    tick(&mut robot, &mut nodes, 6);
    robot.poll(at_ms(7)).unwrap();
    assert!(robot.read_joint(Joint::HipL).is_err());
    assert!(robot.read_joint(Joint::KneeL).is_ok());
    assert_eq!(robot.stats().node_restarts, 1);

    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    robot.can_mut().push(heartbeat(0, NodeState::Boot));
    robot.poll(at_ms(1)).unwrap();
    assert_eq!(robot.stats().node_restarts, 0, "first heard while booting");
    robot.can_mut().push(heartbeat(1, NodeState::Ready));
    robot.can_mut().push(heartbeat(2, NodeState::Boot));
    robot.poll(at_ms(2)).unwrap();
    assert_eq!(robot.stats().node_restarts, 1);
}

#[test]
fn a_clear_from_the_tool_is_handed_to_the_controller_once_and_from_anyone_else_ignored() {
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    let stop = EmergencyStopRepr {
        source: Some(Node::Tool),
        reason: ErrorCode::Gate(FaultCode::EmergencyStop),
    };
    robot.can_mut().push(Message::EmergencyStop(stop).emit());
    robot.poll(at_ms(1)).unwrap();
    // A drive, the controller itself and the boom board may not clear: counted, ignored,
    // and the stop stays latched.
    for source in [Node::Drive(Joint::HipL), Node::Controller, Node::Boom] {
        let clear = ClearRepr {
            source,
            ..ClearRepr::TOOL_ALL
        };
        robot.can_mut().push(Message::Clear(clear).emit());
    }
    robot.poll(at_ms(2)).unwrap();
    assert_eq!(robot.stats().clears_ignored, 3);
    assert_eq!(robot.stats().malformed, 0);
    assert_eq!(robot.take_clear_request(), None);
    assert_eq!(robot.emergency_stop(), Some(stop));
    // The tool's: handed over once; receiving it clears nothing by itself.
    let clear = ClearRepr {
        faults: false,
        ..ClearRepr::TOOL_ALL
    };
    robot.can_mut().push(Message::Clear(clear).emit());
    robot.poll(at_ms(3)).unwrap();
    assert_eq!(robot.take_clear_request(), Some(clear));
    assert_eq!(robot.take_clear_request(), None);
    assert_eq!(robot.emergency_stop(), Some(stop));
    assert_eq!(robot.stats().clears_ignored, 3);
    // The wire's bytes of a clear of nothing are malformed, not a clear.
    robot
        .can_mut()
        .push(RawFrame::from_parts(crate::protocol::ids::CLEAR, &[7, 0]).unwrap());
    robot.poll(at_ms(4)).unwrap();
    assert_eq!(robot.stats().malformed, 1);
    assert_eq!(robot.take_clear_request(), None);
}
