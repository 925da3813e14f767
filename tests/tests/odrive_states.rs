//! ODrive axes in the states real ones are in when a controller meets them: an error held from
//! before the controller started, an e-stop raised by something else, a watchdog trip after
//! torque-off, a power-up or a calibration under way. The bus client the runner and the board
//! use, on the in-memory bus, against the simulator's ODrive axes (`footfall_sim::can_node::
//! drives`), which keep their errors across a controller's restart as ODrive does.
//!
//! References: ODrive's state machine as the simulator plays it (an axis with an error refuses
//! closed loop until `Clear_Errors`; `Estop` latches ESTOP_REQUESTED; the watchdog trips an
//! armed axis that gets no torque; IDLE ends a procedure); a joint "walks" when its axis is in
//! closed loop applying the torque asked for.

use footfall_hal::bus::{BusConfig, BusError, BusRobot};
use footfall_hal::drives::description::{Drive, FootSwitches, JointDrive, RobotBus};
use footfall_hal::drives::odrive::{self, AxisState, Cmd};
use footfall_hal::embedded_can::nb::Can;
use footfall_hal::protocol::RawFrame;
use footfall_hal::robot::{JointEncoders, JointMotors};
use footfall_hal::types::{Instant, Joint, JointState, JointTorques, Topology};
use footfall_sim::can_node::drives::{ESTOP_REQUESTED, SimDrives, WATCHDOG_TIMER_EXPIRED};
use footfall_sim::can_node::{MemoryBus, MemoryPort};

// The simulated axis's watchdog, periods (the node's default: 10 ms at 1 kHz).
const WATCHDOG_PERIODS: u32 = 10;
const TORQUE_NM: f32 = 1.5;
const STATE: JointState = JointState {
    angle_rad: 0.1,
    velocity_rad_s: 0.0,
};

fn robot() -> RobotBus {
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

/// The bus, the axes on their port, and the cycle count (1 ms each).
struct Rig {
    bus: MemoryBus,
    axes_port: MemoryPort,
    axes: SimDrives,
    ms: u64,
    // Frames from the controller are lost (a bus glitch) while set.
    deaf: bool,
}

impl Rig {
    fn new() -> Rig {
        let bus = MemoryBus::new();
        let axes_port = bus.port();
        Rig {
            bus,
            axes_port,
            axes: SimDrives::new(robot()),
            ms: 0,
            deaf: false,
        }
    }

    /// A controller (re)started: a client on a port of its own.
    fn controller(&self) -> BusRobot<MemoryPort> {
        BusRobot::new(self.bus.port(), BusConfig::with_robot(robot()))
    }

    /// One cycle: the controller polls and commands (`torque`: on, else off), the axes hear
    /// it, run a period, and send their heartbeats every 100 ms and their estimates.
    fn cycle(&mut self, c: &mut BusRobot<MemoryPort>, torque: bool) -> Result<(), String> {
        self.ms += 1;
        let now = Instant::from_ticks(self.ms * 1_000);
        let _ = c.poll(now);
        let sent = if torque {
            c.set_torques(&JointTorques([TORQUE_NM; 4]))
        } else {
            c.torque_off()
        };
        let mut replies = Vec::new();
        while let Ok(frame) = self.axes_port.receive() {
            if self.deaf {
                continue;
            }
            let raw = RawFrame::from_can(&frame).unwrap();
            self.axes
                .hear(0, raw.raw_id(), raw.data(), |_| Some(STATE), &mut replies);
        }
        self.axes.advance(WATCHDOG_PERIODS);
        if self.ms.is_multiple_of(100) {
            self.axes.heartbeats(&[false; 4], &mut replies);
        }
        self.axes
            .estimates(|_| Some(STATE), &[false; 4], &mut replies);
        for frame in replies {
            self.axes_port.transmit(&frame.to_can().unwrap()).unwrap();
        }
        sent.map_err(|e| e.to_string())
    }

    fn cycles(&mut self, c: &mut BusRobot<MemoryPort>, n: u32, torque: bool) {
        for _ in 0..n {
            let _ = self.cycle(c, torque);
        }
    }

    /// Whether `joint`'s axis applies the torque asked for.
    fn walks(&self, joint: Joint) -> bool {
        self.axes.joint_torque(joint, STATE) == Some(TORQUE_NM)
    }

    fn all_walk(&self) -> bool {
        Joint::ALL.iter().all(|&j| self.walks(j))
    }
}

#[test]
fn an_axis_holding_an_error_from_before_the_controller_started_is_cleared_and_walks() {
    let mut rig = Rig::new();
    // A controller that e-stopped the axes, then was stopped (the operator restarts it).
    {
        let mut old = rig.controller();
        rig.cycles(&mut old, 200, true);
        assert!(rig.all_walk());
        old.send_emergency_stop(footfall_hal::protocol::ErrorCode::None)
            .unwrap();
        rig.cycles(&mut old, 200, false);
    }
    for j in Joint::ALL {
        assert_eq!(rig.axes.axis_state(j), (AxisState::Idle, ESTOP_REQUESTED));
    }
    // The restarted controller: the held e-stop is no fault at rest, and its first trial clears
    // it and walks.
    let mut c = rig.controller();
    rig.cycles(&mut c, 500, false);
    for j in Joint::ALL {
        assert!(c.read_joint(j).is_ok(), "{j:?}: {:?}", c.read_joint(j));
    }
    rig.cycles(&mut c, 200, true);
    assert!(rig.all_walk(), "{:?}", rig.axes.axis_state(Joint::HipL));
    for j in Joint::ALL {
        assert!(c.read_joint(j).is_ok(), "{j:?}");
    }
}

#[test]
fn an_e_stop_raised_on_the_axis_stays_latched_until_an_operator_clear_then_walks() {
    let mut rig = Rig::new();
    let mut c = rig.controller();
    rig.cycles(&mut c, 200, true);
    assert!(rig.all_walk());
    // The knee's axis is e-stopped by something else (its own e-stop input, another tool).
    let estop = odrive::frame_id(3, Cmd::Estop).unwrap();
    rig.axes
        .hear(0, estop, &[], |_| Some(STATE), &mut Vec::new());
    rig.cycles(&mut c, 200, true);
    assert!(matches!(
        c.read_joint(Joint::KneeL),
        Err(BusError::DriveFault(Joint::KneeL))
    ));
    // Rest and another trial do not clear it: the axis stays e-stopped, the joint refused.
    rig.cycles(&mut c, 500, false);
    rig.cycles(&mut c, 500, true);
    assert_eq!(
        rig.axes.axis_state(Joint::KneeL),
        (AxisState::Idle, ESTOP_REQUESTED)
    );
    assert!(c.read_joint(Joint::KneeL).is_err());
    assert!(rig.walks(Joint::HipL), "the other axes carry on");
    // The operator clears it: the next trial walks.
    rig.cycles(&mut c, 10, false);
    c.clear_emergency_stop();
    rig.cycles(&mut c, 200, true);
    assert!(rig.all_walk(), "{:?}", rig.axes.axis_state(Joint::KneeL));
    assert!(c.read_joint(Joint::KneeL).is_ok());
}

#[test]
fn a_watchdog_trip_after_torque_off_recovers_at_the_next_trial() {
    let mut rig = Rig::new();
    let mut c = rig.controller();
    rig.cycles(&mut c, 200, true);
    assert!(rig.all_walk());
    // Torque goes off, but the axes hear nothing for a while (the IDLE and the zero torques
    // lost): their watchdogs trip.
    rig.deaf = true;
    rig.cycles(&mut c, 50, false);
    rig.deaf = false;
    for j in Joint::ALL {
        assert_eq!(
            rig.axes.axis_state(j),
            (AxisState::Idle, WATCHDOG_TIMER_EXPIRED)
        );
    }
    // At rest the trip is no fault; the next trial clears it and walks.
    rig.cycles(&mut c, 500, false);
    for j in Joint::ALL {
        assert!(c.read_joint(j).is_ok(), "{j:?}: {:?}", c.read_joint(j));
    }
    rig.cycles(&mut c, 200, true);
    assert!(rig.all_walk());
}

#[test]
fn an_axis_powering_up_is_waited_for_and_its_procedure_is_not_cancelled() {
    let mut rig = Rig::new();
    // The axes power up with the controller: a 3 s startup sequence (calibration at power-up).
    for j in Joint::ALL {
        rig.axes.run_procedure(j, AxisState::StartupSequence, 3_000);
    }
    let mut c = rig.controller();
    rig.cycles(&mut c, 1_000, false);
    for j in Joint::ALL {
        assert!(
            matches!(c.read_joint(j), Err(BusError::DriveBusy(_))),
            "{j:?}: {:?}",
            c.read_joint(j)
        );
        // Still starting: no IDLE cut it short.
        assert_eq!(rig.axes.axis_state(j).0, AxisState::StartupSequence);
    }
    // It ends on its own; the joints read, nothing latched, and the trial walks.
    rig.cycles(&mut c, 2_200, false);
    for j in Joint::ALL {
        assert_eq!(rig.axes.axis_state(j), (AxisState::Idle, 0));
        assert!(c.read_joint(j).is_ok(), "{j:?}: {:?}", c.read_joint(j));
    }
    rig.cycles(&mut c, 200, true);
    assert!(rig.all_walk());
}

#[test]
fn a_calibration_started_from_odrives_tool_runs_to_its_end_while_torque_is_off() {
    let mut rig = Rig::new();
    let mut c = rig.controller();
    rig.cycles(&mut c, 300, false);
    // MOTOR_CALIBRATION (4), 2 s, started from odrivetool as `footfall-controller check` runs.
    rig.axes
        .run_procedure(Joint::HipR, AxisState::Other(4), 2_000);
    rig.cycles(&mut c, 1_900, false);
    assert_eq!(rig.axes.axis_state(Joint::HipR).0, AxisState::Other(4));
    rig.cycles(&mut c, 200, false);
    assert_eq!(rig.axes.axis_state(Joint::HipR), (AxisState::Idle, 0));
}
