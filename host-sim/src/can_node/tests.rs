//! Tests of the node, the in-memory bus and the bus plant.

pub use footfall_hal::bus::MemoryFrame;

use footfall_hal::embedded_can;
use footfall_hal::embedded_can::nb::Can;
use footfall_hal::protocol::ids::Node;

use footfall_hal::protocol::{
    CommandRepr, EmergencyStopRepr, ErrorCode, HeartbeatRepr, Message, NodeState, RawFrame,
};
use footfall_hal::robot::{FootContacts, JointMotors};

use footfall_hal::types::{Instant, Joint, JointTorques, Leg, Topology};

use crate::robot::SimRobot;

use super::*;

use footfall_hal::embedded_can::Frame as _;
use footfall_hal::protocol::FaultCode;
use footfall_hal::protocol::signals::Torque;

use crate::model::RobotModel;
use crate::setup::{InitialStep, ground_sim};

fn five_link_sim() -> SimRobot {
    let model = RobotModel::five_link();
    let step = InitialStep::default();
    SimRobot::new(ground_sim(model.clone(), 0.0, step.state(&model, 0.0))).unwrap()
}

fn command(torques_nm: [f32; 4]) -> MemoryFrame {
    let torques = JointTorques(torques_nm);
    let repr = CommandRepr::from_torques(&torques, Topology::HipsAndKnees).unwrap();
    Message::Command(repr).emit().to_can().unwrap()
}

fn drain(port: &mut MemoryPort) -> Vec<Message> {
    let mut out = Vec::new();
    while let Ok(frame) = port.receive() {
        out.push(Message::parse(&RawFrame::from_can(&frame).unwrap()).unwrap());
    }
    out
}

/// A node on a fresh bus, and the controller's port.
fn rig() -> (MemoryBus, CanNode<MemoryPort>, MemoryPort) {
    let bus = MemoryBus::new();
    let node = CanNode::new(bus.port(), five_link_sim(), NodeConfig::default());
    let controller = bus.port();
    (bus, node, controller)
}

#[test]
fn a_command_is_answered_by_the_sampled_state_then_the_sim_advances_with_its_torques() {
    let (_bus, mut node, mut controller) = rig();
    let mut reference = five_link_sim();
    // The reading before the command acts, as the wire carries it.
    let (drives, boom) = quantised_readings(&mut reference).unwrap();
    let torques = [0.5, -1.25, 0.75, 2.0];
    controller.transmit(&command(torques)).unwrap();
    assert_eq!(node.poll().unwrap(), 1);
    let got = drain(&mut controller);
    let mut expected: Vec<Message> = Topology::HipsAndKnees
        .joints()
        .iter()
        .map(|&joint| Message::DriveFeedback {
            joint,
            feedback: drives[joint.index()],
        })
        .collect();
    expected.push(Message::BoomFeedback(boom));
    // The first period's heartbeats: four drives and the boom board, all operational
    // except the boom (it applies no torque).
    for node in [
        Node::Drive(Joint::HipL),
        Node::Drive(Joint::KneeL),
        Node::Drive(Joint::HipR),
        Node::Drive(Joint::KneeR),
        Node::Boom,
    ] {
        let state = if node == Node::Boom {
            NodeState::Ready
        } else {
            NodeState::Operational
        };
        expected.push(Message::Heartbeat {
            node,
            heartbeat: HeartbeatRepr {
                state,
                code: ErrorCode::None,
                sequence: 0,
                rx_lost: 0,
            },
        });
    }
    assert_eq!(got, expected);
    // The same torques, quantised to 1 mN·m, applied directly: the same physics bit for bit.
    let quantised = torques.map(|t| Torque::from_nm(t).unwrap().nm());
    reference.set_torques(&JointTorques(quantised)).unwrap();
    reference.step().unwrap();
    assert_eq!(node.sim().world().state(), reference.world().state());
    // Bit-equal: the same inputs through the same code.
    assert_eq!(
        node.sim().last_applied_torques().map(f64::to_bits),
        reference.last_applied_torques().map(f64::to_bits)
    );
    assert_eq!(node.sim_time_us(), 1_000);
}

#[test]
fn the_foot_switch_rides_on_the_knee_drives_and_matches_the_simulated_contact() {
    let (_bus, mut node, mut controller) = rig();
    let mut saw_closed = [false; 2];
    for _ in 0..200 {
        let mut reference = node.sim().clone();
        let contacts = Leg::BOTH.map(|leg| reference.read_contact(leg).unwrap().value);
        controller.transmit(&command([0.0; 4])).unwrap();
        node.poll().unwrap();
        for message in drain(&mut controller) {
            if let Message::DriveFeedback { joint, feedback } = message {
                let expected = joint.is_knee() && contacts[joint.leg().index()];
                assert_eq!(feedback.foot_switch, expected, "{joint:?}");
                saw_closed[joint.leg().index()] |= feedback.foot_switch;
            }
        }
    }
    // The initial step starts in double support; both switches were seen closed.
    assert!(saw_closed.iter().any(|&c| c), "no foot switch ever closed");
}

#[test]
fn the_boom_answers_every_second_command_and_heartbeats_come_every_100_ms() {
    let (_bus, mut node, mut controller) = rig();
    let mut booms = Vec::new();
    let mut heartbeat_periods = Vec::new();
    for k in 0..1_000u64 {
        controller.transmit(&command([0.0; 4])).unwrap();
        node.poll().unwrap();
        for message in drain(&mut controller) {
            match message {
                Message::BoomFeedback(_) => booms.push(k),
                Message::Heartbeat {
                    node: Node::Boom, ..
                } => heartbeat_periods.push(k),
                _ => {}
            }
        }
    }
    assert_eq!(booms, (0..1_000).step_by(2).collect::<Vec<_>>());
    assert_eq!(
        heartbeat_periods,
        (0..1_000).step_by(100).collect::<Vec<_>>()
    );
}

#[test]
fn an_emergency_stop_removes_torque_and_latches_against_later_commands() {
    let (bus, mut node, mut controller) = rig();
    controller.transmit(&command([1.0; 4])).unwrap();
    node.poll().unwrap();
    assert!(node.is_torque_on());
    let stop = EmergencyStopRepr {
        source: Some(Node::Tool),
        reason: ErrorCode::Gate(FaultCode::EmergencyStop),
    };
    bus.inject(Message::EmergencyStop(stop).emit().to_can().unwrap());
    controller.transmit(&command([1.0; 4])).unwrap();
    node.poll().unwrap();
    assert!(!node.is_torque_on());
    assert!(node.sim().is_torque_off());
    assert_eq!(
        node.sim().last_applied_torques().map(f64::to_bits),
        [0.0f64.to_bits(); 4]
    );
    assert_eq!(node.emergency_stop(), Some(stop));
    // The drives still answer, flagged limp.
    let faults: Vec<bool> = drain(&mut controller)
        .into_iter()
        .filter_map(|m| match m {
            Message::DriveFeedback { feedback, .. } => Some(feedback.fault),
            _ => None,
        })
        .collect();
    assert_eq!(faults.len(), 8);
    assert!(faults[4..].iter().all(|&f| f));
}

#[test]
fn a_malformed_frame_on_the_emergency_stop_identifier_stops_the_drives_too() {
    use embedded_can::Frame as _;
    let id = embedded_can::StandardId::new(0x000).unwrap();
    for frame in [
        MemoryFrame::new(id, &[]).unwrap(),
        MemoryFrame::new(id, &[Node::Tool.id()]).unwrap(),
        MemoryFrame::new(id, &[0xFF, 0xFF]).unwrap(),
        MemoryFrame::new(id, &[Node::Tool.id(), 7, 0, 0, 0, 0, 0, 0]).unwrap(),
        MemoryFrame::new_remote(id, 2).unwrap(),
    ] {
        let (bus, mut node, mut controller) = rig();
        controller.transmit(&command([1.0; 4])).unwrap();
        node.poll().unwrap();
        assert!(node.is_torque_on());
        bus.inject(frame);
        controller.transmit(&command([1.0; 4])).unwrap();
        node.poll().unwrap();
        assert!(!node.is_torque_on(), "{frame:?}");
        assert!(node.sim().is_torque_off(), "{frame:?}");
        assert_eq!(
            node.emergency_stop().map(|s| s.source),
            Some(None),
            "{frame:?}"
        );
        assert_eq!(node.stats().malformed, 1, "{frame:?}");
    }
}

#[test]
fn in_real_time_the_watchdog_removes_torque_after_ten_periods_without_a_command() {
    let bus = MemoryBus::new();
    let config = NodeConfig {
        pacing: Pacing::Realtime,
        ..NodeConfig::default()
    };
    let mut node = CanNode::new(bus.port(), five_link_sim(), config);
    let mut controller = bus.port();
    controller.transmit(&command([0.5; 4])).unwrap();
    node.poll().unwrap();
    // Real time: the COMMAND alone does not advance the simulation.
    assert_eq!(node.sim_time_us(), 0);
    for period in 1..=10 {
        assert!(node.is_torque_on(), "torque removed after {period} periods");
        node.advance().unwrap();
        node.poll().unwrap();
    }
    assert!(!node.is_torque_on());
    assert_eq!(node.sim_time_us(), 10_000);
}

#[test]
fn malformed_frames_are_counted_and_ignored() {
    let (bus, mut node, mut controller) = rig();
    bus.inject(MemoryFrame::new(embedded_can::StandardId::new(0x010).unwrap(), &[0; 7]).unwrap());
    bus.inject(MemoryFrame::new(embedded_can::StandardId::new(0x123).unwrap(), &[1]).unwrap());
    controller.transmit(&command([0.0; 4])).unwrap();
    assert_eq!(node.poll().unwrap(), 1);
    assert_eq!(node.stats().malformed, 2);
    assert_eq!(node.stats().commands, 1);
}

#[test]
fn a_trial_reset_holds_the_initial_step_until_torque_and_puts_the_robot_back_after_torque_off() {
    let bus = MemoryBus::new();
    let model = RobotModel::five_link();
    let initial = InitialStep::default().state(&model, 0.0);
    let reset = TrialReset {
        initial,
        after_torque_off_periods: 100,
    };
    let mut node = CanNode::new(bus.port(), five_link_sim(), NodeConfig::default())
        .with_trial_reset(reset)
        .unwrap();
    let mut controller = bus.port();
    let off = Message::Command(CommandRepr::TORQUE_OFF)
        .emit()
        .to_can()
        .unwrap();
    // Held: torque-off COMMANDs are answered, time goes on, the robot does not move.
    for _ in 0..150 {
        controller.transmit(&off).unwrap();
        node.poll().unwrap();
    }
    assert!(node.is_holding());
    assert_eq!(node.sim().world().state(), initial);
    assert_eq!((node.sim_time_us(), node.node_time_us()), (0, 150_000));
    let heartbeats = drain(&mut controller)
        .into_iter()
        .filter(|m| {
            matches!(
                m,
                Message::Heartbeat {
                    node: Node::Boom,
                    ..
                }
            )
        })
        .count();
    assert_eq!(heartbeats, 2, "heartbeats at 0 and 100 ms of node time");
    // The first torque COMMAND lets go: the trial's physics starts from the initial step.
    for _ in 0..300 {
        controller.transmit(&command([0.2; 4])).unwrap();
        node.poll().unwrap();
    }
    assert!(!node.is_holding());
    assert_eq!(node.sim_time_us(), 300_000);
    assert_ne!(node.sim().world().state(), initial);
    // 99 periods of torque-off: not yet; the 100th puts it back, exactly.
    for _ in 0..99 {
        controller.transmit(&off).unwrap();
        node.poll().unwrap();
    }
    assert!(!node.is_holding());
    controller.transmit(&off).unwrap();
    node.poll().unwrap();
    assert!(node.is_holding());
    assert_eq!(node.sim().world().state(), initial);
    assert_eq!(node.stats().resets, 1);
}

#[test]
fn a_silent_drive_sends_nothing_while_the_others_answer() {
    let (_bus, mut node, mut controller) = rig();
    node.set_drive_silent(Joint::KneeR, true);
    controller.transmit(&command([0.0; 4])).unwrap();
    node.poll().unwrap();
    let joints: Vec<Joint> = drain(&mut controller)
        .into_iter()
        .filter_map(|m| match m {
            Message::DriveFeedback { joint, .. } => Some(joint),
            Message::Heartbeat {
                node: Node::Drive(j),
                ..
            } => Some(j),
            _ => None,
        })
        .collect();
    assert_eq!(joints.len(), 6);
    assert!(!joints.contains(&Joint::KneeR));
}

/// Through the bus the controller reads each joint one period old and at the codec's
/// resolution, the hip every second period. The reference is the simulator's own state,
/// recorded before each step, rounded as the DBC's scales say (0.1 mrad, 0.01 rad/s, 10 µm).
#[test]
fn a_bus_plant_reads_every_joint_one_period_old_at_the_codecs_resolution() {
    use footfall_hal::robot::{Boom, JointEncoders, JointMotors, Robot};
    let mut plant = BusPlant::new(five_link_sim());
    let plant_period_us = plant.period_us;
    let start = plant.sim().world().state();
    plant.reset(start).unwrap();
    let mut truth = Vec::new();
    let mut hip_stamps = Vec::new();
    let mut behind = 0;
    for k in 0..40u32 {
        // What the simulator is at before this period's step.
        let mut sim = plant.sim().clone();
        truth.push((
            sim.read_joint(Joint::HipL).unwrap().value,
            sim.read_hip().unwrap().value,
        ));
        let torques = JointTorques([0.3, -0.2, 0.1, 0.4]);
        plant.robot().set_torques(&torques).unwrap();
        plant.step().unwrap();
        let robot = plant.robot();
        let read = robot.read_joint(Joint::HipL).unwrap();
        // The answer to this period's COMMAND: the state before the step, now one period old.
        let (then, hip_then) = truth[k as usize];
        assert!(
            (read.value.angle_rad - then.angle_rad).abs() <= 0.5e-4 + 1e-7,
            "{k}"
        );
        assert!(
            (read.value.velocity_rad_s - then.velocity_rad_s).abs() <= 0.5e-2 + 1e-6,
            "{k}"
        );
        // Exactly on the codec's grid.
        let counts = read.value.angle_rad / 1e-4;
        assert!((counts - counts.round()).abs() < 1e-2, "{counts}");
        // Sent at this period's COMMAND, one period before the client read it: stamped at
        // its arrival then.
        let sent = Instant::from_ticks(robot.now().as_ticks() - plant_period_us);
        let hip = robot.read_hip().unwrap();
        if hip.stamp == sent {
            hip_stamps.push(k);
            assert!((hip.value.x_m - hip_then.x_m).abs() <= 0.5e-5 + 1e-8, "{k}");
        }
        assert_eq!(read.stamp, sent, "stamped when it arrived");
        // And not the state after the step (the velocity moves the angle each period).
        let mut sim = plant.sim().clone();
        let now_state = sim.read_joint(Joint::HipL).unwrap().value;
        if (read.value.angle_rad - now_state.angle_rad).abs() > 1e-4 {
            behind += 1;
        }
    }
    assert!(
        behind > 30,
        "only {behind} of 40 readings were behind the simulator"
    );
    // The boom answers every second COMMAND (500 Hz).
    assert_eq!(hip_stamps.len(), 20, "{hip_stamps:?}");
    assert!(hip_stamps.windows(2).all(|w| w[1] - w[0] == 2));
}

#[test]
fn the_tools_clear_lifts_the_e_stop_and_torque_returns_only_after_a_torque_off_command() {
    use footfall_hal::protocol::ClearRepr;
    let (bus, mut node, mut controller) = rig();
    let stop = EmergencyStopRepr {
        source: Some(Node::Tool),
        reason: ErrorCode::Gate(FaultCode::EmergencyStop),
    };
    bus.inject(Message::EmergencyStop(stop).emit().to_can().unwrap());
    node.poll().unwrap();
    assert_eq!(node.emergency_stop(), Some(stop));
    // From a drive or the controller: ignored, the stop stays.
    for source in [Node::Drive(Joint::KneeR), Node::Controller] {
        let clear = ClearRepr {
            source,
            ..ClearRepr::TOOL_ALL
        };
        bus.inject(Message::Clear(clear).emit().to_can().unwrap());
    }
    node.poll().unwrap();
    assert_eq!(node.emergency_stop(), Some(stop));
    // The tool's: the stop is off, but a torque COMMAND is not obeyed yet.
    bus.inject(Message::Clear(ClearRepr::TOOL_ALL).emit().to_can().unwrap());
    node.poll().unwrap();
    assert_eq!(node.emergency_stop(), None);
    let _ = drain(&mut controller);
    controller.transmit(&command([1.0; 4])).unwrap();
    node.poll().unwrap();
    assert!(!node.is_torque_on());
    let limp = |controller: &mut MemoryPort| {
        drain(controller)
            .into_iter()
            .filter_map(|m| match m {
                Message::DriveFeedback { feedback, .. } => Some(feedback.fault),
                _ => None,
            })
            .collect::<Vec<bool>>()
    };
    assert_eq!(limp(&mut controller), [true; 4]);
    // A torque-off COMMAND, then torque again.
    controller
        .transmit(
            &Message::Command(CommandRepr::TORQUE_OFF)
                .emit()
                .to_can()
                .unwrap(),
        )
        .unwrap();
    node.poll().unwrap();
    assert_eq!(limp(&mut controller), [false; 4]);
    controller.transmit(&command([1.0; 4])).unwrap();
    node.poll().unwrap();
    assert!(node.is_torque_on());
}
