//! Tests of the bus client against scripted nodes on an in-memory bus.

extern crate std;

use std::collections::VecDeque;
use std::vec::Vec;

use embedded_can::nb::Can;
use embedded_can::{ExtendedId, Frame, Id, StandardId};

use super::*;
use crate::protocol::segmented::{SEGMENT_PERIOD_US, Sender, TransferStatus};
use crate::protocol::{BoomFeedbackRepr, DriveFeedbackRepr, JointCommand};
use crate::robot::read_sensors;

mod odrive;
mod stops;

#[test]
fn the_switch_test_of_a_drive_frame_names_the_switch_drive() {
    for topology in [Topology::HipsOnly, Topology::HipsAndKnees] {
        for joint in Joint::ALL {
            assert_eq!(
                carries_switch(topology, joint),
                switch_drive(topology, joint.leg()) == joint,
                "{topology:?} {joint:?}"
            );
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct TestError;

impl embedded_can::Error for TestError {
    fn kind(&self) -> embedded_can::ErrorKind {
        embedded_can::ErrorKind::Other
    }
}

/// The other end of the bus, in memory: what the client transmits lands in `sent`; what a
/// test pushes into `inbox` the client receives. `capacity` models the controller's
/// transmit mailboxes (frames not yet on the wire); `wire()` puts them on the wire.
#[derive(Debug, Default)]
struct Loopback {
    inbox: VecDeque<Result<(MemoryFrame, Option<Instant>), TestError>>,
    mailboxes: Vec<MemoryFrame>,
    capacity: usize,
    sent: Vec<MemoryFrame>,
    lost: u32,
}

impl Loopback {
    fn new() -> Self {
        Loopback {
            capacity: 64,
            ..Default::default()
        }
    }

    fn push(&mut self, raw: RawFrame) {
        self.inbox.push_back(Ok((raw.to_can().unwrap(), None)));
    }

    /// A frame the driver says arrived at `at`.
    fn push_arrived(&mut self, raw: RawFrame, at: Instant) {
        self.inbox.push_back(Ok((raw.to_can().unwrap(), Some(at))));
    }

    /// Moves the mailboxes onto the wire and returns what went out, decoded.
    fn wire(&mut self) -> Vec<Message> {
        let out: Vec<MemoryFrame> = self.mailboxes.drain(..).collect();
        self.sent.extend(out.iter().cloned());
        out.iter()
            .map(|f| Message::parse(&RawFrame::from_can(f).unwrap()).unwrap())
            .collect()
    }
}

impl Can for Loopback {
    type Frame = MemoryFrame;
    type Error = TestError;

    fn transmit(&mut self, frame: &MemoryFrame) -> nb::Result<Option<MemoryFrame>, TestError> {
        if self.mailboxes.len() < self.capacity {
            self.mailboxes.push(*frame);
            return Ok(None);
        }
        // Full: replace the lowest-priority pending frame if the new one outranks it.
        let (worst, worst_id) = self
            .mailboxes
            .iter()
            .enumerate()
            .map(|(i, f)| (i, raw_id(f)))
            .max_by_key(|&(_, id)| id)
            .ok_or(nb::Error::WouldBlock)?;
        if raw_id(frame) < worst_id {
            Ok(Some(core::mem::replace(&mut self.mailboxes[worst], *frame)))
        } else {
            Err(nb::Error::WouldBlock)
        }
    }

    fn receive(&mut self) -> nb::Result<MemoryFrame, TestError> {
        self.receive_stamped(Instant::from_ticks(0)).map(|(f, _)| f)
    }
}

impl StampedReceive for Loopback {
    fn receive_stamped(
        &mut self,
        _now: Instant,
    ) -> nb::Result<(MemoryFrame, Option<Instant>), TestError> {
        match self.inbox.pop_front() {
            Some(Ok(f)) => Ok(f),
            Some(Err(e)) => Err(nb::Error::Other(e)),
            None => Err(nb::Error::WouldBlock),
        }
    }

    fn frames_lost(&self) -> u32 {
        self.lost
    }
}

/// The robot's side: drives and boom board answering each COMMAND with fixed readings.
struct Nodes {
    topology: Topology,
    silent: Vec<Joint>,
    cycle: u32,
    contacts: [bool; 2],
}

fn angle_of(joint: Joint) -> f32 {
    0.1 * (joint.index() as f32 + 1.0)
}

fn velocity_of(joint: Joint) -> f32 {
    -0.5 * (joint.index() as f32 + 1.0)
}

const HIP: HipPosition = HipPosition {
    x_m: 1.25,
    z_m: 0.39,
};

impl Nodes {
    fn new(topology: Topology) -> Self {
        Nodes {
            topology,
            silent: Vec::new(),
            cycle: 0,
            contacts: [true, false],
        }
    }

    /// Answers every COMMAND on the wire; returns the commands seen.
    fn answer(&mut self, bus: &mut Loopback) -> Vec<CommandRepr> {
        let mut commands = Vec::new();
        for message in bus.wire() {
            let Message::Command(c) = message else {
                continue;
            };
            commands.push(c);
            for &joint in self.topology.joints() {
                if self.silent.contains(&joint) {
                    continue;
                }
                let leg = joint.leg();
                let feedback = DriveFeedbackRepr::from_state(
                    JointState {
                        angle_rad: angle_of(joint),
                        velocity_rad_s: velocity_of(joint),
                    },
                    switch_drive(self.topology, leg) == joint && self.contacts[leg.index()],
                    false,
                )
                .unwrap();
                bus.push(Message::DriveFeedback { joint, feedback }.emit());
            }
            if self.cycle.is_multiple_of(2) {
                let boom = BoomFeedbackRepr::from_hip(HIP).unwrap();
                bus.push(Message::BoomFeedback(boom).emit());
            }
            self.cycle += 1;
        }
        commands
    }
}

fn at_ms(ms: u64) -> Instant {
    Instant::from_ticks(ms * 1_000)
}

/// One controller tick at `ms`: poll, read, command, and the nodes answer.
fn tick(robot: &mut BusRobot<Loopback>, nodes: &mut Nodes, ms: u64) {
    robot.poll(at_ms(ms)).unwrap();
    robot
        .set_torques(&JointTorques([0.5, -0.5, 0.25, -0.25]))
        .unwrap();
    nodes.answer(robot.can_mut());
}

#[test]
fn readings_are_stamped_with_their_arrival_and_a_wait_in_the_queue_ages_them() {
    // Feedback of the hip that arrived at 3 ms, read after a 40 ms stall: it is 40 ms
    // old, and the safety gate's 5 ms stale check sees it so; a frame the driver cannot
    // stamp counts as arrived at the poll; a stamp from the future counts as now.
    let feedback = |angle_rad| {
        let state = JointState {
            angle_rad,
            velocity_rad_s: 0.0,
        };
        Message::DriveFeedback {
            joint: Joint::HipR,
            feedback: DriveFeedbackRepr::from_state(state, false, false).unwrap(),
        }
        .emit()
    };
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    robot.can_mut().push_arrived(feedback(0.1), at_ms(3));
    robot.can_mut().push(feedback(0.2));
    robot.poll(at_ms(43)).unwrap();
    // The newest frame wins; it had no stamp: the poll's time.
    let s = robot.read_joint(Joint::HipR).unwrap();
    assert_eq!(s.stamp, at_ms(43));
    robot.can_mut().push_arrived(feedback(0.3), at_ms(3));
    robot.poll(at_ms(44)).unwrap();
    let s = robot.read_joint(Joint::HipR).unwrap();
    assert_eq!(s.stamp, at_ms(3));
    assert_eq!(
        at_ms(44)
            .checked_duration_since(s.stamp)
            .unwrap()
            .as_ticks(),
        41_000
    );
    robot.can_mut().push_arrived(feedback(0.4), at_ms(99));
    robot.poll(at_ms(45)).unwrap();
    assert_eq!(robot.read_joint(Joint::HipR).unwrap().stamp, at_ms(45));
    // On a simulated clock the caller says when everything drained arrived.
    robot.can_mut().push_arrived(feedback(0.5), at_ms(3));
    robot.poll_arrived(at_ms(47), at_ms(46)).unwrap();
    assert_eq!(robot.read_joint(Joint::HipR).unwrap().stamp, at_ms(46));
    // An unstamped driver, wrapped: the poll's time.
    let mut robot = BusRobot::new(Unstamped(Loopback::new()), BusConfig::default());
    robot.can_mut().0.push(feedback(0.1));
    robot.poll(at_ms(8)).unwrap();
    assert_eq!(robot.read_joint(Joint::HipR).unwrap().stamp, at_ms(8));
}

#[test]
fn readings_arrive_with_the_poll_time_and_the_values_sent() {
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    let mut nodes = Nodes::new(Topology::HipsAndKnees);
    for ms in 0..4 {
        tick(&mut robot, &mut nodes, ms);
    }
    robot.poll(at_ms(4)).unwrap();
    let s = read_sensors(&mut robot).unwrap();
    assert_eq!(s.now, at_ms(4));
    for joint in Joint::ALL {
        let sample = s.joints[joint.index()];
        assert_eq!(sample.stamp, at_ms(4), "{joint:?}");
        // Within half a step of the wire's resolution.
        assert!((sample.value.angle_rad - angle_of(joint)).abs() <= 0.5e-4 + 1e-6);
        assert!((sample.value.velocity_rad_s - velocity_of(joint)).abs() <= 0.5e-2 + 1e-6);
    }
    assert!(s.contacts[0].value && !s.contacts[1].value);
    assert_eq!(s.contacts[0].stamp, at_ms(4));
    // The boom answers every second COMMAND: its last answer was to the one sent at 2 ms.
    assert_eq!(s.hip.stamp, at_ms(3));
    assert!((s.hip.value.x_m - HIP.x_m).abs() < 1e-5 && (s.hip.value.z_m - HIP.z_m).abs() < 1e-4);
    assert_eq!(robot.stats().malformed, 0);
}

#[test]
fn a_silent_drive_leaves_a_stale_stamp_and_the_others_stay_fresh() {
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    let mut nodes = Nodes::new(Topology::HipsAndKnees);
    for ms in 0..5 {
        tick(&mut robot, &mut nodes, ms);
    }
    nodes.silent.push(Joint::KneeR);
    for ms in 5..20 {
        tick(&mut robot, &mut nodes, ms);
    }
    robot.poll(at_ms(20)).unwrap();
    let s = read_sensors(&mut robot).unwrap();
    // The last KneeR answer was to the COMMAND of 4 ms, drained at 5 ms.
    assert_eq!(s.joints[Joint::KneeR.index()].stamp, at_ms(5));
    // The right foot's switch is on the KneeR drive: stale with it.
    assert_eq!(s.contacts[Leg::Right.index()].stamp, at_ms(5));
    assert_eq!(s.contacts[Leg::Left.index()].stamp, at_ms(20));
    for joint in [Joint::HipL, Joint::KneeL, Joint::HipR] {
        assert_eq!(s.joints[joint.index()].stamp, at_ms(20));
    }
    // The gate's stale test (firmware SafetyConfig: 5 ms) trips on KneeR only.
    let stale_after = Duration::from_ticks(5_000);
    let age = |st: Instant| s.now.checked_duration_since(st).unwrap();
    assert!(age(s.joints[Joint::KneeR.index()].stamp) > stale_after);
    assert!(age(s.joints[Joint::HipR.index()].stamp) <= stale_after);
}

#[test]
fn malformed_frames_are_counted_and_ignored() {
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    let mut nodes = Nodes::new(Topology::HipsAndKnees);
    tick(&mut robot, &mut nodes, 0);
    let bus = robot.can_mut();
    // Unknown id, short COMMAND-range feedback, angle beyond π, an extended id, a remote
    // frame, and a heartbeat with an unknown state.
    bus.push(RawFrame::from_parts(0x123, &[1, 2, 3]).unwrap());
    bus.push(RawFrame::from_parts(0x020, &[0, 0, 0]).unwrap());
    bus.push(RawFrame::from_parts(0x021, &[0xFF, 0x7F, 0, 0]).unwrap());
    bus.inbox.push_back(Ok((
        MemoryFrame::new(ExtendedId::new(0x020).unwrap(), &[0, 0, 0, 0]).unwrap(),
        None,
    )));
    bus.inbox.push_back(Ok((
        MemoryFrame::new_remote(StandardId::new(0x020).unwrap(), 4).unwrap(),
        None,
    )));
    bus.push(RawFrame::from_parts(0x702, &[9, 0, 0, 0]).unwrap());
    robot.poll(at_ms(1)).unwrap();
    let stats = *robot.stats();
    assert_eq!(stats.malformed, 6);
    assert_eq!(stats.frames_received, 4 + 1 + 6);
    assert_eq!(
        stats.last_malformed,
        Some(protocol::Error::OutOfRange {
            signal: "State",
            raw: 9
        })
    );
    // The valid readings of the cycle are still there, unharmed.
    let s = read_sensors(&mut robot).unwrap();
    assert!((s.joint(Joint::KneeL).angle_rad - angle_of(Joint::KneeL)).abs() < 1e-4);
    assert!(robot.heartbeat(Node::Drive(Joint::HipL)).is_none());
}

#[test]
fn a_footfall_only_client_says_which_joint_it_cannot_run() {
    use crate::drives::description::{Drive, JointDrive, RobotBus};
    let mut robot = RobotBus::builtin(Topology::HipsAndKnees);
    robot.joints[Joint::HipR.index()] = JointDrive {
        drive: Drive::ODrive { node_id: 4 },
        ..JointDrive::FOOTFALL
    };
    assert_eq!(robot.validate(), Ok(()));
    let now = Instant::from_ticks(1_000);
    let mut c = BusRobot::footfall_only(Loopback::new(), BusConfig::with_robot(robot), []);
    assert!(matches!(
        c.poll(now),
        Err(BusError::DriveKindUnsupported(Joint::HipR))
    ));
    // The same robot with the drives that run it, and Footfall's own robot with neither:
    // no error.
    let mut c = BusRobot::new(Loopback::new(), BusConfig::with_robot(robot));
    assert!(c.poll(now).is_ok());
    let mut c = BusRobot::footfall_only(Loopback::new(), BusConfig::default(), []);
    assert!(c.poll(now).is_ok());
}

#[test]
fn set_torques_sends_one_packed_command() {
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    robot
        .set_torques(&JointTorques([1.5, -2.25, 0.001, 8.9]))
        .unwrap();
    let sent = robot.can_mut().wire();
    assert_eq!(sent.len(), 1);
    let frame = &robot.can().sent[0];
    assert_eq!(frame.id(), Id::Standard(StandardId::new(0x010).unwrap()));
    // Little-endian i16 in mN·m, decoded by hand.
    let torque = |i: usize| i16::from_le_bytes([frame.data()[2 * i], frame.data()[2 * i + 1]]);
    assert_eq!(
        [torque(0), torque(1), torque(2), torque(3)],
        [1_500, -2_250, 1, 8_900]
    );
}

#[test]
fn the_three_link_robot_turns_the_knees_off_and_reads_contacts_from_the_hips() {
    let config = BusConfig::new(Topology::HipsOnly);
    let mut robot = BusRobot::new(Loopback::new(), config);
    let mut nodes = Nodes::new(Topology::HipsOnly);
    nodes.contacts = [false, true];
    robot
        .set_torques(&JointTorques([1.0, 5.0, 2.0, 5.0]))
        .unwrap();
    let commands = nodes.answer(robot.can_mut());
    assert_eq!(commands[0].joint(Joint::KneeL), JointCommand::Off);
    assert_eq!(commands[0].joint(Joint::KneeR), JointCommand::Off);
    robot.poll(at_ms(1)).unwrap();
    let s = read_sensors(&mut robot).unwrap();
    assert!(!s.contact(Leg::Left) && s.contact(Leg::Right));
    assert_eq!(s.contacts[1].stamp, at_ms(1));
    assert_eq!(
        robot.read_joint(Joint::KneeL).unwrap_err().kind(),
        ErrorKind::Unsupported
    );
}

#[test]
fn an_unencodable_torque_sends_torque_off_and_fails() {
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    let err = robot
        .set_torques(&JointTorques([0.0, f32::NAN, 0.0, 0.0]))
        .unwrap_err();
    assert_eq!(err.kind(), ErrorKind::OutOfRange);
    let err = robot
        .set_torques(&JointTorques([40.0, 0.0, 0.0, 0.0]))
        .unwrap_err();
    assert_eq!(err.kind(), ErrorKind::OutOfRange);
    let sent = robot.can_mut().wire();
    assert_eq!(
        sent,
        [
            Message::Command(CommandRepr::TORQUE_OFF),
            Message::Command(CommandRepr::TORQUE_OFF)
        ]
    );
}

#[test]
fn a_policy_blob_sent_over_the_bus_is_received_whole() {
    let blob: Vec<u8> = (0..200u32).map(|i| (i * 7 + 3) as u8).collect();
    let mut robot = BusRobot::with_blob_storage(Loopback::new(), BusConfig::default(), [0u8; 256]);
    let mut sender = Sender::new(BlobKind::LearnedState, &blob).unwrap();
    let mut statuses = Vec::new();
    let mut t_us = 0u64;
    let period = u64::from(SEGMENT_PERIOD_US);
    loop {
        if let Some(frame) = sender.next() {
            robot.can_mut().push(frame);
        }
        robot.poll(Instant::from_ticks(t_us)).unwrap();
        for m in robot.can_mut().wire() {
            if let Message::BlobStatus(s) = m {
                statuses.push((t_us, s.status));
            }
        }
        if statuses.iter().any(|s| s.1 == TransferStatus::Complete) || t_us > 2_000_000 {
            break;
        }
        t_us += period;
    }
    assert_eq!(robot.blob(), Some((BlobKind::LearnedState, &blob[..])));
    assert_eq!(statuses[0], (0, TransferStatus::Ready));
    assert_eq!(statuses.last().unwrap().1, TransferStatus::Complete);
    // 1 + ⌈200/7⌉ = 30 segments at 10 ms: complete at 290 ms, reported then (the last
    // status was ≥ 100 ms before).
    assert_eq!(statuses.last().unwrap().0, 290_000);
    // No status less than 100 ms after the previous one.
    for pair in statuses.windows(2) {
        assert!(pair[1].0 - pair[0].0 >= u64::from(STATUS_MIN_INTERVAL_US));
    }
}

#[test]
fn without_storage_a_transfer_is_refused() {
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    let mut sender = Sender::new(BlobKind::LearnedState, &[1, 2, 3]).unwrap();
    robot.can_mut().push(sender.next().unwrap());
    robot.poll(at_ms(0)).unwrap();
    let refused = robot.can_mut().wire().into_iter().any(|m| {
            matches!(m, Message::BlobStatus(s)
                if s.status == TransferStatus::Failed(crate::protocol::segmented::TransferError::TooLarge))
        });
    assert!(refused);
}

#[test]
fn a_receive_error_is_reported_and_the_frames_after_it_still_processed() {
    let mut robot = BusRobot::new(Loopback::new(), BusConfig::default());
    let feedback = DriveFeedbackRepr::from_state(JointState::default(), false, false).unwrap();
    let bus = robot.can_mut();
    bus.inbox.push_back(Err(TestError));
    bus.push(
        Message::DriveFeedback {
            joint: Joint::HipL,
            feedback,
        }
        .emit(),
    );
    let err = robot.poll(at_ms(3)).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Bus);
    assert_eq!(robot.stats().receive_errors, 1);
    assert_eq!(robot.read_joint(Joint::HipL).unwrap().stamp, at_ms(3));
}

#[test]
fn a_frame_displaced_from_the_mailboxes_is_sent_at_the_next_poll() {
    let mut bus = Loopback::new();
    bus.capacity = 1;
    let mut robot = BusRobot::new(bus, BusConfig::default());
    // The heartbeat takes the only mailbox; the COMMAND outranks it and displaces it.
    robot.poll(at_ms(0)).unwrap();
    robot.set_torques(&JointTorques::ZERO).unwrap();
    let first = robot.can_mut().wire();
    assert!(matches!(first[..], [Message::Command(_)]));
    robot.poll(at_ms(1)).unwrap();
    let second = robot.can_mut().wire();
    assert!(matches!(second[..], [Message::Heartbeat { .. }]));
    assert_eq!(robot.stats().transmit_dropped, 0);
}

#[test]
fn a_full_transmit_queue_is_a_bus_error() {
    let mut bus = Loopback::new();
    bus.capacity = 1;
    let mut robot = BusRobot::new(bus, BusConfig::default());
    robot.set_torques(&JointTorques::ZERO).unwrap();
    // Same identifier: nothing to displace.
    let err = robot.set_torques(&JointTorques::ZERO).unwrap_err();
    assert_eq!(err, BusError::TransmitBusy);
    assert_eq!(err.kind(), ErrorKind::Bus);
}
