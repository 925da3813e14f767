//! The simulator as ODrive axes and MIT actuators: each protocol's behaviour that matters to
//! the controller.
//!
//! ```text
//!  ODrive axis (CANSimple 0.6)
//!    Set_Axis_State 8   → closed loop, if it has no error and runs no procedure; 1 → idle
//!                         (which ends a procedure: a calibration is cancelled)
//!    Set_Controller_Mode → torque control (Set_Input_Torque acts only in torque control)
//!    Set_Input_Torque   → the motor torque held, in closed loop; feeds the watchdog
//!    Estop              → idle, with ESTOP_REQUESTED until Clear_Errors
//!    watchdog           → in closed loop, N periods without Set_Input_Torque: idle, WATCHDOG_TIMER_EXPIRED
//!    procedure          power-up (STARTUP_SEQUENCE, INITIALIZING) or a calibration started from
//!                       ODrive's tool: N periods, then idle
//!    errors             kept until Clear_Errors or a power cycle: a controller that restarts
//!                       finds them as the last one left them
//!    sends              Get_Encoder_Estimates each period (turns), Heartbeat every 100 ms
//!  MIT actuator
//!    every frame        → a reply first: its id, the state before the frame acts (rad)
//!    enter / exit motor mode, set zero (in rest mode), or a command (kept; acts in motor mode)
//!    torque             τ = kp (p − θ) + kd (v − θ̇) + τ_ff at the motor, at the period's start
//!    timeout            → in motor mode, N periods without a command: zero torque
//!    replies            6 bytes; 8 with a temperature and an error code once given one
//!                       ([`SimDrives::set_mit_status`]: newer CubeMars firmware's replies)
//! ```
//!
//! Neither hears Footfall's e-stop frame (real ones do not): the controller relays the stop to
//! them in their own protocol ([`footfall_hal::drives::client`]).

use footfall_hal::drives::client::DriveFrame;
use footfall_hal::drives::description::{Drive, RobotBus};
use footfall_hal::drives::mit::{self, MitCommand, MitReply, MitStatus};
use footfall_hal::drives::odrive::{self, AxisState, Cmd, EncoderEstimates, Heartbeat, axis_error};
use footfall_hal::protocol::RawFrame;
use footfall_hal::types::{Joint, JointState};

/// ODrive's `ESTOP_REQUESTED` axis error bit (firmware 0.6, `ODriveError`).
pub const ESTOP_REQUESTED: u32 = axis_error::ESTOP_REQUESTED;
/// ODrive's `WATCHDOG_TIMER_EXPIRED` axis error bit (firmware 0.6, `ODriveError`).
pub const WATCHDOG_TIMER_EXPIRED: u32 = axis_error::WATCHDOG_TIMER_EXPIRED;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Axis {
    state: AxisState,
    error: u32,
    torque_mode: bool,
    torque_motor_nm: f32,
    periods_since_input: u32,
    // Periods left of the procedure the axis runs (its state then is the procedure's).
    procedure_periods: u32,
}

impl Axis {
    const BOOT: Axis = Axis {
        state: AxisState::Idle,
        error: 0,
        torque_mode: false,
        torque_motor_nm: 0.0,
        periods_since_input: 0,
        procedure_periods: 0,
    };
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Actuator {
    motor_mode: bool,
    command: MitCommand,
    // The motor angle that reads as zero (SET_ZERO), rad.
    zero_rad: f32,
    periods_since_command: u32,
}

impl Actuator {
    const BOOT: Actuator = Actuator {
        motor_mode: false,
        command: MitCommand {
            position_rad: 0.0,
            velocity_rad_s: 0.0,
            kp_nm_per_rad: 0.0,
            kd_nm_s_per_rad: 0.0,
            torque_nm: 0.0,
        },
        zero_rad: 0.0,
        periods_since_command: 0,
    };
}

/// What a received frame did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heard {
    /// Not a frame of these drives.
    NotOurs,
    /// A frame of `joint`'s drive; `cycle` if it is that joint's frame of the cycle (a torque,
    /// or a torque-off: what the controller sends each cycle).
    Drive {
        /// The joint.
        joint: Joint,
        /// Whether it completes the joint's part of the cycle.
        cycle: bool,
    },
    /// A frame of a drive's that did not decode.
    Malformed,
}

/// The ODrive and MIT drives of a robot, simulated.
#[derive(Debug, Clone)]
pub struct SimDrives {
    robot: RobotBus,
    axes: [Axis; 4],
    actuators: [Actuator; 4],
    // MIT: the status an 8-byte reply carries; `None`: 6-byte replies.
    mit_status: [Option<MitStatus>; 4],
}

impl SimDrives {
    /// The drives of `robot`, as after power-up: axes idle, actuators in rest mode.
    pub fn new(robot: RobotBus) -> Self {
        SimDrives {
            robot,
            axes: [Axis::BOOT; 4],
            actuators: [Actuator::BOOT; 4],
            mit_status: [None; 4],
        }
    }

    /// `joint`'s MIT actuator answers with 8 bytes carrying `status` (its temperature and error
    /// code), or with 6 (`None`, the default).
    pub fn set_mit_status(&mut self, joint: Joint, status: Option<MitStatus>) {
        self.mit_status[joint.index()] = status;
    }

    /// The description.
    pub fn robot(&self) -> &RobotBus {
        &self.robot
    }

    /// Handles a frame received on bus `bus` (a drive hears its own bus only); replies (a MIT
    /// drive's) go to `out`. `state` reads a joint's state now.
    pub fn hear(
        &mut self,
        bus: u8,
        id: u16,
        data: &[u8],
        state: impl Fn(Joint) -> Option<JointState>,
        out: &mut Vec<DriveFrame>,
    ) -> Heard {
        for (joint, d) in self.robot.present() {
            if d.bus != bus {
                continue;
            }
            let i = joint.index();
            match d.drive {
                Drive::Footfall => {}
                Drive::ODrive { node_id } => {
                    if id >> 5 != u16::from(node_id) {
                        continue;
                    }
                    let axis = &mut self.axes[i];
                    let cycle = match odrive::split_id(id).map(|(_, cmd)| cmd) {
                        Some(Cmd::SetAxisState) => match odrive::parse_axis_state_request(data) {
                            Ok(AxisState::ClosedLoopControl) => {
                                if axis.error == 0 && axis.procedure_periods == 0 {
                                    axis.state = AxisState::ClosedLoopControl;
                                    axis.periods_since_input = 0;
                                }
                                false
                            }
                            // Not the cycle's frame: the controller sends it when torque goes
                            // off and at 10 Hz, its zero torque each cycle.
                            Ok(AxisState::Idle) => {
                                axis.state = AxisState::Idle;
                                axis.procedure_periods = 0;
                                if axis.error == axis_error::INITIALIZING {
                                    axis.error = 0;
                                }
                                false
                            }
                            Ok(_) => false,
                            Err(_) => return Heard::Malformed,
                        },
                        Some(Cmd::SetControllerMode) => {
                            axis.torque_mode = data == odrive::torque_control_mode();
                            false
                        }
                        Some(Cmd::SetInputTorque) => match odrive::parse_input_torque(data) {
                            Ok(t) if t.is_finite() => {
                                axis.torque_motor_nm = t;
                                axis.periods_since_input = 0;
                                true
                            }
                            _ => return Heard::Malformed,
                        },
                        Some(Cmd::Estop) => {
                            axis.state = AxisState::Idle;
                            axis.error |= ESTOP_REQUESTED;
                            false
                        }
                        Some(Cmd::ClearErrors) => {
                            axis.error = 0;
                            false
                        }
                        // Its own heartbeat and estimates (another node's echo), or a command
                        // outside the subset: ignored, as an axis ignores what it does not know.
                        _ => false,
                    };
                    return Heard::Drive { joint, cycle };
                }
                Drive::Mit {
                    drive_id, ranges, ..
                } => {
                    if id != drive_id {
                        continue;
                    }
                    let Ok(bytes) = <[u8; 8]>::try_from(data) else {
                        return Heard::Malformed;
                    };
                    // The reply first: the state before this frame acts.
                    self.reply_of(joint, state(joint), out);
                    let actuator = &mut self.actuators[i];
                    let cycle = match bytes {
                        mit::ENTER_MOTOR_MODE => {
                            actuator.motor_mode = true;
                            actuator.periods_since_command = 0;
                            false
                        }
                        mit::EXIT_MOTOR_MODE => {
                            actuator.motor_mode = false;
                            true
                        }
                        mit::SET_ZERO => {
                            if !actuator.motor_mode
                                && let Some(s) = state(joint)
                            {
                                actuator.zero_rad = d.motor_state(s).0;
                            }
                            false
                        }
                        command => {
                            actuator.command = MitCommand::parse(&command, &ranges);
                            actuator.periods_since_command = 0;
                            true
                        }
                    };
                    return Heard::Drive { joint, cycle };
                }
            }
        }
        Heard::NotOurs
    }

    /// The torque at `joint` (N·m) its drive applies in state `s`; `None` when it applies none
    /// (idle, rest mode, not a drive of these).
    pub fn joint_torque(&self, joint: Joint, s: JointState) -> Option<f32> {
        let d = self.robot.joint(joint);
        let i = joint.index();
        match d.drive {
            Drive::Footfall => None,
            Drive::ODrive { .. } => {
                let axis = &self.axes[i];
                (axis.state == AxisState::ClosedLoopControl && axis.torque_mode)
                    .then(|| d.joint_torque(axis.torque_motor_nm))
            }
            Drive::Mit { ranges, .. } => {
                let a = &self.actuators[i];
                if !a.motor_mode {
                    return None;
                }
                let (p, v) = d.motor_state(s);
                let c = a.command;
                let motor_nm = c.kp_nm_per_rad * (c.position_rad - (p - a.zero_rad))
                    + c.kd_nm_s_per_rad * (c.velocity_rad_s - v)
                    + c.torque_nm;
                // The drive's torque limit, set up as the description's.
                let limit = d.torque_limit_nm;
                Some(
                    d.joint_torque(motor_nm.clamp(-ranges.torque_nm, ranges.torque_nm))
                        .clamp(-limit, limit),
                )
            }
        }
    }

    /// Whether a MIT actuator is in motor mode: its PD law then runs at its own rate (the
    /// simulation's substep) on the true state.
    pub fn any_motor_mode(&self) -> bool {
        self.robot.present().any(|(j, d)| {
            matches!(d.drive, Drive::Mit { .. }) && self.actuators[j.index()].motor_mode
        })
    }

    /// Whether `joint` is a MIT actuator in motor mode.
    pub fn in_motor_mode(&self, joint: Joint) -> bool {
        matches!(self.robot.joint(joint).drive, Drive::Mit { .. })
            && self.actuators[joint.index()].motor_mode
    }

    /// The ODrive axes' `Get_Encoder_Estimates` of states now (every period, as configured
    /// cyclic), to `out`; `silent` joints send nothing.
    pub fn estimates(
        &self,
        state: impl Fn(Joint) -> Option<JointState>,
        silent: &[bool; 4],
        out: &mut Vec<DriveFrame>,
    ) {
        for (joint, d) in self.robot.present() {
            let Drive::ODrive { node_id } = d.drive else {
                continue;
            };
            if silent[joint.index()] {
                continue;
            }
            if let (Some(s), Some(id)) = (
                state(joint),
                odrive::frame_id(node_id, Cmd::GetEncoderEstimates),
            ) {
                let (p, v) = d.motor_state(s);
                let e = EncoderEstimates {
                    position_turns: p / core::f32::consts::TAU,
                    velocity_turns_s: v / core::f32::consts::TAU,
                };
                if let Some(frame) = RawFrame::from_parts(id, &e.emit()) {
                    out.push(DriveFrame { bus: d.bus, frame });
                }
            }
        }
    }

    /// Every MIT actuator's reply for states now (what each last sent, for a robot put in a
    /// new state between trials), to `out`.
    pub fn replies(&self, state: impl Fn(Joint) -> Option<JointState>, out: &mut Vec<DriveFrame>) {
        for (joint, _) in self.robot.present() {
            self.reply_of(joint, state(joint), out);
        }
    }

    // `joint`'s MIT reply for state `s`, if it is a MIT actuator.
    fn reply_of(&self, joint: Joint, s: Option<JointState>, out: &mut Vec<DriveFrame>) {
        let d = self.robot.joint(joint);
        let (
            Drive::Mit {
                drive_id,
                reply_id,
                ranges,
            },
            Some(s),
        ) = (d.drive, s)
        else {
            return;
        };
        let (p, v) = d.motor_state(s);
        let reply = MitReply {
            drive_id: drive_id as u8,
            position_rad: (p - self.actuators[joint.index()].zero_rad)
                .clamp(-ranges.position_rad, ranges.position_rad),
            velocity_rad_s: v.clamp(-ranges.velocity_rad_s, ranges.velocity_rad_s),
            torque_nm: 0.0,
            status: self.mit_status[joint.index()],
        };
        let frame = match reply.status {
            Some(_) => RawFrame::from_parts(reply_id, &reply.emit_with_status(&ranges)),
            None => RawFrame::from_parts(reply_id, &reply.emit(&ranges)),
        };
        if let Some(frame) = frame {
            out.push(DriveFrame { bus: d.bus, frame });
        }
    }

    /// The ODrive axes' heartbeats, to `out`.
    pub fn heartbeats(&self, silent: &[bool; 4], out: &mut Vec<DriveFrame>) {
        for (joint, d) in self.robot.present() {
            let Drive::ODrive { node_id } = d.drive else {
                continue;
            };
            let axis = &self.axes[joint.index()];
            if silent[joint.index()] {
                continue;
            }
            let h = Heartbeat {
                axis_error: axis.error,
                axis_state: axis.state,
                procedure_result: 0,
                trajectory_done: false,
            };
            if let Some(frame) = odrive::frame_id(node_id, Cmd::Heartbeat)
                .and_then(|id| RawFrame::from_parts(id, &h.emit()))
            {
                out.push(DriveFrame { bus: d.bus, frame });
            }
        }
    }

    /// One period passes: the watchdogs count (`watchdog_periods` without a torque command),
    /// and the axes' procedures run.
    pub fn advance(&mut self, watchdog_periods: u32) {
        for axis in &mut self.axes {
            if axis.procedure_periods > 0 {
                axis.procedure_periods -= 1;
                if axis.procedure_periods == 0 {
                    axis.state = AxisState::Idle;
                    axis.error &= !axis_error::INITIALIZING;
                }
            }
            axis.periods_since_input = axis.periods_since_input.saturating_add(1);
            if axis.state == AxisState::ClosedLoopControl
                && axis.periods_since_input >= watchdog_periods
            {
                axis.state = AxisState::Idle;
                axis.error |= WATCHDOG_TIMER_EXPIRED;
            }
        }
        for a in &mut self.actuators {
            a.periods_since_command = a.periods_since_command.saturating_add(1);
            if a.motor_mode && a.periods_since_command >= watchdog_periods {
                a.command = MitCommand::default();
            }
        }
    }

    /// Power-cycles `joint`'s drive: an axis comes back idle with no error, an actuator in
    /// rest mode with its zero lost.
    pub fn reboot(&mut self, joint: Joint) {
        self.axes[joint.index()] = Axis::BOOT;
        self.actuators[joint.index()] = Actuator::BOOT;
    }

    /// `joint`'s ODrive axis runs a procedure of its own in `state` for `periods`, then goes
    /// idle: its power-up (`StartupSequence`, with the INITIALIZING error bit while it runs), or
    /// a calibration started from ODrive's tool (`Other(4)`, MOTOR_CALIBRATION, ...).
    pub fn run_procedure(&mut self, joint: Joint, state: AxisState, periods: u32) {
        let axis = &mut self.axes[joint.index()];
        axis.state = state;
        axis.procedure_periods = periods.max(1);
        if state == AxisState::StartupSequence {
            axis.error |= axis_error::INITIALIZING;
        }
    }

    /// The ODrive axis state of `joint` (tests).
    pub fn axis_state(&self, joint: Joint) -> (AxisState, u32) {
        let a = &self.axes[joint.index()];
        (a.state, a.error)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use footfall_hal::drives::description::{FootSwitches, JointDrive};
    use footfall_hal::drives::mit::MitRanges;
    use footfall_hal::types::Topology;

    fn robot() -> RobotBus {
        let odrive = |node_id| JointDrive {
            drive: Drive::ODrive { node_id },
            ..JointDrive::FOOTFALL
        };
        let mit = |drive_id: u16| JointDrive {
            drive: Drive::Mit {
                drive_id,
                reply_id: 0x0F0 + drive_id,
                ranges: MitRanges::MINI_CHEETAH,
            },
            ..JointDrive::FOOTFALL
        };
        let r = RobotBus {
            topology: Topology::HipsAndKnees,
            buses: 1,
            joints: [odrive(2), odrive(3), mit(4), mit(5)],
            boom_bus: 0,
            foot_switches: FootSwitches::Boom,
        };
        assert_eq!(r.validate(), Ok(()));
        r
    }

    const S: JointState = JointState {
        angle_rad: 0.2,
        velocity_rad_s: -1.0,
    };

    fn send(d: &mut SimDrives, id: u16, data: &[u8]) -> (Heard, Vec<DriveFrame>) {
        let mut out = Vec::new();
        let heard = d.hear(0, id, data, |_| Some(S), &mut out);
        (heard, out)
    }

    fn id(node: u8, cmd: Cmd) -> u16 {
        odrive::frame_id(node, cmd).unwrap()
    }

    #[test]
    fn an_odrive_axis_applies_torque_only_in_closed_loop_torque_control_and_its_watchdog_trips() {
        let mut d = SimDrives::new(robot());
        let torque = odrive::input_torque(1.5).unwrap();
        // Idle: the torque is kept, not applied.
        send(&mut d, id(2, Cmd::SetInputTorque), &torque);
        assert_eq!(d.joint_torque(Joint::HipL, S), None);
        send(
            &mut d,
            id(2, Cmd::SetAxisState),
            &odrive::axis_state_request(AxisState::ClosedLoopControl),
        );
        // Closed loop, but not in torque control yet.
        assert_eq!(d.joint_torque(Joint::HipL, S), None);
        send(
            &mut d,
            id(2, Cmd::SetControllerMode),
            &odrive::torque_control_mode(),
        );
        assert_eq!(d.joint_torque(Joint::HipL, S), Some(1.5));
        // No Set_Input_Torque for the watchdog's periods: idle, with the error.
        for _ in 0..9 {
            d.advance(10);
        }
        assert_eq!(d.axis_state(Joint::HipL), (AxisState::ClosedLoopControl, 0));
        d.advance(10);
        assert_eq!(
            d.axis_state(Joint::HipL),
            (AxisState::Idle, WATCHDOG_TIMER_EXPIRED)
        );
        assert_eq!(d.joint_torque(Joint::HipL, S), None);
        // An axis with an error refuses closed loop until Clear_Errors.
        send(
            &mut d,
            id(2, Cmd::SetAxisState),
            &odrive::axis_state_request(AxisState::ClosedLoopControl),
        );
        assert_eq!(d.axis_state(Joint::HipL).0, AxisState::Idle);
        send(&mut d, id(2, Cmd::ClearErrors), &[0]);
        send(
            &mut d,
            id(2, Cmd::SetAxisState),
            &odrive::axis_state_request(AxisState::ClosedLoopControl),
        );
        assert_eq!(d.axis_state(Joint::HipL), (AxisState::ClosedLoopControl, 0));
        // Estop: idle, latched.
        send(&mut d, id(2, Cmd::Estop), &[]);
        assert_eq!(
            d.axis_state(Joint::HipL),
            (AxisState::Idle, ESTOP_REQUESTED)
        );
        // The other axis never heard any of it.
        assert_eq!(d.axis_state(Joint::KneeL), (AxisState::Idle, 0));
    }

    #[test]
    fn a_mit_actuator_answers_every_frame_with_the_state_before_it_acts() {
        let mut d = SimDrives::new(robot());
        let ranges = MitRanges::MINI_CHEETAH;
        let command = MitCommand {
            torque_nm: 2.0,
            ..MitCommand::default()
        }
        .emit(&ranges)
        .unwrap();
        // In rest mode a command is answered, and kept, but gives no torque.
        let (heard, out) = send(&mut d, 4, &command);
        assert_eq!(
            heard,
            Heard::Drive {
                joint: Joint::HipR,
                cycle: true
            }
        );
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].raw_id(), 0x0F4);
        let reply = MitReply::parse(out[0].data(), &ranges).unwrap();
        assert_eq!(reply.drive_id, 4);
        assert!(
            (reply.position_rad - 0.2).abs() < 1e-3 && (reply.velocity_rad_s + 1.0).abs() < 0.05
        );
        assert_eq!(d.joint_torque(Joint::HipR, S), None);
        // Enter motor mode (not the cycle's frame), then the command acts: τ_ff, within a step.
        let (heard, _) = send(&mut d, 4, &mit::ENTER_MOTOR_MODE);
        assert_eq!(
            heard,
            Heard::Drive {
                joint: Joint::HipR,
                cycle: false
            }
        );
        send(&mut d, 4, &command);
        let t = d.joint_torque(Joint::HipR, S).unwrap();
        assert!((t - 2.0).abs() < 0.01, "{t}");
        // The PD terms: kp (p − θ) − kd θ̇, at the drive's own state.
        let pd = MitCommand {
            position_rad: 0.5,
            kp_nm_per_rad: 10.0,
            kd_nm_s_per_rad: 0.5,
            ..MitCommand::default()
        }
        .emit(&ranges)
        .unwrap();
        send(&mut d, 4, &pd);
        let t = d.joint_torque(Joint::HipR, S).unwrap();
        let expected = 10.0 * (0.5 - S.angle_rad) - 0.5 * S.velocity_rad_s;
        // The drive's limit, the joint's 5 N·m, does not bind here.
        assert!((t - expected).abs() < 0.05, "{t} vs {expected}");
        // Exit motor mode: no torque; the other actuator was never addressed.
        send(&mut d, 4, &mit::EXIT_MOTOR_MODE);
        assert_eq!(d.joint_torque(Joint::HipR, S), None);
        assert!(!d.in_motor_mode(Joint::KneeR));
    }

    #[test]
    fn a_mit_actuator_given_a_status_answers_eight_bytes_with_it() {
        let mut d = SimDrives::new(robot());
        let ranges = MitRanges::MINI_CHEETAH;
        let (_, six) = send(&mut d, 4, &mit::EXIT_MOTOR_MODE);
        assert_eq!(six[0].data().len(), 6);
        d.set_mit_status(
            Joint::HipR,
            Some(MitStatus {
                temperature_c: 41,
                error_code: 2,
            }),
        );
        let (_, eight) = send(&mut d, 4, &mit::EXIT_MOTOR_MODE);
        let data = eight[0].data();
        assert_eq!(data.len(), 8);
        // The state's 6 bytes as before, then 41 °C and code 2.
        assert_eq!(&data[..6], six[0].data());
        assert_eq!(&data[6..], &[41, 2]);
        let reply = MitReply::parse(data, &ranges).unwrap();
        assert!(reply.status.unwrap().is_fault());
        // The other actuator still answers 6.
        let (_, other) = send(&mut d, 5, &mit::EXIT_MOTOR_MODE);
        assert_eq!(other[0].data().len(), 6);
    }
}
