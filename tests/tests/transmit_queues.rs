//! The transmit queue on the hardware's numbers: the simulator's timed in-memory bus
//! (1 Mbit/s, arbitration by identifier, three transmit mailboxes a node as bxCAN has), with the
//! controller's port behind `footfall_hal::tx::Queued` refilled as the wire frees its mailboxes
//! (the board's transmit-mailbox-empty interrupt).
//!
//! References: the bxCAN mailbox count and the bit time of each frame (the timed bus); the
//! ODrive axis's state machine in the simulated drive (an e-stop latched until Clear_Errors,
//! closed loop on request); the policy walking on the untimed bus (`drives_walk.rs`).

use footfall_firmware::controller::{Controller, Mode};
use footfall_firmware::learner::{Policy, PolicyOnly};
use footfall_hal::bus::{BusConfig, BusError, BusRobot};
use footfall_hal::drives::description::RobotBus;
use footfall_hal::drives::file::RobotBusDescription;
use footfall_hal::drives::odrive::AxisState;
use footfall_hal::protocol::ErrorCode;
use footfall_hal::robot::{JointMotors, Robot as _, apply, read_sensors};
use footfall_hal::tx::{LATE_CYCLES_FAULT, Queued};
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
    plant: BusPlant,
    controller: Controller<PolicyOnly<Box<Policy>>>,
    faults: u32,
}

impl Rig {
    fn new(file: &str) -> Rig {
        let learn = LearnConfig::section_iv_a();
        let blob = include_bytes!("../../firmware/boards/nucleo-f446re/policy/default.fflp");
        let policy = load_policy(&learn, blob).unwrap();
        let initial = learn.initial_step.state(&learn.model, learn.slope_rad);
        let sim = SimRobot::new(ground_sim(learn.model.clone(), learn.slope_rad, initial))
            .unwrap()
            .with_sensors(Sensing::Bus.sensors(1))
            .unwrap();
        let mut plant = BusPlant::timed_with_robot_bus(sim, description(file), BITS_PER_S).unwrap();
        plant.reset(initial).unwrap();
        let mut controller = Controller::new(
            learn.controller,
            PolicyOnly::new(policy, learn.learner.action_range_rad()),
        );
        controller
            .start_trial(learn.initial_step.trial_start())
            .unwrap();
        Rig {
            plant,
            controller,
            faults: 0,
        }
    }

    // One period, faults handled as the board handles them.
    fn tick(&mut self) {
        let robot = self.plant.robot();
        let command = match read_sensors(&mut *robot) {
            Ok(sensors) => self.controller.tick(sensors.now, &sensors).command,
            Err(_) => {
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
}

fn walk_and_stop(file: &str) -> Rig {
    let mut rig = Rig::new(file);
    // The axes' bring-up: eight frames a cycle on a wire that walking already fills to 99 %
    // of its worst case (the description asks for two buses), so a frame or two may miss its
    // cycle there, counted, and never three cycles in a row.
    for _ in 0..10 {
        rig.tick();
    }
    let brought_up = *rig.plant.robot().stats();
    assert!(
        brought_up.late_cycles < LATE_CYCLES_FAULT,
        "{file}: {brought_up:?}"
    );
    for _ in 10..3_000 {
        rig.tick();
    }
    let stats = *rig.plant.robot().stats();
    assert_eq!(rig.faults, 0, "{file}: {stats:?}");
    assert_eq!(rig.controller.mode(), Mode::Walking, "{file}");
    assert!(
        rig.controller.steps() >= 6,
        "{file}: {} steps in 3 s",
        rig.controller.steps()
    );
    // Walking at 99 % of the wire's worst case: now and then a frame misses its cycle (the
    // controller's heartbeat on top of a full cycle), counted, never a fault (above: none).
    let walking_late = stats.transmit_late - brought_up.transmit_late;
    assert!(
        walking_late <= 3,
        "{file}: {walking_late} frames late in 3 s of walking: {stats:?}"
    );
    assert!(!rig.plant.sim().is_torque_off(), "{file}");
    // An e-stop: the drives stop (they do not hear Footfall's e-stop frame: theirs is sent).
    rig.plant
        .robot()
        .send_emergency_stop(ErrorCode::None)
        .unwrap();
    for _ in 0..20 {
        rig.tick();
    }
    assert_ne!(rig.controller.mode(), Mode::Walking, "{file}");
    let axes = |rig: &Rig| {
        let drives = rig.plant.node().drives().unwrap();
        Joint::ALL.map(|j| drives.axis_state(j))
    };
    // Each axis latched ODrive's e-stop as an ODrive does: idle, ESTOP_REQUESTED.
    for (state, error) in axes(&rig) {
        assert_eq!(state, AxisState::Idle, "{file}");
        assert_ne!(error & ESTOP_REQUESTED, 0, "{file}: {error:#x}");
    }
    rig
}

#[test]
fn after_an_operators_clear_odrive_axes_come_up_again_through_three_mailboxes_and_walk() {
    clear_and_walk_again("odrive.toml");
}

#[test]
fn after_an_operators_clear_two_buses_of_odrive_axes_on_one_wire_walk_again() {
    clear_and_walk_again("odrive-two-buses.toml");
}

fn clear_and_walk_again(file: &str) {
    let mut rig = walk_and_stop(file);
    // The operator's clear, the robot put back on its initial step, the next trial.
    let learn = LearnConfig::section_iv_a();
    let initial = learn.initial_step.state(&learn.model, learn.slope_rad);
    rig.plant.robot().clear_emergency_stop();
    rig.plant.reset(initial).unwrap();
    for _ in 0..50 {
        rig.tick();
    }
    rig.controller.reset_fault();
    rig.controller
        .start_trial(learn.initial_step.trial_start())
        .unwrap();
    let late_before = rig.plant.robot().stats().transmit_late;
    for _ in 0..3_000 {
        rig.tick();
    }
    let stats = *rig.plant.robot().stats();
    assert_eq!(rig.faults, 0, "{file}: {stats:?}");
    // Every axis cleared (Clear_Errors before its closed loop) and in closed loop again.
    let drives = rig.plant.node().drives().unwrap();
    for j in Joint::ALL {
        let (state, error) = drives.axis_state(j);
        assert_eq!(
            state,
            AxisState::ClosedLoopControl,
            "{file} {j:?}: {error:#x}"
        );
        assert_eq!(error & ESTOP_REQUESTED, 0, "{file} {j:?}: {error:#x}");
    }
    assert_eq!(rig.controller.mode(), Mode::Walking, "{file}");
    assert!(
        rig.controller.steps() >= 6,
        "{file}: {} steps",
        rig.controller.steps()
    );
    assert!(stats.transmit_late - late_before <= 3, "{file}: {stats:?}");
}

#[test]
fn odrive_axes_walk_and_stop_through_three_mailboxes() {
    walk_and_stop("odrive.toml");
}

#[test]
fn two_buses_of_odrive_axes_on_one_wire_walk_and_stop() {
    walk_and_stop("odrive-two-buses.toml");
}

// The MIT examples are not walked here: four MIT actuators at 1 kHz are 107 % of one wire
// (`drives::load`), and the timed bus is one wire; they walk on two vcans (`hil_drives.rs`).
