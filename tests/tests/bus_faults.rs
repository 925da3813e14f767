//! Faults of the bus itself, on the simulator's timed in-memory bus
//! (`footfall_sim::can_node::MemoryBus::timed`: 1 Mbit/s, arbitration by identifier, each frame
//! its bit time, three transmit mailboxes per node as bxCAN has). vcan cannot show these: it has
//! no arbitration, no bit time and no error states, so a babbler there only floods the sockets
//! and no socket can be taken bus-off (docs/choices.md, "Bus faults").
//!
//! The robot walks the board's default policy (the `learning` profile) through the bus's
//! sensing, and each tick handles faults as the board does (`firmware/boards/nucleo-f446re`): a
//! reading refused is an e-stop or a robot error for the controller, and so is a COMMAND that
//! cannot be sent. Each test states what the robot does and in how many cycles, and checks it
//! against what the protocol's numbers give: the drives' watchdog of 10 periods
//! (`NodeConfig::watchdog_periods`), the controller's 5 ms stale timeout, three mailboxes and
//! the transmit queue in front of them (`footfall_hal::tx`).

use footfall_firmware::controller::{Controller, Mode};
use footfall_firmware::learner::{Policy, PolicyOnly};
use footfall_firmware::safety::FaultCode;
use footfall_hal::bus::MemoryFrame;
use footfall_hal::embedded_can::{Frame as _, StandardId};
use footfall_hal::protocol::RawFrame;
use footfall_hal::protocol::schedule::frame_bits;
use footfall_hal::robot::{Robot as _, apply, read_sensors};
use footfall_hal::tx::LATE_CYCLES_FAULT;
use footfall_hal::types::Command;
use footfall_sim::can_node::{BusPlant, NodeConfig, TX_MAILBOXES};
use footfall_sim::experiments::learn::{LearnConfig, load_policy};
use footfall_sim::experiments::walk::{Sensing, ground_sim};
use footfall_sim::robot::SimRobot;

const BITS_PER_S: u32 = 1_000_000;

struct Rig {
    plant: BusPlant,
    controller: Controller<PolicyOnly<Box<Policy>>>,
    tick: u64,
}

// What one tick did.
#[derive(Debug, Clone, Copy)]
struct Tick {
    // The command the controller gave, and whether it reached the driver's mailboxes.
    torque_on: bool,
    sent: bool,
    // After the period: whether the drives apply torque, and COMMANDs they have handled.
    drives_torque_off: bool,
    commands_received: u64,
}

impl Rig {
    fn new() -> Rig {
        let learn = LearnConfig::section_iv_a();
        let blob = include_bytes!("../../firmware/boards/nucleo-f446re/policy/default.fflp");
        let policy = load_policy(&learn, blob).unwrap();
        let initial = learn.initial_step.state(&learn.model, learn.slope_rad);
        let sim = SimRobot::new(ground_sim(learn.model.clone(), learn.slope_rad, initial))
            .unwrap()
            .with_sensors(Sensing::Bus.sensors(1))
            .unwrap();
        let mut plant = BusPlant::timed(sim, BITS_PER_S);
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
            tick: 0,
        }
    }

    // One period, faults handled as the board handles them.
    fn tick(&mut self) -> Tick {
        self.tick += 1;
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
        let sent = apply(robot, &command).is_ok();
        if !sent {
            let _ = self.controller.robot_error(now);
        }
        self.plant.step().unwrap();
        Tick {
            torque_on: matches!(command, Command::Torques(_)),
            sent,
            drives_torque_off: self.plant.sim().is_torque_off(),
            commands_received: self.plant.node().stats().commands,
        }
    }

    fn walk(&mut self, ticks: u64) -> Vec<Tick> {
        (0..ticks).map(|_| self.tick()).collect()
    }
}

fn babbler() -> MemoryFrame {
    // Identifier 0x002: free, below every identifier of the protocol but the e-stop's 0x000 and
    // CLEAR's 0x001, so it wins every arbitration against COMMAND (0x010) and the feedback.
    MemoryFrame::new(StandardId::new(0x002).unwrap(), &[0xFF; 8]).unwrap()
}

#[test]
fn on_the_timed_bus_the_policy_walks_as_on_the_untimed_one() {
    let mut rig = Rig::new();
    let ticks = rig.walk(3_000);
    assert!(ticks.iter().all(|t| t.torque_on && t.sent), "walked 3 s");
    assert_eq!(rig.controller.mode(), Mode::Walking);
    assert!(
        rig.controller.steps() >= 6,
        "{} steps",
        rig.controller.steps()
    );
    assert_eq!(rig.plant.node().stats().commands, 3_000);
}

#[test]
fn a_babbling_node_below_command_leaves_the_drives_watchdog_to_remove_torque() {
    let mut rig = Rig::new();
    let before = rig.walk(1_000);
    assert!(
        before
            .iter()
            .all(|t| t.torque_on && t.sent && !t.drives_torque_off)
    );
    let commands_before = rig.plant.node().stats().commands;

    rig.plant.bus().set_babbler(Some(babbler()));
    let after = rig.walk(40);

    // No COMMAND gets past the babbler: the drives hear nothing from the first jammed period.
    assert!(
        after.iter().all(|t| t.commands_received == commands_before),
        "{after:?}"
    );
    // The controller's COMMANDs fill its three mailboxes and then wait in its transmit queue;
    // the readings stop, so the gate's 5 ms stale timeout is the first fault (the 5th jammed
    // tick). Frames a whole cycle in the queue are dropped; the third such cycle in a row
    // fails the command: from then on nothing the controller sends is taken.
    let stale_at = after.iter().position(|t| !t.torque_on).unwrap();
    assert_eq!(stale_at, 4, "{after:?}");
    let fault = rig.controller.fault().unwrap();
    assert_eq!(fault.code, FaultCode::Stale);
    assert!(after[stale_at..].iter().all(|t| !t.torque_on));
    let first_refused = after.iter().position(|t| !t.sent).unwrap();
    let late = LATE_CYCLES_FAULT as usize;
    assert!(
        (late..=TX_MAILBOXES + late + 1).contains(&first_refused),
        "refused at {first_refused}: {after:?}"
    );
    assert!(after[first_refused..].iter().all(|t| !t.sent));
    // The torque goes off at the drives only by their own watchdog: in the 10th period
    // counted from the last COMMAND's own (the period before the babbler), the 9th jammed one.
    let watchdog = u64::from(NodeConfig::default().watchdog_periods);
    let off_at = after.iter().position(|t| t.drives_torque_off).unwrap() as u64;
    assert_eq!(off_at + 2, watchdog, "{after:?}");
    assert!(after[off_at as usize..].iter().all(|t| t.drives_torque_off));
    // The babbler had the wire to itself: one frame after the other, its bits and the
    // interframe space each, over the 40 periods (1 µs a bit).
    let raw = RawFrame::from_can(&babbler()).unwrap();
    let frame_us = u64::from(frame_bits(&raw) + 3);
    let expected = 40 * 1_000 / frame_us;
    let babbled = rig.plant.bus().babbled();
    assert!(
        babbled.abs_diff(expected) <= 2,
        "{babbled} frames of {frame_us} µs in 40 ms"
    );

    // Silenced, the bus carries the controller's frames again; the fault stays latched and the
    // drives get torque-off, never the torques queued before the jam.
    rig.plant.bus().set_babbler(None);
    let cleared = rig.walk(20);
    assert!(cleared.iter().all(|t| !t.torque_on));
    assert!(cleared.iter().all(|t| t.drives_torque_off), "{cleared:?}");
    assert!(rig.plant.node().stats().commands > commands_before);
    assert_eq!(rig.controller.fault().unwrap().code, FaultCode::Stale);
}

#[test]
fn a_bus_off_of_the_controller_latches_a_fault_and_its_recovery_sends_torque_off() {
    let mut rig = Rig::new();
    rig.walk(1_000);
    let commands_before = rig.plant.node().stats().commands;
    // 5 ms bus-off (128 × 11 recessive bits of recovery at 1 Mbit/s is 1.4 ms of it).
    rig.plant.controller_bus_off(5_000);
    let after = rig.walk(30);
    // The first COMMAND fails: a bus error, latched in the same cycle.
    assert!(!after[0].sent, "{after:?}");
    assert_eq!(rig.controller.fault().unwrap().code, FaultCode::RobotError);
    assert!(after[1..].iter().all(|t| !t.torque_on));
    // Recovered, the controller's torque-off reaches the drives before their watchdog would
    // have removed torque, and the fault stays latched.
    let watchdog = NodeConfig::default().watchdog_periods as usize;
    let off_at = after.iter().position(|t| t.drives_torque_off).unwrap();
    eprintln!("bus-off: torque off at the drives in period {}", off_at + 1);
    assert!(
        off_at < watchdog - 1,
        "torque off at the drives after {} periods",
        off_at + 1
    );
    assert!(rig.plant.node().stats().commands > commands_before);
    assert!(after[off_at..].iter().all(|t| t.drives_torque_off));
}

#[test]
fn frames_held_up_a_period_are_walked_through_and_longer_hold_ups_latch_a_fault() {
    // A babbler's burst holds every other frame back: the COMMANDs wait in the controller's
    // mailboxes, the drives' answers in theirs, and all go out, late, when it ends.
    let jammed = |periods: u64| {
        let mut rig = Rig::new();
        rig.walk(1_000);
        rig.plant.bus().set_babbler(Some(babbler()));
        let jam = rig.walk(periods);
        rig.plant.bus().set_babbler(None);
        let after = rig.walk(2_000);
        (rig, jam, after)
    };
    // One period: the readings arrive a period late (within the 5 ms stale timeout), every
    // COMMAND goes out, and the robot walks on.
    let (rig, jam, after) = jammed(1);
    assert!(jam.iter().chain(&after).all(|t| t.sent && t.torque_on));
    assert_eq!(rig.controller.fault(), None);
    assert_eq!(rig.controller.mode(), Mode::Walking);
    // Three periods: the COMMANDs wait in the mailboxes and the transmit queue and all go out
    // (none refused, none late), but the boom, which answers every second COMMAND, has then
    // not been heard for more than 5 ms: the gate's stale fault. The drives, which heard a
    // COMMAND less than 10 periods ago, get torque-off once the wire is free.
    let (mut rig, jam, after) = jammed(3);
    assert!(jam.iter().chain(&after).all(|t| t.sent));
    let fault = rig.controller.fault().unwrap();
    assert_eq!(fault.code, FaultCode::Stale);
    assert_eq!(rig.plant.robot().stats().transmit_late, 0);
    assert!(
        after[2..]
            .iter()
            .all(|t| !t.torque_on && t.drives_torque_off),
        "{after:?}"
    );
}
