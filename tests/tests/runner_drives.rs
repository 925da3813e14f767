//! The Linux runner on ODrive axes and MIT actuators, over the in-memory bus: the
//! runner code of `footfall-controller --bus FILE` and the node code of `footfall-sim can-node
//! --bus FILE`, on one `MemoryBus` per bus of the file, each side's buses joined by
//! `footfall_hal::drives::routed::Routed` as the programs join their sockets
//! (`hil_drives.rs` is the same over vcan).
//!
//! References: the same policy walks 50 steps on these drives in process (`drives_walk.rs`);
//! the frames on each wire for where the routing put them; the ODrive and MIT state machines
//! for what an e-stop does to drives that do not hear Footfall's e-stop frame.

mod runner_rig;

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use footfall_controller::runner::{Limits, Placement, Runner, RunnerConfig, TrialOutcome};
use footfall_firmware::profile::Profile;
use footfall_hal::drives::description::{Drive, RobotBus};
use footfall_hal::drives::file::RobotBusDescription;
use footfall_hal::drives::odrive::{self, AxisState};
use footfall_hal::drives::routed::Routed;
use footfall_hal::protocol::RawFrame;
use footfall_hal::protocol::ids::Role;
use footfall_sim::can_node::drives::ESTOP_REQUESTED;
use footfall_sim::can_node::{CanNode, MemoryBus, MemoryPort};

use runner_rig::*;

fn description(file: &str) -> RobotBus {
    let path = format!("{}/../docs/robot-bus/{file}", env!("CARGO_MANIFEST_DIR"));
    RobotBusDescription::read(std::path::Path::new(&path))
        .unwrap_or_else(|e| panic!("{file}: {e}"))
        .robot
}

// The learning profile and the board's default policy, as `footfall-controller --bus FILE
// --policy policy-1.fflp --lockstep` has them.
fn config(limits: Limits) -> (RunnerConfig, Placement) {
    let mut config = RunnerConfig::of_profile(Profile::learning());
    config.pacing = footfall_controller::runner::Pacing::Lockstep {
        feedback_timeout: Duration::from_secs(5),
    };
    config.limits = limits;
    let mut placement = Placement::policy_only(&config.learner).unwrap();
    placement
        .load(
            include_bytes!("../../firmware/boards/nucleo-f446re/policy/default.fflp"),
            config.fingerprint(),
        )
        .unwrap();
    (config, placement)
}

fn node_of(robot: RobotBus, ports: Vec<MemoryPort>) -> CanNode<Routed<MemoryPort>> {
    drives_node(Routed::new(ports, robot, Role::Node).unwrap(), robot)
}

fn walk(file: &str) {
    let robot = description(file);
    let buses: Vec<MemoryBus> = (0..robot.buses).map(|_| MemoryBus::new()).collect();
    let node = NodeThread::spawn(
        node_of(robot, buses.iter().map(MemoryBus::port).collect()),
        |_| {},
    );
    let can = Routed::new(buses.iter().map(MemoryBus::port), robot, Role::Controller).unwrap();
    let (config, placement) = config(Limits::trials(1));
    let mut runner = Runner::with_robot_bus(can, config, placement, robot);
    let report = runner.run(&AtomicBool::new(false), |_, _| {}).unwrap();
    let node = node.finish();
    let trial = report.trials[0];
    assert_eq!(
        (trial.outcome, trial.steps),
        (TrialOutcome::Success, 50),
        "{file}"
    );
    assert_eq!(report.feedback_timeouts, 0, "{file}");
    assert_eq!(report.bus.malformed, 0, "{file}");
    assert_eq!(node.stats().malformed, 0, "{file}");
    assert!(
        node.sim().world().state().q[0] > WALKED_50_STEPS_M,
        "{file}"
    );
    // Every frame of a drive on its own bus, and no COMMAND (no joint has a Footfall drive).
    for (i, bus) in buses.iter().enumerate() {
        let log: Vec<RawFrame> = bus
            .take_log()
            .iter()
            .map(|f| RawFrame::from_can(f).unwrap())
            .collect();
        assert!(
            log.iter().all(|f| command_of(f).is_none()),
            "{file}: a COMMAND on bus {i}"
        );
        for (joint, d) in robot.present() {
            let ids = |f: &RawFrame| match d.drive {
                Drive::ODrive { node_id } => f.raw_id() >> 5 == u16::from(node_id),
                Drive::Mit {
                    drive_id, reply_id, ..
                } => {
                    f.raw_id() == drive_id
                        || (f.raw_id() == reply_id && f.data()[0] == drive_id as u8)
                }
                Drive::Footfall => false,
            };
            let n = log.iter().filter(|f| ids(f)).count();
            if usize::from(d.bus) == i {
                assert!(
                    n > 20_000,
                    "{file}: {joint:?} has {n} frames on its bus {i}"
                );
            } else {
                assert_eq!(n, 0, "{file}: {joint:?}'s frames on bus {i}, not its own");
            }
        }
    }
}

#[test]
fn the_runner_walks_the_learned_policy_50_steps_on_odrive_axes() {
    walk("odrive.toml");
}

#[test]
fn the_runner_walks_the_learned_policy_50_steps_on_mit_actuators() {
    walk("mit.toml");
}

#[test]
fn the_runner_walks_the_learned_policy_50_steps_on_two_buses() {
    walk("odrive-two-buses.toml");
}

#[test]
fn an_e_stop_from_the_boom_board_stops_odrive_axes_that_do_not_hear_it() {
    let robot = description("odrive.toml");
    let bus = MemoryBus::new();
    let stop_at = 3_000;
    let node = NodeThread::spawn(node_of(robot, vec![bus.port()]), move |node| {
        if node.stats().periods == stop_at {
            // The boom board's stop button: Footfall's e-stop frame, from the boom.
            let frame = RawFrame::from_parts(0x000, &[6, 0x10]).unwrap();
            let _ = footfall_hal::embedded_can::nb::Can::transmit(
                node.can_mut(),
                &frame.to_can().unwrap(),
            );
        }
    });
    let can = Routed::new([bus.port()], robot, Role::Controller).unwrap();
    let (config, placement) = config(Limits {
        cycles: Some(4_000),
        ..Limits::trials(1)
    });
    let mut runner = Runner::with_robot_bus(can, config, placement, robot);
    let report = runner.run(&AtomicBool::new(false), |_, _| {}).unwrap();
    let mut node = node.finish();
    // What was still on its way to the node when it stopped.
    while node.poll().unwrap() > 0 {}
    assert!(report.emergency_stop, "the runner latched the stop");
    // Each axis was sent ODrive's Estop, and latched it as an ODrive does: idle, with
    // ESTOP_REQUESTED, until Clear_Errors.
    let drives = node.drives().unwrap();
    for (joint, _) in robot.present() {
        let (state, error) = drives.axis_state(joint);
        assert_eq!(state, AxisState::Idle, "{joint:?}");
        assert_ne!(error & ESTOP_REQUESTED, 0, "{joint:?}: {error:#x}");
    }
    assert!(node.sim().is_torque_off());
    // Within a cycle of the frame: the Estops follow the stop on the wire with no torque
    // command between.
    let log: Vec<RawFrame> = bus
        .take_log()
        .iter()
        .map(|f| RawFrame::from_can(f).unwrap())
        .collect();
    let stop = log.iter().position(|f| f.raw_id() == 0x000).unwrap();
    let torque_id = odrive::frame_id(2, odrive::Cmd::SetInputTorque).unwrap();
    let estop_id = odrive::frame_id(2, odrive::Cmd::Estop).unwrap();
    let first_estop = stop
        + log[stop..]
            .iter()
            .position(|f| f.raw_id() == estop_id)
            .unwrap();
    assert!(
        log[stop..first_estop]
            .iter()
            .all(|f| f.raw_id() != torque_id),
        "a torque command after the e-stop"
    );
}

#[test]
fn the_runner_rests_and_restarts_trials_on_odrive_axes_in_step_with_idle_at_10_hz() {
    // A constant policy (any blob of the runner's fingerprint): the trials end however they
    // end; what is measured is the rest between them.
    let robot = description("odrive.toml");
    let bus = MemoryBus::new();
    let node = NodeThread::spawn(node_of(robot, vec![bus.port()]), |_| {});
    let can = Routed::new([bus.port()], robot, Role::Controller).unwrap();
    let mut config = RunnerConfig::of_profile(Profile::learning());
    config.pacing = footfall_controller::runner::Pacing::Lockstep {
        feedback_timeout: Duration::from_secs(5),
    };
    config.limits = Limits {
        cycles: Some(4_000),
        ..Limits::trials(3)
    };
    let mut placement = Placement::policy_only(&config.learner).unwrap();
    let blob = footfall_controller::runner::constant_policy_blob(&config, 0.3).unwrap();
    placement.load(&blob, config.fingerprint()).unwrap();
    let mut runner = Runner::with_robot_bus(can, config, placement, robot);
    let report = runner.run(&AtomicBool::new(false), |_, _| {}).unwrap();
    let node = node.finish();
    // Every cycle of the rests was answered in step: the zero torque of each off cycle is the
    // axes' frame of the cycle.
    assert_eq!(report.feedback_timeouts, 0);
    assert!(report.trials_ended >= 1, "{:?}", report.trials);
    assert_eq!(node.stats().malformed, 0);
    let log: Vec<RawFrame> = bus
        .take_log()
        .iter()
        .map(|f| RawFrame::from_can(f).unwrap())
        .collect();
    let idle = odrive::frame_id(2, odrive::Cmd::SetAxisState).unwrap();
    let idles = log
        .iter()
        .filter(|f| f.raw_id() == idle && f.data() == odrive::axis_state_request(AxisState::Idle))
        .count() as u64;
    let off = report.torque_off_commands;
    // IDLE when torque goes off and at 10 Hz while an axis says closed loop, not each off cycle.
    assert!(off > 500, "{off} torque-off cycles");
    assert!(
        idles * 20 < off,
        "{idles} IDLE frames in {off} torque-off cycles"
    );
}

/// A socket whose interface queue holds `capacity` frames, as a Linux `can0` with its
/// `txqueuelen` (10 by default): a full queue refuses with `ENOBUFS` (`WouldBlock` from
/// `SocketBus`), and the wire takes `per_poll` frames from it each time the runner polls.
struct InterfaceQueue {
    port: MemoryPort,
    queue: std::collections::VecDeque<footfall_hal::bus::MemoryFrame>,
    capacity: usize,
    per_poll: usize,
    refused: u32,
}

impl InterfaceQueue {
    fn new(port: MemoryPort, capacity: usize, per_poll: usize) -> Self {
        InterfaceQueue {
            port,
            queue: std::collections::VecDeque::new(),
            capacity,
            per_poll,
            refused: 0,
        }
    }

    fn drain(&mut self) {
        for _ in 0..self.per_poll {
            let Some(frame) = self.queue.pop_front() else {
                return;
            };
            let _ = footfall_hal::embedded_can::nb::Can::transmit(&mut self.port, &frame);
        }
    }
}

impl footfall_hal::embedded_can::nb::Can for InterfaceQueue {
    type Frame = footfall_hal::bus::MemoryFrame;
    type Error = <MemoryPort as footfall_hal::embedded_can::nb::Can>::Error;

    fn transmit(&mut self, frame: &Self::Frame) -> nb::Result<Option<Self::Frame>, Self::Error> {
        if self.queue.len() >= self.capacity {
            self.refused += 1;
            return Err(nb::Error::WouldBlock);
        }
        self.queue.push_back(*frame);
        Ok(None)
    }

    fn receive(&mut self) -> nb::Result<Self::Frame, Self::Error> {
        self.drain();
        self.port.receive()
    }
}

impl footfall_hal::bus::StampedReceive for InterfaceQueue {
    fn receive_stamped(
        &mut self,
        now: footfall_hal::types::Instant,
    ) -> nb::Result<(Self::Frame, Option<footfall_hal::types::Instant>), Self::Error> {
        self.drain();
        self.port.receive_stamped(now)
    }
}

fn walk_behind_interface_queue(
    file: &str,
    capacity: usize,
) -> footfall_controller::runner::RunReport {
    let robot = description(file);
    let buses: Vec<MemoryBus> = (0..robot.buses).map(|_| MemoryBus::new()).collect();
    let node = NodeThread::spawn(
        node_of(robot, buses.iter().map(MemoryBus::port).collect()),
        |_| {},
    );
    // Each bus's interface with its own queue, as each of `can0` and `can1` has.
    let sockets = buses.iter().map(|bus| {
        footfall_hal::tx::Queued::<_>::new(InterfaceQueue::new(bus.port(), capacity, 1))
    });
    let can = Routed::new(sockets, robot, Role::Controller).unwrap();
    let (config, placement) = config(Limits::trials(1));
    let mut runner = Runner::with_robot_bus(can, config, placement, robot);
    let report = runner.run(&AtomicBool::new(false), |_, _| {}).unwrap();
    let node = node.finish();
    let trial = report.trials[0];
    assert_eq!(
        (trial.outcome, trial.steps),
        (TrialOutcome::Success, 50),
        "{file}, a queue of {capacity}"
    );
    assert_eq!(
        report.feedback_timeouts, 0,
        "{file}, a queue of {capacity}: {:?}",
        report.bus
    );
    assert_eq!(
        report.bus.transmit_late, 0,
        "{file}, a queue of {capacity}: {:?}",
        report.bus
    );
    assert_eq!(node.stats().malformed, 0);
    assert!(node.sim().world().state().q[0] > WALKED_50_STEPS_M);
    report
}

#[test]
fn the_runner_walks_behind_an_interface_queue_of_ten_frames() {
    // A walking cycle of four axes is four frames; the bring-up and a trial's end more: what
    // meets the full interface waits in the runner's queue, none late.
    let report = walk_behind_interface_queue("odrive.toml", 10);
    assert!(report.bus.transmit_queued < 10, "{:?}", report.bus);
}

#[test]
fn every_example_robot_walks_behind_interface_queues_of_ten_frames() {
    // Linux's default `txqueuelen` for a CAN interface, a queue per bus: each example walks 50
    // steps with no torque late (a MIT cycle is four 8-byte commands on one bus).
    for file in [
        "odrive.toml",
        "odrive-two-buses.toml",
        "mit.toml",
        "mit-two-buses.toml",
    ] {
        walk_behind_interface_queue(file, 10);
    }
}

#[test]
fn a_full_interface_queue_is_back_pressure_not_a_fault() {
    // Two frames: every cycle's four torques and each bring-up meet a full queue (ENOBUFS);
    // they wait in the runner's queue and go as the interface drains, none late.
    let report = walk_behind_interface_queue("odrive.toml", 2);
    assert!(report.bus.transmit_queued > 1_000, "{:?}", report.bus);
    assert!(
        report.bus.transmit_queue_high_water >= 2,
        "{:?}",
        report.bus
    );
}
