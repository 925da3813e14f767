//! Bring-up of a new robot: `footfall-controller check --bus robot-bus.toml` and
//! `footfall-controller zero JOINT --bus robot-bus.toml`.
//!
//! ```text
//!  check   torque off on every drive, every cycle (ODrive: a zero torque, IDLE while it says
//!            closed loop, a calibration left alone; MIT: rest mode, which answers)
//!          finds every node: a joint or the boom that has not answered in 0.5 s is named, with
//!            what to look at for its kind
//!          reads each ODrive axis's heartbeat: one line an axis, its state and errors, and what
//!            to run or set
//!          prints each joint's angle and velocity, the foot switches and the hip, 10 times a s
//!          guided (a terminal): for each joint, "move it the positive way" → does the angle
//!            grow? (else: sign = -1); "hold it at zero" → the zero_offset_rad to write
//!  zero    MIT: the drive's own zero (rest mode, then its zero command), read back;
//!          ODrive 0.6 and Footfall's drives have none over CAN: the zero_offset_rad to write
//! ```
//!
//! [`Check`] is the loop's state, generic over the driver, so the tests run it against the
//! simulator's drives on the in-memory bus; [`direction`] and [`zero_offset`] are the two
//! judgements the operator is walked through.

use std::fmt::Write as _;

use footfall_hal::bus::{BusConfig, BusRobot, StampedReceive};
use footfall_hal::drives::client::{AxisCondition, PROCEDURE_TIMEOUT_US};
use footfall_hal::drives::description::{Drive, JointDrive, RobotBus, joint_key};
use footfall_hal::drives::odrive::axis_error;
use footfall_hal::robot::{Boom, FootContacts, JointEncoders, JointMotors};
use footfall_hal::types::{Duration, Instant, Joint, Leg, Sample};

/// A node is missing when it has not answered for this long, µs.
pub const MISSING_AFTER_US: u64 = 500_000;
/// Less movement than this, rad, is "it did not move" in the direction check.
pub const MOVED_RAD: f32 = 0.05;

/// Who did not answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Missing {
    /// A joint's drive.
    Joint(Joint),
    /// The boom board (the hip position and, with `foot_switches = "boom"`, the switches).
    Boom,
}

/// The bring-up loop: the bus client with every drive torque-off.
pub struct Check<C: StampedReceive> {
    robot: BusRobot<C>,
    description: RobotBus,
    interfaces: Vec<String>,
}

impl<C: StampedReceive> Check<C> {
    /// The check of `description` on `can` (its buses, as [`footfall_hal::drives::routed`]
    /// joins them); `interfaces` names them for the messages.
    pub fn new(can: C, description: RobotBus, interfaces: Vec<String>) -> Self {
        Check {
            robot: BusRobot::new(can, BusConfig::with_robot(description)),
            description,
            interfaces,
        }
    }

    /// One cycle at `now`: what arrived is read, and torque-off is sent to every drive (a MIT
    /// drive answers it with its state; an ODrive axis and a Footfall drive report anyway).
    pub fn cycle(&mut self, now: Instant) {
        let _ = self.robot.poll(now);
        let _ = self.robot.torque_off();
    }

    /// The bus client (its readings, heartbeats, counters).
    pub fn robot(&mut self) -> &mut BusRobot<C> {
        &mut self.robot
    }

    /// The latest reading of `joint`, if it answered at all (stamp 0 is never).
    pub fn angle_rad(&mut self, joint: Joint) -> Option<f32> {
        self.robot
            .read_joint(joint)
            .ok()
            .filter(|s| s.stamp.as_ticks() > 0)
            .map(|s| s.value.angle_rad)
    }

    /// The nodes that have not answered within [`MISSING_AFTER_US`] of `now`.
    pub fn missing(&mut self, now: Instant) -> Vec<Missing> {
        let fresh = |stamp: Instant| {
            stamp.as_ticks() > 0
                && now
                    .checked_duration_since(stamp)
                    .is_some_and(|d| d < Duration::from_ticks(MISSING_AFTER_US))
        };
        let mut missing = Vec::new();
        for (joint, _) in self.description.present() {
            // A drive that reports a fault answers: its fault is another line.
            let answered = match self.robot.read_joint(joint) {
                Ok(s) => fresh(s.stamp),
                Err(_) => true,
            };
            if !answered {
                missing.push(Missing::Joint(joint));
            }
        }
        if !self.robot.read_hip().is_ok_and(|s| fresh(s.stamp)) {
            missing.push(Missing::Boom);
        }
        missing
    }

    /// What to look at for a node that does not answer.
    pub fn advice(&self, missing: Missing) -> String {
        let iface = |bus: u8| {
            self.interfaces
                .get(usize::from(bus))
                .map_or("?", String::as_str)
                .to_string()
        };
        match missing {
            Missing::Boom => format!(
                "the boom board (on {}): no BOOM_FEEDBACK — check its power and its CAN wiring",
                iface(self.description.boom_bus)
            ),
            Missing::Joint(joint) => {
                let d = self.description.joint(joint);
                let what = match d.drive {
                    Drive::Footfall => "a Footfall drive: no DRIVE_FEEDBACK — check its power, \
                                        wiring and termination"
                        .to_string(),
                    Drive::ODrive { node_id } => format!(
                        "ODrive node {node_id}: no Get_Encoder_Estimates — check its power, \
                         axis.config.can.node_id = {node_id}, the bitrate (1 Mbit/s) and \
                         axis.config.can.encoder_msg_rate_ms = 1"
                    ),
                    Drive::Mit {
                        drive_id, reply_id, ..
                    } => format!(
                        "MIT drive {drive_id:#05x}: no reply on {reply_id:#05x} — check its \
                         power, its CAN id and master id in the vendor's tool, and that it is \
                         in MIT mode"
                    ),
                };
                format!("joints.{} (on {}): {what}", joint_key(joint), iface(d.bus))
            }
        }
    }

    /// One line for each ODrive axis at `now`: its state and errors as its last heartbeat says,
    /// and what the operator runs or sets.
    pub fn odrive_lines(&self, now: Instant) -> Vec<String> {
        let mut lines = Vec::new();
        let Some(drives) = self.robot.drives() else {
            return lines;
        };
        for (joint, d) in self.description.present() {
            let Drive::ODrive { node_id } = d.drive else {
                continue;
            };
            let head = format!("joints.{} (ODrive node {node_id})", joint_key(joint));
            let Some(h) = drives.odrive_heartbeat(joint) else {
                lines.push(format!(
                    "{head}: no heartbeat — set axis.config.can.heartbeat_msg_rate_ms = 100 \
                     (the controller reads the axis's errors and state from it)"
                ));
                continue;
            };
            let (state, error) = (h.value.axis_state, h.value.axis_error);
            let names: Vec<&str> = axis_error::names(error).collect();
            let errors = if error == 0 {
                "no error".to_string()
            } else if names.is_empty() {
                format!("error {error:#010x}")
            } else {
                format!("error {error:#010x} ({})", names.join(", "))
            };
            let what = match drives.odrive_condition(joint, now) {
                Some(AxisCondition::Busy) => format!(
                    "running a procedure of its own: wait for it to end (at most {} s)",
                    PROCEDURE_TIMEOUT_US / 1_000_000
                ),
                Some(AxisCondition::Stuck) => format!(
                    "in a procedure for {} s or more: look at it in odrivetool \
                     (odrv{node_id}.axis0.procedure_result, dump_errors), stop it with \
                     axis.requested_state = AXIS_STATE_IDLE, or turn off its \
                     axis.config.startup_* flags",
                    PROCEDURE_TIMEOUT_US / 1_000_000
                ),
                _ if error & axis_error::ESTOP_REQUESTED != 0 => "e-stopped: release what \
                     raised it (the boom board's button, the axis's e-stop input), then \
                     restart footfall-controller, which clears the axis before its first \
                     closed loop (or run clear_errors() in odrivetool)"
                    .to_string(),
                _ if error == axis_error::WATCHDOG_TIMER_EXPIRED => "its watchdog tripped \
                     while torque was off: the controller clears it at the next trial; \
                     nothing to do"
                    .to_string(),
                _ if error != 0 => "see dump_errors() in odrivetool and fix the cause; \
                     the controller clears what the axis holds before its first closed loop, \
                     an error that comes back is a fault"
                    .to_string(),
                _ if state == footfall_hal::drives::odrive::AxisState::ClosedLoopControl => {
                    "in closed loop with torque off: the controller sends IDLE at 10 Hz; if it \
                     stays, another program is commanding it"
                        .to_string()
                }
                _ => "ready for torque (axis.config.enable_watchdog and \
                     controller.config.enable_torque_mode_vel_limit as the README's ODrive \
                     setup says)"
                    .to_string(),
            };
            lines.push(format!("{head}: {}, {errors}: {what}", state.name()));
        }
        lines
    }

    /// One line of every reading: the joints' angles and velocities, the switches, the hip.
    pub fn status_line(&mut self) -> String {
        let mut line = String::new();
        for (joint, _) in self.description.present() {
            match self.robot.read_joint(joint) {
                Ok(Sample { value, stamp }) if stamp.as_ticks() > 0 => {
                    let _ = write!(
                        line,
                        "{} {:+.3} rad {:+.2} rad/s  ",
                        joint_key(joint),
                        value.angle_rad,
                        value.velocity_rad_s
                    );
                }
                Ok(_) => {
                    let _ = write!(line, "{} —  ", joint_key(joint));
                }
                Err(e) => {
                    let _ = write!(line, "{} {e}  ", joint_key(joint));
                }
            }
        }
        for leg in [Leg::Left, Leg::Right] {
            let c = match self.robot.read_contact(leg) {
                Ok(s) if s.stamp.as_ticks() > 0 => {
                    if s.value {
                        "down"
                    } else {
                        "up"
                    }
                }
                _ => "—",
            };
            let _ = write!(
                line,
                "foot_{} {c}  ",
                if leg == Leg::Left { 'l' } else { 'r' }
            );
        }
        match self.robot.read_hip() {
            Ok(s) if s.stamp.as_ticks() > 0 => {
                let _ = write!(line, "hip x {:.3} m z {:.3} m", s.value.x_m, s.value.z_m);
            }
            _ => line.push_str("hip —"),
        }
        line
    }
}

/// What a joint's reading did when the operator moved it the positive way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// The angle grew: the sign is right.
    Right,
    /// The angle fell: the description's sign is the wrong one.
    Reversed,
    /// It moved less than [`MOVED_RAD`].
    DidNotMove,
}

/// The verdict of the direction check from the angle before and after the move.
pub fn direction(before_rad: f32, after_rad: f32) -> Direction {
    let moved = after_rad - before_rad;
    if moved.abs() < MOVED_RAD {
        Direction::DidNotMove
    } else if moved > 0.0 {
        Direction::Right
    } else {
        Direction::Reversed
    }
}

/// The `zero_offset_rad` that makes `reading_rad` (taken with `drive`'s present offset, the
/// joint held where its angle is `true_rad`) read `true_rad`.
pub fn zero_offset(drive: &JointDrive, reading_rad: f32, true_rad: f32) -> f32 {
    drive.zero_offset_rad + (true_rad - reading_rad)
}

/// How to hold `joint` for its zero, and which way is positive (Table III's angles).
pub fn pose_words(joint: Joint) -> (&'static str, &'static str) {
    if joint.is_knee() {
        (
            "the knee straight (shin in line with the thigh)",
            "bend the knee (the foot moves back)",
        )
    } else {
        (
            "the thigh hanging straight down",
            "swing the leg back (the foot moves behind the hip)",
        )
    }
}
