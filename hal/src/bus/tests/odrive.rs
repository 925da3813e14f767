//! The client with ODrive axes: their estimates, heartbeats, stops, idle and torques.

use super::*;

fn odrive_robot() -> crate::drives::description::RobotBus {
    use crate::drives::description::{Drive, FootSwitches, JointDrive, RobotBus};
    let odrive = |node_id| JointDrive {
        drive: Drive::ODrive { node_id },
        ..JointDrive::FOOTFALL
    };
    let robot = RobotBus {
        joints: [odrive(2), odrive(3), odrive(4), odrive(5)],
        foot_switches: FootSwitches::Boom,
        ..RobotBus::builtin(Topology::HipsAndKnees)
    };
    assert_eq!(robot.validate(), Ok(()));
    robot
}

fn odrive_frame(node: u8, cmd: crate::drives::odrive::Cmd, data: &[u8]) -> RawFrame {
    RawFrame::from_parts(crate::drives::odrive::frame_id(node, cmd).unwrap(), data).unwrap()
}

#[test]
fn odrive_estimates_are_joint_readings_and_its_heartbeat_says_fault_and_drop_out() {
    use crate::drives::odrive::{AxisState, Cmd, EncoderEstimates, Heartbeat};
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::with_robot(odrive_robot()));
    let t = |ms: u64| Instant::from_ticks(ms * 1_000);
    // Half a turn of the motor at 1 turn/s: π rad, 2π rad/s at the joint (gear 1).
    let estimates = EncoderEstimates {
        position_turns: 0.5,
        velocity_turns_s: 1.0,
    };
    robot
        .can_mut()
        .push(odrive_frame(3, Cmd::GetEncoderEstimates, &estimates.emit()));
    robot.poll(t(1)).unwrap();
    let s = robot.read_joint(Joint::KneeL).unwrap();
    assert!((s.value.angle_rad - core::f32::consts::PI).abs() < 1e-6);
    assert!((s.value.velocity_rad_s - core::f32::consts::TAU).abs() < 1e-6);
    assert_eq!(s.stamp, t(1));
    // Torque on: each axis is asked for torque control and closed loop beside its torque,
    // one step a cycle (by identifier the state request would otherwise go first).
    let mut sent: Vec<Vec<u16>> = Vec::new();
    for _ in 0..4 {
        robot.set_torques(&JointTorques([1.0; 4])).unwrap();
        sent.push(
            robot
                .can_mut()
                .mailboxes
                .drain(..)
                .map(|f| RawFrame::from_can(&f).unwrap().raw_id())
                .filter(|id| id >> 5 == 3)
                .collect(),
        );
    }
    let (clear, mode, state, torque) = (
        crate::drives::odrive::frame_id(3, Cmd::ClearErrors).unwrap(),
        crate::drives::odrive::frame_id(3, Cmd::SetControllerMode).unwrap(),
        crate::drives::odrive::frame_id(3, Cmd::SetAxisState).unwrap(),
        crate::drives::odrive::frame_id(3, Cmd::SetInputTorque).unwrap(),
    );
    // The first closed loop of a client clears what the axis held before it started.
    assert_eq!(
        sent,
        [
            std::vec![clear, torque],
            std::vec![mode, torque],
            std::vec![state, torque],
            std::vec![torque]
        ]
    );
    let heartbeat = |axis_error, axis_state| Heartbeat {
        axis_error,
        axis_state,
        procedure_result: 0,
        trajectory_done: false,
    };
    // Within the 20 ms grace an idle heartbeat is the axis still entering closed loop.
    robot.can_mut().push(odrive_frame(
        3,
        Cmd::Heartbeat,
        &heartbeat(0, AxisState::Idle).emit(),
    ));
    robot.poll(t(10)).unwrap();
    assert!(robot.read_joint(Joint::KneeL).is_ok());
    // An axis error once the clear has had its grace is the drive's fault.
    robot.can_mut().push(odrive_frame(
        2,
        Cmd::Heartbeat,
        &heartbeat(0x0000_2000, AxisState::ClosedLoopControl).emit(),
    ));
    robot.poll(t(22)).unwrap();
    assert!(matches!(
        robot.read_joint(Joint::HipL),
        Err(BusError::DriveFault(Joint::HipL))
    ));
    // Idle 25 ms after closed loop was asked for, torque on: dropped out, as a restart.
    robot.can_mut().push(odrive_frame(
        3,
        Cmd::Heartbeat,
        &heartbeat(0, AxisState::Idle).emit(),
    ));
    robot.poll(t(26)).unwrap();
    assert!(matches!(
        robot.read_joint(Joint::KneeL),
        Err(BusError::DriveRestarted(Joint::KneeL))
    ));
    assert_eq!(robot.stats().node_restarts, 1);
    assert_eq!(robot.stats().malformed, 0);
}

#[test]
fn an_e_stop_from_the_bus_is_relayed_to_odrive_axes_which_do_not_hear_it() {
    use crate::drives::odrive::Cmd;
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::with_robot(odrive_robot()));
    robot.set_torques(&JointTorques([1.0; 4])).unwrap();
    robot.can_mut().mailboxes.clear();
    // The boom board's stop.
    robot
        .can_mut()
        .push(RawFrame::from_parts(0x000, &[6, 0x10]).unwrap());
    robot.poll(Instant::from_ticks(5_000)).unwrap();
    let frames: Vec<RawFrame> = robot
        .can_mut()
        .mailboxes
        .drain(..)
        .map(|f| RawFrame::from_can(&f).unwrap())
        .collect();
    let ids: Vec<u16> = frames.iter().map(RawFrame::raw_id).collect();
    for node in 2..=5u8 {
        let estop = crate::drives::odrive::frame_id(node, Cmd::Estop).unwrap();
        let idle = crate::drives::odrive::frame_id(node, Cmd::SetAxisState).unwrap();
        let torque = crate::drives::odrive::frame_id(node, Cmd::SetInputTorque).unwrap();
        assert!(
            ids.contains(&estop) && ids.contains(&idle),
            "node {node}: {ids:x?}"
        );
        // Torque-off holds the axis's setpoint at zero.
        assert!(
            frames
                .iter()
                .filter(|f| f.raw_id() == torque)
                .all(|f| f.data() == 0f32.to_le_bytes()),
            "node {node}"
        );
    }
    // No COMMAND: no joint has a Footfall drive.
    assert!(!ids.contains(&crate::protocol::ids::COMMAND));
    // Torque stays refused until the stop is cleared; then the axes clear their error first.
    assert!(robot.set_torques(&JointTorques([1.0; 4])).is_err());
    robot.can_mut().mailboxes.clear();
    robot.clear_emergency_stop();
    robot.set_torques(&JointTorques([1.0; 4])).unwrap();
    let first: Vec<u16> = robot
        .can_mut()
        .mailboxes
        .drain(..)
        .map(|f| RawFrame::from_can(&f).unwrap().raw_id())
        .filter(|id| id >> 5 == 2)
        .collect();
    assert_eq!(
        first[0],
        crate::drives::odrive::frame_id(2, Cmd::ClearErrors).unwrap()
    );
}

// The frames the client put in its mailboxes since the last call, for `node`'s `cmd`.
fn sent_to(
    robot: &mut BusRobot<Loopback>,
    node: u8,
    cmd: crate::drives::odrive::Cmd,
) -> Vec<RawFrame> {
    let id = crate::drives::odrive::frame_id(node, cmd).unwrap();
    let frames: Vec<RawFrame> = robot
        .can_mut()
        .mailboxes
        .drain(..)
        .map(|f| RawFrame::from_can(&f).unwrap())
        .collect();
    frames.into_iter().filter(|f| f.raw_id() == id).collect()
}

#[test]
fn torque_off_sends_an_odrive_axis_idle_at_10_hz_and_leaves_a_calibration_alone() {
    use crate::drives::odrive::{AxisState, Cmd, Heartbeat};
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::with_robot(odrive_robot()));
    let t = |ms: u64| Instant::from_ticks(ms * 1_000);
    robot.poll(t(1)).unwrap();
    robot.set_torques(&JointTorques([1.0; 4])).unwrap();
    robot.can_mut().mailboxes.clear();
    // 1 s of torque-off ticks with no heartbeat: IDLE when torque goes off, then 10 Hz.
    let mut idles = 0;
    for ms in 2..1_002 {
        robot.poll(t(ms)).unwrap();
        robot.torque_off().unwrap();
        idles += sent_to(&mut robot, 2, Cmd::SetAxisState).len();
    }
    assert!((9..=11).contains(&idles), "{idles} IDLE frames in 1 s");
    // A calibration started from ODrive's tool (MOTOR_CALIBRATION, 4): no IDLE cancels it,
    // and the zero torque of each cycle is all the axis gets.
    let calibrating = Heartbeat {
        axis_error: 0,
        axis_state: AxisState::Other(4),
        procedure_result: 0,
        trajectory_done: false,
    };
    robot
        .can_mut()
        .push(odrive_frame(2, Cmd::Heartbeat, &calibrating.emit()));
    let (mut idles, mut torques) = (0, 0);
    for ms in 1_002..2_002 {
        robot.poll(t(ms)).unwrap();
        robot.torque_off().unwrap();
        let frames: Vec<RawFrame> = robot
            .can_mut()
            .mailboxes
            .drain(..)
            .map(|f| RawFrame::from_can(&f).unwrap())
            .collect();
        let id = |cmd| crate::drives::odrive::frame_id(2, cmd).unwrap();
        idles += frames
            .iter()
            .filter(|f| f.raw_id() == id(Cmd::SetAxisState))
            .count();
        for f in frames
            .iter()
            .filter(|f| f.raw_id() == id(Cmd::SetInputTorque))
        {
            assert_eq!(f.data(), 0f32.to_le_bytes());
            torques += 1;
        }
    }
    assert_eq!((idles, torques), (0, 1_000));
    // Its calibration is a procedure the joint's reads wait for, not a fault.
    assert!(matches!(
        robot.read_joint(Joint::HipL),
        Err(BusError::DriveBusy(Joint::HipL))
    ));
}

#[test]
fn an_odrive_joint_takes_torques_beyond_the_i16_command_slot_in_f32() {
    use crate::drives::odrive::{Cmd, parse_input_torque};
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::with_robot(odrive_robot()));
    robot.poll(Instant::from_ticks(1_000)).unwrap();
    // 40 N·m at the knee, beyond COMMAND's ±32.767 N·m: an ODrive takes f32 N·m (the
    // first torques go with the third cycle, after the axes' clear and mode).
    for _ in 0..3 {
        robot.can_mut().mailboxes.clear();
        robot
            .set_torques(&JointTorques([0.0, 40.0, -55.5, 0.0]))
            .unwrap();
    }
    let frames: Vec<RawFrame> = robot
        .can_mut()
        .mailboxes
        .drain(..)
        .map(|f| RawFrame::from_can(&f).unwrap())
        .collect();
    let torque_of = |node| {
        let id = crate::drives::odrive::frame_id(node, Cmd::SetInputTorque).unwrap();
        let f = frames.iter().find(|f| f.raw_id() == id).unwrap();
        parse_input_torque(f.data()).unwrap()
    };
    assert_eq!((torque_of(3), torque_of(4)), (40.0, -55.5));
    // A Footfall joint's torque still goes through the i16 slot, which refuses 40 N·m.
    let mut mixed = odrive_robot();
    mixed.joints[0] = crate::drives::description::JointDrive::FOOTFALL;
    assert_eq!(mixed.validate(), Ok(()));
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::with_robot(mixed));
    assert!(matches!(
        robot.set_torques(&JointTorques([40.0, 1.0, 1.0, 1.0])),
        Err(BusError::Encode(_))
    ));
    robot
        .set_torques(&JointTorques([1.0, 40.0, 1.0, 1.0]))
        .unwrap();
}

#[test]
fn an_odrive_axis_powering_up_is_waited_for_then_a_fault_that_says_so() {
    use crate::drives::client::PROCEDURE_TIMEOUT_US;
    use crate::drives::odrive::{AxisState, Cmd, Heartbeat, axis_error};
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::with_robot(odrive_robot()));
    let starting = Heartbeat {
        axis_error: axis_error::INITIALIZING,
        axis_state: AxisState::StartupSequence,
        procedure_result: 0,
        trajectory_done: false,
    };
    let idle = Heartbeat {
        axis_error: 0,
        axis_state: AxisState::Idle,
        ..starting
    };
    let at = |us: u64| Instant::from_ticks(us);
    robot
        .can_mut()
        .push(odrive_frame(2, Cmd::Heartbeat, &starting.emit()));
    robot.poll(at(1_000)).unwrap();
    assert!(matches!(
        robot.read_joint(Joint::HipL),
        Err(BusError::DriveBusy(Joint::HipL))
    ));
    // Its power-up ends: the joint reads, nothing latched.
    robot
        .can_mut()
        .push(odrive_frame(2, Cmd::Heartbeat, &idle.emit()));
    robot.poll(at(5_000_000)).unwrap();
    assert!(robot.read_joint(Joint::HipL).is_ok());
    // One that never ends is a fault once the wait is over, with what to do.
    for us in [6_000_000, 6_000_000 + PROCEDURE_TIMEOUT_US - 1] {
        robot
            .can_mut()
            .push(odrive_frame(2, Cmd::Heartbeat, &starting.emit()));
        robot.poll(at(us)).unwrap();
        assert!(matches!(
            robot.read_joint(Joint::HipL),
            Err(BusError::DriveBusy(_))
        ));
    }
    robot
        .can_mut()
        .push(odrive_frame(2, Cmd::Heartbeat, &starting.emit()));
    robot.poll(at(6_000_000 + PROCEDURE_TIMEOUT_US)).unwrap();
    let e = robot.read_joint(Joint::HipL).unwrap_err();
    assert!(matches!(e, BusError::DriveStuck(Joint::HipL)));
    let text = std::format!("{e}");
    assert!(
        text.contains("odrivetool") && text.contains("startup"),
        "{text}"
    );
}
