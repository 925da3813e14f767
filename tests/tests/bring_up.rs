//! `footfall-controller check` on a new robot, against the simulator's
//! ODrive axes on the in-memory bus: the check's own loop (`footfall_controller::check::Check`)
//! as the command runs it, one cycle a millisecond, the robot held on its step (the node holds
//! it until a torque command, which the check never sends).
//!
//! References: the simulator's description is the robot as built; the controller's is the file
//! a user wrote, with one mistake each test plants (a reversed sign, an offset, a drive that is
//! not there). The check must find each.

mod runner_rig;

use footfall_controller::check::{Check, Direction, Missing, direction, zero_offset};
use footfall_hal::drives::description::RobotBus;
use footfall_hal::drives::file::RobotBusDescription;
use footfall_hal::drives::routed::Routed;
use footfall_hal::protocol::ids::Role;
use footfall_hal::robot::JointEncoders;
use footfall_hal::types::{Instant, Joint};
use footfall_sim::can_node::{CanNode, MemoryBus, MemoryPort};

use runner_rig::drives_node;

fn description() -> RobotBus {
    let path = format!(
        "{}/../docs/robot-bus/odrive.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    RobotBusDescription::read(std::path::Path::new(&path))
        .unwrap()
        .robot
}

struct Bench {
    node: CanNode<Routed<MemoryPort>>,
    check: Check<Routed<MemoryPort>>,
    t_us: u64,
}

impl Bench {
    // The robot as built (`truth`) and the file the user wrote (`file`).
    fn new(truth: RobotBus, file: RobotBus) -> Bench {
        let bus = MemoryBus::new();
        let node = drives_node(Routed::new([bus.port()], truth, Role::Node).unwrap(), truth);
        let can = Routed::new([bus.port()], file, Role::Controller).unwrap();
        Bench {
            node,
            check: Check::new(can, file, vec!["mem0".into()]),
            t_us: 0,
        }
    }

    fn now(&self) -> Instant {
        Instant::from_ticks(self.t_us)
    }

    fn run_ms(&mut self, ms: u64) {
        for _ in 0..ms {
            self.t_us += 1_000;
            let now = self.now();
            self.check.cycle(now);
            self.node.poll().unwrap();
        }
    }

    // Turns `joint` of the robot by `by_rad` (the operator's hand), as the simulator's own
    // reading of it says.
    fn turn(&mut self, joint: Joint, by_rad: f64) {
        let sim = self.node.sim_mut();
        let before = sim.read_joint(joint).unwrap().value.angle_rad;
        let state = sim.world().state();
        // The coordinate of the joint: the one that moves its reading.
        for k in 2..6 {
            let mut moved = state;
            moved.q[k] += by_rad;
            sim.set_state(moved).unwrap();
            let after = sim.read_joint(joint).unwrap().value.angle_rad;
            if (f64::from(after - before) - by_rad).abs() < 1e-3 {
                return;
            }
        }
        panic!("no coordinate turns {joint:?}");
    }
}

#[test]
fn every_node_answers_and_a_silent_one_is_named_with_what_to_check() {
    let mut bench = Bench::new(description(), description());
    bench.run_ms(600);
    assert_eq!(bench.check.missing(bench.now()), vec![]);
    let line = bench.check.status_line();
    assert!(
        line.contains("hip_l") && line.contains("foot_l") && line.contains("hip x"),
        "{line}"
    );
    bench.node.set_drive_silent(Joint::HipR, true);
    bench.run_ms(600);
    let missing = bench.check.missing(bench.now());
    assert_eq!(missing, vec![Missing::Joint(Joint::HipR)]);
    let advice = bench.check.advice(missing[0]);
    assert!(
        advice.contains("ODrive node 4") && advice.contains("node_id"),
        "{advice}"
    );
}

#[test]
fn a_reversed_sign_in_the_file_is_found_by_moving_the_joint_the_positive_way() {
    let truth = description();
    let mut file = truth;
    file.joints[Joint::KneeL.index()].sign = -truth.joints[Joint::KneeL.index()].sign;
    let mut bench = Bench::new(truth, file);
    bench.run_ms(100);
    for (joint, expected) in [
        (Joint::KneeL, Direction::Reversed),
        (Joint::HipL, Direction::Right),
    ] {
        let before = bench.check.angle_rad(joint).unwrap();
        bench.turn(joint, 0.2);
        bench.run_ms(20);
        let after = bench.check.angle_rad(joint).unwrap();
        assert_eq!(
            direction(before, after),
            expected,
            "{joint:?}: {before} → {after}"
        );
    }
    // Not moved: said so.
    let before = bench.check.angle_rad(Joint::HipR).unwrap();
    bench.run_ms(20);
    let after = bench.check.angle_rad(Joint::HipR).unwrap();
    assert_eq!(direction(before, after), Direction::DidNotMove);
}

#[test]
fn the_offset_the_check_gives_makes_the_joint_read_its_true_angle() {
    let truth = description();
    let mut file = truth;
    // The user's file says 0.3 rad where the robot has none.
    file.joints[Joint::HipL.index()].zero_offset_rad = 0.3;
    let mut bench = Bench::new(truth, file);
    bench.run_ms(100);
    let reading = bench.check.angle_rad(Joint::HipL).unwrap();
    let true_rad = bench
        .node
        .sim_mut()
        .read_joint(Joint::HipL)
        .unwrap()
        .value
        .angle_rad;
    let offset = zero_offset(file.joint(Joint::HipL), reading, true_rad);
    // The robot has no offset: the one the check gives is the truth's, to the encoder's
    // resolution through a 6:1 gear.
    assert!(offset.abs() < 1e-3, "offset {offset}");
}

#[test]
fn the_check_says_each_odrive_axis_state_and_what_to_do() {
    use footfall_hal::drives::odrive::{self, AxisState, Cmd};
    let mut bench = Bench::new(description(), description());
    bench.run_ms(200);
    // The hip's axis e-stopped by its own input; the knee's calibrating from odrivetool.
    let drives = bench.node.drives_mut().unwrap();
    let estop = odrive::frame_id(2, Cmd::Estop).unwrap();
    drives.hear(0, estop, &[], |_| None, &mut Vec::new());
    drives.run_procedure(Joint::KneeL, AxisState::Other(4), 5_000);
    bench.run_ms(600);
    let lines = bench.check.odrive_lines(bench.now());
    assert_eq!(lines.len(), 4, "{lines:#?}");
    let line = |key: &str| lines.iter().find(|l| l.contains(key)).unwrap().clone();
    let hip = line("joints.hip_l");
    assert!(
        hip.contains("ESTOP_REQUESTED") && hip.contains("restart footfall-controller"),
        "{hip}"
    );
    let knee = line("joints.knee_l");
    assert!(
        knee.contains("MOTOR_CALIBRATION") && knee.contains("wait for it to end"),
        "{knee}"
    );
    assert!(
        line("joints.hip_r").contains("IDLE, no error: ready"),
        "{lines:#?}"
    );
    // The check's torque-off left the calibration running.
    let (state, _) = bench.node.drives().unwrap().axis_state(Joint::KneeL);
    assert_eq!(state, AxisState::Other(4));
}
