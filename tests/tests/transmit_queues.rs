//! The transmit queue on the hardware's numbers: the simulator's timed in-memory bus
//! (1 Mbit/s, arbitration by identifier, three transmit mailboxes a node as bxCAN has), a wire
//! for each bus of a description, with the controller's port on each behind
//! `footfall_hal::tx::Queued` refilled as the wire frees its mailboxes (the board's
//! transmit-mailbox-empty interrupt).
//!
//! Every example of `docs/robot-bus/` goes from torque-off through torque-on, walks 50 steps,
//! takes an e-stop and an operator's clear, and walks a second trial, with no fault and no
//! frame of a cycle lost: none late, displaced, refused or dropped on either side. A
//! description whose own load check says one wire cannot carry it (`drives::load`: over
//! 100 % of the wire in the worst case) is asserted to be so, and what the wire then does.
//!
//! References: the bxCAN mailbox count and the bit time of each frame (the timed bus); the
//! ODrive axis's state machine in the simulated drive (an e-stop latched until Clear_Errors,
//! closed loop on request), the MIT actuator's motor mode; the policy walking on the untimed
//! bus (`drives_walk.rs`).

use footfall_firmware::controller::{Controller, Mode, Outcome};
use footfall_firmware::learner::{Policy, PolicyOnly};
use footfall_hal::bus::{BusConfig, BusError, BusRobot, StampedReceive};
use footfall_hal::can::TxStats;
use footfall_hal::drives::description::{DescriptionError, Drive, JointDrive, RobotBus};
use footfall_hal::drives::file::RobotBusDescription;
use footfall_hal::drives::load::loads;
use footfall_hal::drives::odrive::AxisState;
use footfall_hal::protocol::schedule::LOAD_BUDGET;
use footfall_hal::protocol::{ErrorCode, FaultCode};
use footfall_hal::robot::{JointEncoders, JointMotors, Robot as _, apply, read_sensors};
use footfall_hal::tx::Queued;
use footfall_hal::types::{Command, Instant, Joint, JointTorques};
use footfall_sim::can_node::drives::ESTOP_REQUESTED;
use footfall_sim::can_node::{BusPlant, MemoryBus};
use footfall_sim::experiments::learn::{LearnConfig, load_policy};
use footfall_sim::experiments::walk::{Sensing, ground_sim};
use footfall_sim::robot::SimRobot;

const BITS_PER_S: u32 = 1_000_000;

fn description(file: &str) -> RobotBus {
    let path = format!("{}/../docs/robot-bus/{file}", env!("CARGO_MANIFEST_DIR"));
    RobotBusDescription::read(std::path::Path::new(&path))
        .unwrap_or_else(|e| panic!("{file}: {e}"))
        .robot
}

#[test]
fn four_odrive_axes_coming_up_overflow_three_mailboxes_but_not_the_queue() {
    let robot = description("odrive.toml");
    // The bare mailboxes: the first torque-on cycle asks for two frames an axis (its torque
    // and its Clear_Errors), eight into three mailboxes, and the fourth is refused.
    let bus = MemoryBus::timed(BITS_PER_S, 0);
    let mut bare = BusRobot::new(bus.port(), BusConfig::with_robot(robot));
    bare.poll(Instant::from_ticks(1_000)).unwrap();
    assert_eq!(
        bare.set_torques(&JointTorques([0.1; 4])),
        Err(BusError::TransmitBusy)
    );
    // Behind the queue: every cycle's frames go out within the cycle, the axes' bring-up in
    // three cycles, and torques follow.
    let bus = MemoryBus::timed(BITS_PER_S, 0);
    let mut queued = BusRobot::new(<Queued<_>>::new(bus.port()), BusConfig::with_robot(robot));
    let mut wire = Vec::new();
    for cycle in 1..=6u64 {
        queued.poll(Instant::from_ticks(cycle * 1_000)).unwrap();
        queued.set_torques(&JointTorques([0.1; 4])).unwrap();
        for _ in 0..100 {
            bus.run_for(10);
            queued.pump_transmits();
        }
        wire.push(bus.take_log());
    }
    assert_eq!(queued.stats().transmit_late, 0);
    let stats = queued.can().queue().stats();
    assert!(
        stats.queued >= 1,
        "the bring-up waited in the queue: {stats:?}"
    );
    let per_cycle: Vec<usize> = wire.iter().map(Vec::len).collect();
    // Each axis's torque with Clear_Errors, then Set_Controller_Mode, then Set_Axis_State:
    // 8 frames a cycle (and the controller's heartbeat in its cycle); then a torque an axis.
    assert_eq!(
        &per_cycle[..3],
        &[8 + 1, 8, 8],
        "frames per cycle {per_cycle:?}"
    );
    assert!(per_cycle[3..].iter().all(|&n| n == 4), "{per_cycle:?}");
}

struct Rig {
    file: &'static str,
    robot: RobotBus,
    plant: BusPlant,
    controller: Controller<PolicyOnly<Box<Policy>>>,
    // Commands that failed, reads that failed.
    faults: u32,
    read_errors: u32,
}

fn learn() -> LearnConfig {
    LearnConfig::section_iv_a()
}

impl Rig {
    fn new(file: &'static str) -> Rig {
        Rig::with_robot(file, description(file))
    }

    fn with_robot(file: &'static str, robot: RobotBus) -> Rig {
        let learn = learn();
        let blob = include_bytes!("../../firmware/boards/nucleo-f446re/policy/default.fflp");
        let policy = load_policy(&learn, blob).unwrap();
        let initial = learn.initial_step.state(&learn.model, learn.slope_rad);
        let sim = SimRobot::new(ground_sim(learn.model.clone(), learn.slope_rad, initial))
            .unwrap()
            .with_sensors(Sensing::Bus.sensors(1))
            .unwrap();
        let mut plant = BusPlant::timed_with_robot_bus(sim, robot, BITS_PER_S).unwrap();
        assert_eq!(plant.buses().len(), usize::from(robot.buses));
        plant.reset(initial).unwrap();
        // Walking on past the trial's 50 steps, for the e-stop to find the robot walking.
        let mut config = learn.controller;
        config.gait.steps_per_trial = None;
        let controller = Controller::new(
            config,
            PolicyOnly::new(policy, learn.learner.action_range_rad()),
        );
        Rig {
            file,
            robot,
            plant,
            controller,
            faults: 0,
            read_errors: 0,
        }
    }

    // One period, faults handled as the board handles them.
    fn tick(&mut self) {
        let robot = self.plant.robot();
        let command = match read_sensors(&mut *robot) {
            Ok(sensors) => self.controller.tick(sensors.now, &sensors).command,
            Err(_) => {
                self.read_errors += 1;
                let now = robot.now();
                if robot.emergency_stop().is_some() {
                    let _ = self.controller.emergency_stop(now);
                } else {
                    let _ = self.controller.robot_error(now);
                }
                Command::TorqueOff
            }
        };
        let robot = self.plant.robot();
        let now = robot.now();
        if apply(robot, &command).is_err() {
            self.faults += 1;
            let _ = self.controller.robot_error(now);
        }
        self.plant.step().unwrap();
    }

    // The rest before a trial: torque-off commands, the controller not running (the runner's
    // start-up and rest); the readings must be there, fresh, at its end.
    fn rest(&mut self, ticks: u32) {
        for _ in 0..ticks {
            let robot = self.plant.robot();
            if robot.torque_off().is_err() {
                self.faults += 1;
            }
            self.plant.step().unwrap();
        }
        let robot = self.plant.robot();
        let now = robot.now();
        let sensors = read_sensors(&mut *robot)
            .unwrap_or_else(|e| panic!("{}: after the rest: {e:?}", self.file));
        for j in Joint::ALL {
            let age = now.checked_duration_since(sensors.joints[j.index()].stamp);
            assert!(
                age.is_some_and(|a| a.as_ticks() <= 2_000),
                "{}: {j:?} read {age:?} old after the rest",
                self.file
            );
        }
    }

    // A trial from the initial step: walks until `steps` steps or `max_ticks`.
    fn trial(&mut self, steps: u32, max_ticks: u32) {
        self.controller
            .start_trial(learn().initial_step.trial_start())
            .unwrap();
        for _ in 0..max_ticks {
            self.tick();
            if self.controller.steps() >= steps || self.controller.mode() != Mode::Walking {
                break;
            }
        }
        let stats = *self.plant.robot().stats();
        assert_eq!(
            (self.faults, self.read_errors),
            (0, 0),
            "{}: {stats:?}",
            self.file
        );
        assert_eq!(
            self.controller.mode(),
            Mode::Walking,
            "{}: after {} steps, {:?}",
            self.file,
            self.controller.steps(),
            self.losses()
        );
        assert!(
            self.controller.steps() >= steps,
            "{}: {} steps",
            self.file,
            self.controller.steps()
        );
        assert!(!self.plant.sim().is_torque_off(), "{}", self.file);
    }

    // What went missing on the way, on both sides: a frame late (dropped from the controller's
    // queue at the end of its cycle), displaced, refused, dropped; a frame a node could not send
    // (its mailboxes full); a frame lost on receive.
    fn losses(&self) -> Losses {
        let stats = *self.plant_stats();
        let queues = self.plant_queue_stats();
        let node = self.plant.node();
        Losses {
            late: stats.transmit_late,
            late_cycles: stats.late_cycles,
            dropped: stats.transmit_dropped,
            controller_lost: stats.receive_lost,
            queue_refused: queues.refused,
            queue_displaced: queues.displaced,
            node_refused: node.stats().transmit_busy,
            node_lost: node.can().frames_lost(),
        }
    }

    fn plant_stats(&self) -> &footfall_hal::bus::BusStats {
        // The client's counts, read without a poll.
        self.plant.client().stats()
    }

    fn plant_queue_stats(&self) -> TxStats {
        self.plant.client().can().transmit_stats().unwrap()
    }

    // An e-stop from the controller: every drive stops in its own protocol.
    fn e_stop(&mut self) {
        self.plant
            .robot()
            .send_emergency_stop(ErrorCode::None)
            .unwrap();
        for _ in 0..20 {
            self.tick();
        }
        assert_ne!(self.controller.mode(), Mode::Walking, "{}", self.file);
        assert!(self.plant.sim().is_torque_off(), "{}", self.file);
        let robot = self.robot;
        let drives = self.plant.node().drives().unwrap();
        for (j, d) in robot.present() {
            match d.drive {
                // Idle, ESTOP_REQUESTED latched, as an ODrive does.
                Drive::ODrive { .. } => {
                    let (state, error) = drives.axis_state(j);
                    assert_eq!(state, AxisState::Idle, "{} {j:?}", self.file);
                    assert_ne!(
                        error & ESTOP_REQUESTED,
                        0,
                        "{} {j:?}: {error:#x}",
                        self.file
                    );
                }
                Drive::Mit { .. } => {
                    assert!(!drives.in_motor_mode(j), "{} {j:?}", self.file);
                }
                Drive::Footfall => {}
            }
        }
        // The e-stop's frames were read as e-stops, not as faults of the walk.
        self.read_errors = 0;
    }

    // The operator's clear on the same bus, nodes and client (the drives still latched), the
    // rest, the robot put back on its initial step.
    fn clear(&mut self) {
        self.plant.robot().clear_emergency_stop();
        self.controller.reset_fault();
        self.rest(100);
        self.put_back();
    }

    // The robot put back on its initial step at the end of a rest, and read there.
    fn put_back(&mut self) {
        let learn = learn();
        let initial = learn.initial_step.state(&learn.model, learn.slope_rad);
        self.plant.put_back(initial).unwrap();
        // Two periods: the boom board answers every second.
        self.rest(2);
    }
}

// Frames a cycle needed that went missing, on either side.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
struct Losses {
    late: u32,
    late_cycles: u32,
    dropped: u32,
    controller_lost: u32,
    queue_refused: u32,
    queue_displaced: u32,
    node_refused: u64,
    node_lost: u32,
}

// Torque-off, torque-on and the axes' bring-up, 50 steps, an e-stop, the clear, a second trial
// of 10 steps; what went missing.
fn walk_stop_clear_walk(file: &'static str) -> (Rig, Losses) {
    let mut rig = Rig::new(file);
    rig.rest(100);
    rig.put_back();
    rig.trial(50, 30_000);
    let walked = rig.losses();
    rig.e_stop();
    rig.clear();
    rig.trial(10, 10_000);
    // Every drive came back from its own stop through the clear: each ODrive axis cleared
    // (Clear_Errors before its closed loop), each MIT actuator in motor mode again.
    let robot = rig.robot;
    let drives = rig.plant.node().drives().unwrap();
    for (j, d) in robot.present() {
        match d.drive {
            Drive::ODrive { .. } => {
                let (state, error) = drives.axis_state(j);
                assert_eq!(
                    state,
                    AxisState::ClosedLoopControl,
                    "{file} {j:?}: {error:#x}"
                );
                assert_eq!(error & ESTOP_REQUESTED, 0, "{file} {j:?}: {error:#x}");
            }
            Drive::Mit { .. } => assert!(drives.in_motor_mode(j), "{file} {j:?}"),
            Drive::Footfall => {}
        }
    }
    let losses = rig.losses();
    eprintln!(
        "{file}: 50 steps: {walked:?}; to the end: {losses:?}, {:?}",
        rig.plant_queue_stats()
    );
    (rig, losses)
}

// What the description's own load check says (`footfall-controller` warns over the budget):
// each bus's worst case at 1 kHz.
fn worst_cases(file: &str) -> Vec<f32> {
    loads(&description(file))
        .iter()
        .map(|l| l.worst_case)
        .collect()
}

fn assert_near(got: &[f32], want: &[f32], file: &str) {
    assert_eq!(got.len(), want.len(), "{file}");
    for (g, w) in got.iter().zip(want) {
        assert!(
            (g - w).abs() < 0.001,
            "{file}: worst case {got:?}, expected {want:?}"
        );
    }
}

#[test]
fn odrive_axes_on_a_wire_per_leg_walk_stop_and_walk_again_with_no_frame_lost() {
    let file = "odrive-two-buses.toml";
    let loads = worst_cases(file);
    assert_near(&loads, &[0.529, 0.465], file);
    assert!(loads.iter().all(|&l| l <= LOAD_BUDGET), "{file}: {loads:?}");
    let (_, losses) = walk_stop_clear_walk(file);
    assert_eq!(losses, Losses::default(), "{file}");
}

#[test]
fn mit_actuators_on_a_wire_per_leg_walk_stop_and_walk_again_with_no_frame_lost() {
    let file = "mit-two-buses.toml";
    let loads = worst_cases(file);
    assert_near(&loads, &[0.568, 0.504], file);
    assert!(loads.iter().all(|&l| l <= LOAD_BUDGET), "{file}: {loads:?}");
    let (_, losses) = walk_stop_clear_walk(file);
    assert_eq!(losses, Losses::default(), "{file}");
}

#[test]
fn odrive_axes_on_one_wire_at_99_percent_walk_stop_and_walk_again_losing_a_few_late_torques() {
    // The load check warns: 99.3 % of the wire at worst, over the 60 % budget (82.0 % nominal).
    // The wire carries it without a fault, but now and then a cycle's last torque (knee_r's,
    // the highest identifier) is still queued when the next cycle begins, and is dropped:
    // counted, never three cycles in a row.
    let file = "odrive.toml";
    let loads = worst_cases(file);
    assert_near(&loads, &[0.993], file);
    assert!(loads[0] > LOAD_BUDGET && loads[0] < 1.0);
    let (_, losses) = walk_stop_clear_walk(file);
    assert!(losses.late <= 12, "{file}: {losses:?}");
    assert_eq!(
        Losses {
            late: 0,
            late_cycles: 0,
            ..losses
        },
        Losses::default(),
        "{file}: only late torques"
    );
}

#[test]
fn mit_actuators_on_one_wire_are_over_its_bit_rate_and_go_stale() {
    // The load check: 107.1 % of the wire at worst (88.2 % nominal), over the budget and over
    // the wire. On the timed wire the drives' replies lose every arbitration to the commands
    // (0x002..0x005 before 0x0F2..0x0F5): torque on (enter motor mode, then a command a cycle)
    // leaves them behind, they never catch up, and within a few cycles a reading is older than
    // the 5 ms stale timeout. The description asks for a bus per leg (mit-two-buses.toml).
    let file = "mit.toml";
    let loads = worst_cases(file);
    assert_near(&loads, &[1.071], file);
    assert!(loads[0] > 1.0);
    let mut rig = Rig::new(file);
    rig.rest(100);
    rig.put_back();
    rig.controller
        .start_trial(learn().initial_step.trial_start())
        .unwrap();
    let mut ticks = 0;
    while rig.controller.mode() == Mode::Walking && ticks < 3_000 {
        rig.tick();
        ticks += 1;
    }
    eprintln!(
        "{file}: {:?} after {ticks} ticks, {:?}",
        rig.controller.mode(),
        rig.losses()
    );
    assert_eq!(
        rig.controller.mode(),
        Mode::Ended(Outcome::Fault(FaultCode::Stale)),
        "{file}: after {ticks} ticks"
    );
    assert!(ticks < 100, "{file}: {ticks} ticks");
    // Nothing the controller sent was late: its commands win the wire.
    assert_eq!(rig.losses().late, 0, "{file}");
}

#[test]
fn one_odrive_node_id_on_each_bus_is_two_joints_each_read_from_its_own_bus() {
    // odrive-two-buses.toml with the right leg's axes on the left leg's node ids (2 and 3):
    // a drive is its bus and its identifier together.
    let mut robot = description("odrive-two-buses.toml");
    for (joint, node_id) in [(Joint::HipR, 2), (Joint::KneeR, 3)] {
        assert_eq!(robot.joint(joint).bus, 1);
        robot.joints[joint.index()].drive = Drive::ODrive { node_id };
    }
    assert_eq!(robot.validate(), Ok(()));
    // On one bus the same ids are one drive's: refused.
    let one_bus = RobotBus {
        buses: 1,
        joints: robot.joints.map(|d| JointDrive { bus: 0, ..d }),
        ..robot
    };
    assert_eq!(
        one_bus.validate(),
        Err(DescriptionError::Collision {
            first: Joint::HipL,
            second: Joint::HipR,
            bus: 0,
            id: 0x040
        })
    );
    let mut rig = Rig::with_robot("node ids 2 and 3 on each bus", robot);
    rig.rest(100);
    rig.put_back();
    rig.controller
        .start_trial(learn().initial_step.trial_start())
        .unwrap();
    // Each joint reads its own axis (one period old: within 0.03 rad of the truth), and the
    // legs, half a cycle apart, differ: one axis's frames taken for both would not.
    let (mut worst, mut apart) = (0.0f32, 0.0f32);
    while rig.controller.steps() < 50 && rig.controller.mode() == Mode::Walking {
        rig.tick();
        let mut truth = rig.plant.sim().clone();
        let robot = rig.plant.robot();
        let read = Joint::ALL.map(|j| robot.read_joint(j).unwrap().value.angle_rad);
        for j in Joint::ALL {
            let true_rad = truth.read_joint(j).unwrap().value.angle_rad;
            worst = worst.max((read[j.index()] - true_rad).abs());
        }
        apart = apart.max((read[0] - read[2]).abs());
    }
    assert_eq!(rig.controller.mode(), Mode::Walking);
    assert!(
        rig.controller.steps() >= 50,
        "{} steps",
        rig.controller.steps()
    );
    assert_eq!((rig.faults, rig.read_errors), (0, 0));
    assert_eq!(rig.losses(), Losses::default());
    eprintln!("one node id per bus: worst |reading − truth| {worst} rad, hips apart {apart} rad");
    assert!(worst < 0.03, "a reading {worst} rad off its joint");
    assert!(apart > 0.2, "the hips read {apart} rad apart at most");
}
