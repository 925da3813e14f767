//! The controller over the CAN protocol, without a kernel: the firmware controller on
//! `footfall_hal::bus::BusRobot` and the simulator on `footfall_sim::can_node::CanNode`, joined
//! by an in-memory bus, against the same controller on the `SimRobot` directly, for up to 2 s
//! (the trial ends, identically in both runs, at 1.64 s with the fixed θ_act = 0.2 rad).
//!
//! The reference run reproduces what the protocol specifies by hand, without any bus code: each
//! reading is sampled when a COMMAND arrives and before its torque acts (so a tick sees the
//! state one period old), the boom is sampled on every second COMMAND, readings are rounded to
//! the codec's steps (0.1 mrad, 0.01 rad/s, 10 µm, 0.1 mm), torques to 1 mN·m. If the bus path
//! is a faithful transport, both runs give the same sensors and the same torques at every tick:
//! "no change to the controller's code over the bus".

use footfall_firmware::controller::{Controller, ControllerConfig, Event, FixedPlacement, Mode};
use footfall_hal::bus::{BusConfig, BusRobot};
use footfall_hal::protocol::schedule::{LOAD_BUDGET, LoadMeter};
use footfall_hal::protocol::signals::{Angle, HipX, HipZ, Torque, Velocity};
use footfall_hal::protocol::{Message, RawFrame};
use footfall_hal::robot::{Boom, FootContacts, JointEncoders, JointMotors, apply, read_sensors};
use footfall_hal::types::{
    Command, HipPosition, Instant, JointState, JointTorques, Leg, Sample, Sensors, Topology,
};
use footfall_sim::can_node::{CanNode, MemoryBus, MemoryPort, NodeConfig};
use footfall_sim::experiments::walk::InitialStep;
use footfall_sim::model::RobotModel;
use footfall_sim::robot::SimRobot;
use footfall_tests::five_link_sim;

/// The control period, µs.
const PERIOD_US: u64 = 1_000;
/// 2 s of walking.
const TICKS: u64 = 2_000;
/// The shortest run the tests accept: 1.5 s of walking (the fixed placement walks 1.64 s).
const MIN_TICKS: usize = 1_500;
/// The fixed foot placement, rad (the value `tests/tests/closed_loop.rs` walks with).
const THETA_ACT_RAD: f32 = 0.2;

fn controller() -> Controller<FixedPlacement> {
    let mut config = ControllerConfig::five_link();
    config.gait.steps_per_trial = None;
    let mut controller = Controller::new(
        config,
        FixedPlacement {
            theta_act_rad: THETA_ACT_RAD,
        },
    );
    controller
        .start_trial(InitialStep::default().trial_start())
        .unwrap();
    controller
}

/// One tick of a run: what the controller read and what it commanded.
#[derive(Debug, Clone, PartialEq)]
struct Tick {
    sensors: Sensors,
    command: Command,
    /// The torques the simulated motors applied over the period that followed, N·m.
    applied_nm: [f64; 4],
    touchdowns: u32,
}

fn quantise_joint(s: JointState) -> JointState {
    JointState {
        angle_rad: Angle::from_rad(s.angle_rad).unwrap().rad(),
        velocity_rad_s: Velocity::from_rad_s(s.velocity_rad_s).unwrap().rad_s(),
    }
}

fn quantise_hip(h: HipPosition) -> HipPosition {
    HipPosition {
        x_m: HipX::from_m(h.x_m).unwrap().m(),
        z_m: HipZ::from_m(h.z_m).unwrap().m(),
    }
}

fn quantise_command(command: &Command) -> JointTorques {
    match command {
        Command::Torques(t) => JointTorques(t.0.map(|nm| Torque::from_nm(nm).unwrap().nm())),
        Command::TorqueOff => JointTorques([0.0; 4]),
    }
}

fn touchdowns(events: &[Event]) -> u32 {
    events
        .iter()
        .filter(|e| matches!(e, Event::Touchdown { .. }))
        .count() as u32
}

/// What the drives and the boom would sample from `sim` now (unquantised), by the HAL reads.
struct Snapshot {
    joints: [JointState; 4],
    contacts: [bool; 2],
    hip: HipPosition,
}

fn snapshot(sim: &mut SimRobot) -> Snapshot {
    let mut joints = [JointState::default(); 4];
    for &j in Topology::HipsAndKnees.joints() {
        joints[j.index()] = sim.read_joint(j).unwrap().value;
    }
    Snapshot {
        joints,
        contacts: Leg::BOTH.map(|leg| sim.read_contact(leg).unwrap().value),
        hip: sim.read_hip().unwrap().value,
    }
}

/// The reference: the controller on the `SimRobot` directly, with the protocol's timing and
/// quantisation done by hand. Also returns the unquantised readings of every tick.
fn in_process() -> (Vec<Tick>, Vec<Snapshot>) {
    let mut sim = five_link_sim();
    let mut controller = controller();
    let mut log = Vec::new();
    let mut raw = Vec::new();
    // Cycle 0: the torque-off COMMAND that starts the bus: sample (boom too), then one period.
    let mut sampled = snapshot(&mut sim);
    let mut hip = Sample {
        value: quantise_hip(sampled.hip),
        stamp: Instant::from_ticks(PERIOD_US),
    };
    sim.torque_off().unwrap();
    sim.step().unwrap();
    for k in 1..=TICKS {
        let now = Instant::from_ticks(k * PERIOD_US);
        // The readings of cycle k-1 arrived before tick k; the boom's only on even cycles.
        if (k - 1) % 2 == 0 {
            hip = Sample {
                value: quantise_hip(sampled.hip),
                stamp: now,
            };
        }
        let sensors = Sensors {
            now,
            topology: Topology::HipsAndKnees,
            joints: sampled.joints.map(|j| Sample {
                value: quantise_joint(j),
                stamp: now,
            }),
            contacts: sampled.contacts.map(|c| Sample {
                value: c,
                stamp: now,
            }),
            hip,
        };
        let out = controller.tick(now, &sensors);
        // Cycle k: the nodes sample, then the command acts for one period.
        let next = snapshot(&mut sim);
        match out.command {
            Command::Torques(_) => sim.set_torques(&quantise_command(&out.command)).unwrap(),
            Command::TorqueOff => sim.torque_off().unwrap(),
        }
        sim.step().unwrap();
        log.push(Tick {
            sensors,
            command: out.command,
            applied_nm: sim.last_applied_torques(),
            touchdowns: touchdowns(&out.events),
        });
        raw.push(sampled);
        sampled = next;
        if controller.mode() != Mode::Walking {
            break;
        }
    }
    (log, raw)
}

/// The same controller over the bus: `BusRobot` ⇄ in-memory bus ⇄ `CanNode` in lockstep.
fn over_the_bus() -> (Vec<Tick>, LoadMeter, u64, BusRobot<MemoryPort>) {
    let bus = MemoryBus::new();
    let mut robot = BusRobot::new(bus.port(), BusConfig::new(Topology::HipsAndKnees));
    let mut node = CanNode::new(bus.port(), five_link_sim(), NodeConfig::default());
    let mut controller = controller();
    let mut meter = LoadMeter::new();
    let mut log = Vec::new();
    // Cycle 0: torque-off starts the cycle.
    robot.torque_off().unwrap();
    node.poll().unwrap();
    let mut elapsed_us = PERIOD_US;
    for k in 1..=TICKS {
        let now = Instant::from_ticks(k * PERIOD_US);
        robot.poll(now).unwrap();
        let sensors = read_sensors(&mut robot).unwrap();
        let out = controller.tick(now, &sensors);
        apply(&mut robot, &out.command).unwrap();
        assert_eq!(node.poll().unwrap(), 1, "tick {k}: one COMMAND per cycle");
        log.push(Tick {
            sensors,
            command: out.command,
            applied_nm: node.sim().last_applied_torques(),
            touchdowns: touchdowns(&out.events),
        });
        elapsed_us += PERIOD_US;
        if controller.mode() != Mode::Walking {
            break;
        }
    }
    for frame in bus.take_log() {
        meter.record(&RawFrame::from_can(&frame).unwrap());
    }
    (log, meter, elapsed_us, robot)
}

#[test]
fn the_controller_over_the_bus_reads_and_commands_exactly_what_it_does_in_process() {
    let (reference, raw) = in_process();
    let (bus, _, _, robot) = over_the_bus();
    assert_eq!(
        bus.len(),
        reference.len(),
        "the runs ended at different ticks"
    );
    // With the bus's one-period sampling latency, θ_act = 0.2 rad alone walks 1.6 s before the
    // trial ends; both runs end at the same tick, which the tick-by-tick check below covers.
    assert!(
        bus.len() >= MIN_TICKS,
        "the trial ended after {} ticks",
        bus.len()
    );
    let steps: u32 = bus.iter().map(|t| t.touchdowns).sum();
    assert!(steps >= 4, "only {steps} touchdowns in 2 s: not walking");
    for (k, (b, r)) in bus.iter().zip(&reference).enumerate() {
        assert_eq!(b, r, "tick {}", k + 1);
    }
    // Within the codec's quantisation of the true readings: half a step each.
    for (t, s) in bus.iter().zip(&raw) {
        for &j in Topology::HipsAndKnees.joints() {
            let got = t.sensors.joints[j.index()].value;
            let truth = s.joints[j.index()];
            assert!((got.angle_rad - truth.angle_rad).abs() <= 0.5e-4 + 1e-6);
            assert!((got.velocity_rad_s - truth.velocity_rad_s).abs() <= 0.5e-2 + 1e-5);
        }
        assert_eq!(
            t.sensors.contacts.map(|c| c.value),
            s.contacts,
            "foot switches"
        );
        // The applied torque is the command to 1 mN·m (limits apply to both alike).
        if let Command::Torques(cmd) = t.command {
            for j in Topology::HipsAndKnees.joints() {
                let i = j.index();
                let limit = RobotModel::five_link().torque_limit_nm(*j);
                let expected = f64::from(cmd.0[i]).clamp(-limit, limit);
                assert!((t.applied_nm[i] - expected).abs() <= 0.5e-3 + 1e-6);
            }
        }
    }
    assert_eq!(robot.stats().malformed, 0);
}

#[test]
fn the_measured_bus_load_of_a_walk_is_within_the_budget() {
    let (log, meter, elapsed_us, _) = over_the_bus();
    assert!(
        log.len() >= MIN_TICKS,
        "the trial ended after {} ticks",
        log.len()
    );
    // Per cycle: one COMMAND, four drive frames, half a boom frame, plus heartbeats.
    let frames_per_cycle = meter.frames() as f64 / (elapsed_us / PERIOD_US) as f64;
    assert!((5.5..5.6).contains(&frames_per_cycle), "{frames_per_cycle}");
    let load = meter.worst_case_load(elapsed_us);
    assert!(load <= LOAD_BUDGET, "worst-case load {load}");
    assert!(meter.load(elapsed_us) <= load);
    println!(
        "measured load {:.1} %, worst case {:.1} % over {} frames",
        100.0 * meter.load(elapsed_us),
        100.0 * load,
        meter.frames()
    );
}

#[test]
fn every_frame_on_the_wire_decodes() {
    let bus = MemoryBus::new();
    let mut robot = BusRobot::new(bus.port(), BusConfig::new(Topology::HipsAndKnees));
    let mut node = CanNode::new(bus.port(), five_link_sim(), NodeConfig::default());
    robot.torque_off().unwrap();
    for k in 1..=300 {
        node.poll().unwrap();
        robot.poll(Instant::from_ticks(k * PERIOD_US)).unwrap();
        robot.torque_off().unwrap();
    }
    let log = bus.take_log();
    assert!(log.len() > 300 * 5);
    for frame in log {
        Message::parse(&RawFrame::from_can(&frame).unwrap()).unwrap();
    }
}
