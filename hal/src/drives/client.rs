//! The controller's side of the ODrive and MIT drives of a [`RobotBus`]: what to send each
//! cycle, and what their frames say. [`crate::bus::BusRobot`] holds one and sends its frames.
//!
//! ```text
//!  kind    torque on (each cycle)                 torque off (each cycle)      e-stop (latched, 10 Hz)
//!  ODrive  [Clear_Errors] [Set_Controller_Mode   Set_Input_Torque 0           Estop
//!          torque, passthrough] [Set_Axis_State 8] [Set_Axis_State 1 (IDLE)]
//!          Set_Input_Torque τ_motor
//!  MIT     [enter motor mode] command (0,0,0,0,τ) exit motor mode (replied)    exit motor mode
//! ```
//!
//! Brackets: only some cycles. `Clear_Errors` goes before the first closed-loop request of a
//! client, after an operator's clear ([`Drives::operator_clear`]) and after a watchdog trip
//! while torque was off. IDLE goes when torque goes off, then every 100 ms while the axis's
//! heartbeat says closed loop (or none came yet, the first 100 ms after the off cycles begin):
//! an axis that reports idle, its power-up or a calibration started from ODrive's tool is left
//! alone. The zero torque each cycle keeps the axis's
//! setpoint at zero for the next closed loop.
//!
//! An axis's heartbeat reads as one of three conditions ([`AxisCondition`]):
//!
//! ```text
//!  Busy    in a procedure of its own (UNDEFINED or STARTUP_SEQUENCE at power-up, a
//!          calibration; or the INITIALIZING error bit): reads wait, no fault, for at most
//!          PROCEDURE_TIMEOUT_US
//!  Stuck   Busy for longer: a fault, which says so
//!  Fault   ESTOP_REQUESTED raised since the last clear (latched until an operator clear); any
//!          other error once a clear has gone and the closed-loop grace is over; WATCHDOG while
//!          torque is on
//!  Ready   no error; or an error the next closed-loop request clears: one held from before the
//!          client started or the operator's clear, or WATCHDOG_TIMER_EXPIRED while torque is off
//! ```
//!
//! Reading back: `Get_Encoder_Estimates` (turns) and a MIT reply (rad) become the joint's state
//! through [`JointDrive::joint_state`]. A MIT reply of 8 bytes carries the drive's temperature
//! (kept, [`Drives::temperature_c`]) and error code: one other than 0 fails the joint's reads as
//! a drive fault until a reply with 0, or a 6-byte one, comes. A heartbeat that says the axis is not in closed loop
//! 20 ms after it was asked to be, while torque is on, with no error, is a drive that restarted
//! (or dropped out on its own): it holds the joint's reads failing, as a Footfall drive's
//! restart does.

use core::f32::consts::TAU;

use super::description::{Drive, JointDrive, RobotBus};
use super::mit::{self, MitCommand, MitError, MitReply, MitStatus};
use super::odrive::{self, AxisState, Cmd, EncoderEstimates, Heartbeat, OdriveError, axis_error};
use crate::protocol::RawFrame;
use crate::types::{Duration, Instant, Joint, JointState, JointTorques, Sample, ServoTerms};

/// How long an ODrive axis may take to enter closed loop before a heartbeat that says
/// otherwise counts, µs (ODrive enters it within a control period once calibrated).
pub const CLOSED_LOOP_GRACE_US: u64 = 20_000;

/// How long an ODrive axis may stay in a procedure of its own (power-up, calibration) before
/// its joint is a fault, µs: ODrive's full calibration sequence takes some 15 s.
pub const PROCEDURE_TIMEOUT_US: u64 = 30_000_000;

/// How often IDLE is sent again while torque is off and the axis says closed loop, µs (10 Hz).
pub const IDLE_REPEAT_US: u64 = 100_000;

/// The most frames one cycle sends to the drives: four per joint (an ODrive axis's way into
/// closed loop).
pub const MAX_FRAMES: usize = 16;

/// A frame for a drive, and the bus its drive is on (a drive is known by its bus and its
/// identifier together: two buses may each have a drive of one identifier).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DriveFrame {
    /// The bus of the drive it is for.
    pub bus: u8,
    /// The frame.
    pub frame: RawFrame,
}

impl core::ops::Deref for DriveFrame {
    type Target = RawFrame;
    fn deref(&self) -> &RawFrame {
        &self.frame
    }
}

/// The frames of one call, in order, each with its drive's bus.
pub type Frames = heapless::Vec<DriveFrame, MAX_FRAMES>;

/// What a received frame was.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Received {
    /// Not a frame of these drives.
    NotOurs,
    /// A joint's new state.
    State(Joint, JointState),
    /// A MIT drive's reply: the joint's new state, and whether the drive reports a fault (an
    /// 8-byte reply with an error code other than 0; a 6-byte reply reports none).
    MitState {
        /// The joint.
        joint: Joint,
        /// Its state.
        state: JointState,
        /// The drive reports a fault.
        fault: bool,
    },
    /// An ODrive heartbeat: the axis's condition, and whether it dropped out of closed loop.
    Heartbeat {
        /// The joint.
        joint: Joint,
        /// What the heartbeat says of the axis.
        condition: AxisCondition,
        /// Its axis left closed loop while torque was on.
        dropped_out: bool,
    },
    /// A frame of these drives' that the controller does not use (its own commands, as a
    /// drive would see them).
    Ignored,
    /// A frame of these drives' that did not decode.
    Malformed(DriveError),
}

/// What an ODrive axis's heartbeat says of it, for its joint's reads (the module's table).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AxisCondition {
    /// Ready for torque, or holding an error the next closed-loop request clears.
    Ready,
    /// In a procedure of its own (power-up, calibration): reads wait.
    Busy,
    /// In a procedure of its own for [`PROCEDURE_TIMEOUT_US`] or more: a fault.
    Stuck,
    /// A fault: the joint's reads fail.
    Fault,
}

/// A frame that could not be sent or read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DriveError {
    /// ODrive's codec refused it.
    ODrive(Joint, OdriveError),
    /// MIT's codec refused it.
    Mit(Joint, MitError),
}

impl core::fmt::Display for DriveError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DriveError::ODrive(j, e) => write!(f, "{j:?} (ODrive): {e}"),
            DriveError::Mit(j, e) => write!(f, "{j:?} (MIT): {e}"),
        }
    }
}

/// What a bus client keeps for the drives that are not Footfall's: [`Drives`] (any robot), or
/// nothing ([`FootfallOnly`]: a client for Footfall's own robot, on which they then cost nothing,
/// neither memory nor a test in the tick; the board's).
pub trait DriveSet: core::fmt::Debug {
    /// Whether this set runs ODrive and MIT drives.
    const ENABLED: bool;
    /// The set for `robot`.
    fn for_robot(robot: RobotBus) -> Self;
    /// The drives' state, if this set keeps one.
    fn drives(&self) -> Option<&Drives>;
    /// The drives' state, mutably.
    fn drives_mut(&mut self) -> Option<&mut Drives>;
}

/// No ODrive or MIT drives: a joint described with one never has a reading, and every
/// [`crate::bus::BusRobot::poll`] fails with [`crate::bus::BusError::DriveKindUnsupported`].
#[derive(Debug, Clone, Copy, Default)]
pub struct FootfallOnly;

impl DriveSet for FootfallOnly {
    const ENABLED: bool = false;
    fn for_robot(_: RobotBus) -> Self {
        FootfallOnly
    }
    fn drives(&self) -> Option<&Drives> {
        None
    }
    fn drives_mut(&mut self) -> Option<&mut Drives> {
        None
    }
}

impl DriveSet for Drives {
    const ENABLED: bool = true;
    fn for_robot(robot: RobotBus) -> Self {
        Drives::new(robot)
    }
    fn drives(&self) -> Option<&Drives> {
        Some(self)
    }
    fn drives_mut(&mut self) -> Option<&mut Drives> {
        Some(self)
    }
}

/// The state of the foreign drives of a robot, as the controller knows it.
#[derive(Debug, Clone)]
pub struct Drives {
    robot: RobotBus,
    // ODrive: when closed loop was last asked for (None: the axis is meant to be idle).
    closed_loop_since: [Option<Instant>; 4],
    // ODrive: Clear_Errors goes before the next closed-loop request.
    needs_clear: [bool; 4],
    // ODrive: the errors the axis held when a clear was decided on (at the client's start, an
    // operator's clear: its first heartbeat after), which the pending Clear_Errors is for.
    held: [Option<u32>; 4],
    // ODrive: the axis holds an e-stop raised since the last clear; only an operator clears it.
    estop_latched: [bool; 4],
    // ODrive: when IDLE was last sent while torque was off, or the off cycles began.
    last_idle: [Option<Instant>; 4],
    // ODrive: the stamp of the first heartbeat of the procedure the axis is in.
    procedure_since: [Option<Instant>; 4],
    // ODrive: the next step of the axis's bring-up to closed loop.
    up_step: [UpStep; 4],
    // MIT: motor mode was entered.
    motor_mode: [bool; 4],
    // MIT: the status of the last 8-byte reply (temperature, error code).
    mit_status: [Option<Sample<MitStatus>>; 4],
    heartbeats: [Option<Sample<Heartbeat>>; 4],
}

impl Drives {
    /// The drives of `robot` (a validated description), all torque-off. An ODrive axis may hold
    /// an error from before the client started: it is cleared before the first closed loop.
    pub fn new(robot: RobotBus) -> Self {
        Drives {
            robot,
            closed_loop_since: [None; 4],
            needs_clear: [true; 4],
            held: [None; 4],
            estop_latched: [false; 4],
            last_idle: [None; 4],
            procedure_since: [None; 4],
            up_step: [UpStep::Up; 4],
            motor_mode: [false; 4],
            mit_status: [None; 4],
            heartbeats: [None; 4],
        }
    }

    /// Whether any joint has a drive that is not a Footfall drive.
    pub fn any(&self) -> bool {
        !self.foreign().is_empty()
    }

    // The joints present whose drive is not a Footfall drive, copied (the caller changes
    // the state while it goes through them).
    fn foreign(&self) -> heapless::Vec<(Joint, JointDrive), 4> {
        self.robot
            .present()
            .filter(|(_, d)| d.drive != Drive::Footfall)
            .map(|(j, d)| (j, *d))
            .collect()
    }

    /// An operator's clear (the e-stop cleared, a fault reset): every ODrive axis's latched
    /// e-stop is let go, and `Clear_Errors` goes before its next closed-loop request.
    pub fn operator_clear(&mut self) {
        for (joint, d) in self.foreign() {
            if let Drive::ODrive { .. } = d.drive {
                let i = joint.index();
                self.estop_latched[i] = false;
                self.needs_clear[i] = true;
                self.held[i] = None;
            }
        }
    }

    /// What the last heartbeat of `joint`'s ODrive axis says of it at `now` (`None`: not an
    /// ODrive axis, or no heartbeat yet).
    pub fn odrive_condition(&self, joint: Joint, now: Instant) -> Option<AxisCondition> {
        let h = self.heartbeats[joint.index()]?;
        Some(self.condition_of(joint.index(), h.value, h.stamp.max(now)))
    }

    /// The temperature and error code of the last 8-byte reply of `joint`'s MIT drive (`None`:
    /// not a MIT drive, or one that sends 6-byte replies, or no reply yet).
    pub fn mit_status(&self, joint: Joint) -> Option<Sample<MitStatus>> {
        self.mit_status[joint.index()]
    }

    /// The motor temperature `joint`'s MIT drive last reported, °C, for a log ([`Drives::mit_status`]).
    pub fn temperature_c(&self, joint: Joint) -> Option<i8> {
        self.mit_status(joint).map(|s| s.value.temperature_c)
    }

    /// The last heartbeat of the ODrive axis of `joint`.
    pub fn odrive_heartbeat(&self, joint: Joint) -> Option<Sample<Heartbeat>> {
        self.heartbeats[joint.index()]
    }

    /// The frames that apply `torques` (joint N·m) on the foreign drives, at `now`. A torque a
    /// drive cannot take is an error, and nothing is returned: the caller sends torque-off.
    pub fn torque_frames(
        &mut self,
        torques: &JointTorques,
        now: Instant,
    ) -> Result<Frames, DriveError> {
        self.servo_frames(torques, None, now)
    }

    /// [`Drives::torque_frames`], but a MIT drive with [`JointDrive::servo_in_drive`] gets the
    /// servo's `terms` instead of its torque: p_des = θ_d, v_des = 0, kp = k, kd = b (at the
    /// motor: the gains ÷ gear², the sign cancels), τ_ff = 0.
    pub fn servo_frames(
        &mut self,
        torques: &JointTorques,
        terms: Option<&ServoTerms>,
        now: Instant,
    ) -> Result<Frames, DriveError> {
        let mut out = Frames::new();
        // Encode every joint's before changing any state.
        let mut encoded = [[0u8; 8]; 4];
        for (joint, d) in self.foreign() {
            let units = d.drive_torque(torques.get(joint));
            encoded[joint.index()] = match d.drive {
                Drive::Footfall => continue,
                Drive::ODrive { .. } => {
                    let b =
                        odrive::input_torque(units).map_err(|e| DriveError::ODrive(joint, e))?;
                    [b[0], b[1], b[2], b[3], 0, 0, 0, 0]
                }
                Drive::Mit { ranges, .. } => {
                    let command = match terms {
                        Some(t) if d.servo_in_drive => {
                            let i = joint.index();
                            let (p, _) = d.motor_state(JointState {
                                angle_rad: t.target_rad[i],
                                velocity_rad_s: 0.0,
                            });
                            let g2 = d.gear_ratio * d.gear_ratio;
                            MitCommand {
                                position_rad: p,
                                velocity_rad_s: 0.0,
                                kp_nm_per_rad: t.k_nm_per_rad[i] / g2,
                                kd_nm_s_per_rad: t.b_nm_s_per_rad[i] / g2,
                                torque_nm: 0.0,
                            }
                        }
                        _ => MitCommand {
                            torque_nm: units,
                            ..MitCommand::default()
                        },
                    };
                    command
                        .emit(&ranges)
                        .map_err(|e| DriveError::Mit(joint, e))?
                }
            };
        }
        for (joint, d) in self.foreign() {
            let i = joint.index();
            match d.drive {
                Drive::Footfall => {}
                Drive::ODrive { node_id } => {
                    if self.closed_loop_since[i].is_none() {
                        // The grace for the axis's heartbeats runs from here.
                        self.closed_loop_since[i] = Some(now);
                        self.last_idle[i] = None;
                        self.up_step[i] = if self.needs_clear[i] {
                            UpStep::Clear
                        } else {
                            UpStep::Mode
                        };
                    }
                    // One step a cycle: the mailboxes and the bus send by identifier, which
                    // would put the state request (0x07) before the mode (0x0B) and the
                    // clear (0x18) if they went in one cycle; and four axes coming up add one
                    // frame each to a cycle, not three. The torque goes every cycle (an axis
                    // not yet in closed loop ignores it): it is the cycle's frame for the
                    // drive, which a simulated one in lockstep answers.
                    match self.up_step[i] {
                        UpStep::Clear => {
                            push(&mut out, d.bus, odrive_id(node_id, Cmd::ClearErrors), &[0]);
                            self.needs_clear[i] = false;
                            self.held[i] = None;
                            self.up_step[i] = UpStep::Mode;
                        }
                        UpStep::Mode => {
                            push(
                                &mut out,
                                d.bus,
                                odrive_id(node_id, Cmd::SetControllerMode),
                                &odrive::torque_control_mode(),
                            );
                            self.up_step[i] = UpStep::Request;
                        }
                        UpStep::Request => {
                            // The torque goes after it by identifier.
                            push(
                                &mut out,
                                d.bus,
                                odrive_id(node_id, Cmd::SetAxisState),
                                &odrive::axis_state_request(AxisState::ClosedLoopControl),
                            );
                            self.up_step[i] = UpStep::Up;
                        }
                        UpStep::Up => {}
                    }
                    push(
                        &mut out,
                        d.bus,
                        odrive_id(node_id, Cmd::SetInputTorque),
                        &encoded[i][..4],
                    );
                }
                Drive::Mit { drive_id, .. } => {
                    if !self.motor_mode[i] {
                        push(&mut out, d.bus, drive_id, &mit::ENTER_MOTOR_MODE);
                        self.motor_mode[i] = true;
                    }
                    push(&mut out, d.bus, drive_id, &encoded[i]);
                }
            }
        }
        Ok(out)
    }

    /// The frames that remove torque from every foreign drive at `now` (sent each cycle torque
    /// is off): an ODrive axis gets a zero torque, and IDLE when torque goes off and every
    /// [`IDLE_REPEAT_US`] after while its heartbeat says closed loop (or none came yet); a MIT
    /// drive gets exit motor mode, which it answers with its state.
    pub fn off_frames(&mut self, now: Instant) -> Frames {
        let mut out = Frames::new();
        for (joint, d) in self.foreign() {
            let i = joint.index();
            match d.drive {
                Drive::Footfall => {}
                Drive::ODrive { node_id } => {
                    let going_off = self.closed_loop_since[i].take().is_some();
                    // Without a heartbeat yet (a client that starts), the first IDLE waits a
                    // period: an axis powering up or calibrating says so first.
                    let last = *self.last_idle[i].get_or_insert(now);
                    let armed = self.heartbeats[i]
                        .is_none_or(|h| h.value.axis_state == AxisState::ClosedLoopControl);
                    let due = armed
                        && now
                            .checked_duration_since(last)
                            .is_none_or(|elapsed| elapsed >= Duration::from_ticks(IDLE_REPEAT_US));
                    if going_off || due {
                        push(
                            &mut out,
                            d.bus,
                            odrive_id(node_id, Cmd::SetAxisState),
                            &odrive::axis_state_request(AxisState::Idle),
                        );
                        self.last_idle[i] = Some(now);
                    }
                    push(
                        &mut out,
                        d.bus,
                        odrive_id(node_id, Cmd::SetInputTorque),
                        &0f32.to_le_bytes(),
                    );
                }
                Drive::Mit { drive_id, .. } => {
                    self.motor_mode[i] = false;
                    push(&mut out, d.bus, drive_id, &mit::EXIT_MOTOR_MODE);
                }
            }
        }
        out
    }

    /// The frames that stop every foreign drive for an emergency stop (ODrive: `Estop`, which
    /// the axis latches; MIT: exit motor mode); sent when a stop latches and every 100 ms while
    /// it is latched, for drives that start later.
    pub fn stop_frames(&mut self) -> Frames {
        let mut out = Frames::new();
        for (joint, d) in self.foreign() {
            let i = joint.index();
            match d.drive {
                Drive::Footfall => {}
                Drive::ODrive { node_id } => {
                    // The torque-off that follows sends IDLE if torque was on (`Estop` idles
                    // the axis itself); the axis latches the stop, an operator's clear lets
                    // it go.
                    self.estop_latched[i] = true;
                    self.needs_clear[i] = false;
                    push(&mut out, d.bus, odrive_id(node_id, Cmd::Estop), &[]);
                }
                Drive::Mit { drive_id, .. } => {
                    self.motor_mode[i] = false;
                    push(&mut out, d.bus, drive_id, &mit::EXIT_MOTOR_MODE);
                }
            }
        }
        out
    }

    /// The frame to set the present position of `joint`'s drive as its zero, if the drive can
    /// (MIT: the zero command, in rest mode; ODrive 0.6 has no CANSimple command for it).
    pub fn zero_frame(&self, joint: Joint) -> Option<DriveFrame> {
        let d = self.robot.joint(joint);
        match d.drive {
            Drive::Mit { drive_id, .. } => RawFrame::from_parts(drive_id, &mit::SET_ZERO)
                .map(|frame| DriveFrame { bus: d.bus, frame }),
            Drive::Footfall | Drive::ODrive { .. } => None,
        }
    }

    /// What a frame (`id`, `data`) received on bus `bus` at `stamp` says: a drive's frame is
    /// that of the joint whose drive is on that bus with that identifier.
    pub fn receive(&mut self, bus: u8, id: u16, data: &[u8], stamp: Instant) -> Received {
        for (joint, d) in self.foreign() {
            if d.bus != bus {
                continue;
            }
            match d.drive {
                Drive::Footfall => {}
                Drive::ODrive { node_id } => {
                    if id >> 5 != u16::from(node_id) {
                        continue;
                    }
                    return match odrive::split_id(id) {
                        Some((_, Cmd::GetEncoderEstimates)) => {
                            match EncoderEstimates::parse(data) {
                                Ok(e) => Received::State(
                                    joint,
                                    d.joint_state(TAU * e.position_turns, TAU * e.velocity_turns_s),
                                ),
                                Err(e) => Received::Malformed(DriveError::ODrive(joint, e)),
                            }
                        }
                        Some((_, Cmd::Heartbeat)) => match Heartbeat::parse(data) {
                            Ok(h) => self.on_heartbeat(joint, h, stamp),
                            Err(e) => Received::Malformed(DriveError::ODrive(joint, e)),
                        },
                        _ => Received::Ignored,
                    };
                }
                Drive::Mit {
                    drive_id,
                    reply_id,
                    ranges,
                } => {
                    if id == drive_id {
                        return Received::Ignored;
                    }
                    if id != reply_id || data.first() != Some(&(drive_id as u8)) {
                        continue;
                    }
                    return match MitReply::parse(data, &ranges) {
                        Ok(r) => {
                            if let Some(value) = r.status {
                                self.mit_status[joint.index()] = Some(Sample { value, stamp });
                            }
                            Received::MitState {
                                joint,
                                state: d.joint_state(r.position_rad, r.velocity_rad_s),
                                fault: r.status.is_some_and(|s| s.is_fault()),
                            }
                        }
                        Err(e) => Received::Malformed(DriveError::Mit(joint, e)),
                    };
                }
            }
        }
        Received::NotOurs
    }

    fn on_heartbeat(&mut self, joint: Joint, h: Heartbeat, stamp: Instant) -> Received {
        let i = joint.index();
        self.heartbeats[i] = Some(Sample { value: h, stamp });
        let since_request = self.closed_loop_since[i].map(|since| {
            stamp
                .checked_duration_since(since)
                .unwrap_or(Duration::from_ticks(0))
        });
        let in_grace =
            since_request.is_some_and(|d| d < Duration::from_ticks(CLOSED_LOOP_GRACE_US));
        // Out of closed loop with no error to say why: the axis restarted, or dropped out on
        // its own (one with an error is that error's fault).
        let dropped_out = h.axis_state != AxisState::ClosedLoopControl
            && h.axis_error == 0
            && since_request.is_some()
            && !in_grace;
        if h.axis_state.is_procedure() || h.axis_error & axis_error::INITIALIZING != 0 {
            self.procedure_since[i].get_or_insert(stamp);
        } else {
            self.procedure_since[i] = None;
        }
        if self.needs_clear[i] {
            self.held[i].get_or_insert(h.axis_error);
        }
        // A watchdog trip while torque is off (the IDLE came late, or was lost) is cleared at
        // the next closed-loop request.
        if h.axis_error == axis_error::WATCHDOG_TIMER_EXPIRED && since_request.is_none() {
            self.needs_clear[i] = true;
            self.held[i].get_or_insert(h.axis_error);
        }
        // An e-stop raised since the last clear latches: not one the pending clear is for (held
        // when it was decided on), nor one a clear just sent has not reached yet.
        let estop = axis_error::ESTOP_REQUESTED;
        let cleared_next =
            self.needs_clear[i] && self.held[i].is_some_and(|held| held & estop != 0);
        if h.axis_error & estop != 0 && !cleared_next && !in_grace {
            self.estop_latched[i] = true;
        }
        Received::Heartbeat {
            joint,
            condition: self.condition_of(i, h, stamp),
            dropped_out,
        }
    }

    // The module's table, for axis `i`'s heartbeat `h` at `now`.
    fn condition_of(&self, i: usize, h: Heartbeat, now: Instant) -> AxisCondition {
        if self.estop_latched[i] {
            return AxisCondition::Fault;
        }
        if let Some(since) = self.procedure_since[i] {
            let long = now
                .checked_duration_since(since)
                .is_some_and(|d| d >= Duration::from_ticks(PROCEDURE_TIMEOUT_US));
            return if long {
                AxisCondition::Stuck
            } else {
                AxisCondition::Busy
            };
        }
        let in_grace = self.closed_loop_since[i].is_some_and(|since| {
            now.checked_duration_since(since)
                .is_none_or(|d| d < Duration::from_ticks(CLOSED_LOOP_GRACE_US))
        });
        let torque_off = self.closed_loop_since[i].is_none();
        if h.axis_error == 0 || (torque_off && self.needs_clear[i]) || in_grace {
            AxisCondition::Ready
        } else {
            AxisCondition::Fault
        }
    }
}

/// An ODrive axis's way to closed loop, one frame a cycle beside its torque: `Clear_Errors` if
/// it holds an error to clear, `Set_Controller_Mode` (torque, passthrough), `Set_Axis_State`
/// (closed loop).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum UpStep {
    Clear,
    Mode,
    Request,
    Up,
}

fn odrive_id(node_id: u8, cmd: Cmd) -> u16 {
    // A validated description's node id is at most 63.
    odrive::frame_id(node_id, cmd).unwrap_or(0x7FF)
}

fn push(out: &mut Frames, bus: u8, id: u16, data: &[u8]) {
    // At most four frames a joint, four joints: the vector cannot fill; a validated
    // description's identifiers are 11-bit.
    if let Some(frame) = RawFrame::from_parts(id, data) {
        let _ = out.push(DriveFrame { bus, frame });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drives::description::{FootSwitches, MAX_BUSES};
    use crate::drives::mit::MitRanges;
    use crate::types::Topology;

    fn mit_robot(servo_in_drive: bool) -> RobotBus {
        let mit = |id: u16| JointDrive {
            drive: Drive::Mit {
                drive_id: id,
                reply_id: 0x0F0 + id,
                ranges: MitRanges::MINI_CHEETAH,
            },
            sign: -1.0,
            gear_ratio: 2.0,
            velocity_limit_rad_s: 20.0,
            servo_in_drive,
            ..JointDrive::FOOTFALL
        };
        let robot = RobotBus {
            topology: Topology::HipsAndKnees,
            buses: 1,
            joints: [mit(2), mit(3), mit(4), mit(5)],
            boom_bus: 0,
            foot_switches: FootSwitches::Boom,
        };
        assert_eq!(robot.validate(), Ok(()));
        assert!(usize::from(robot.buses) <= MAX_BUSES);
        robot
    }

    // The command the last frame to `drive_id` carries.
    fn command_to(frames: &Frames, drive_id: u16) -> MitCommand {
        let f = frames
            .iter()
            .rev()
            .find(|f| f.raw_id() == drive_id)
            .unwrap();
        MitCommand::parse(f.data().try_into().unwrap(), &MitRanges::MINI_CHEETAH)
    }

    #[test]
    fn a_mit_drive_takes_the_servos_terms_at_the_motor_or_its_torque() {
        let torques = JointTorques([1.0, -2.0, 0.5, 0.0]);
        let terms = ServoTerms {
            target_rad: [0.3, -0.2, 0.1, 0.0],
            k_nm_per_rad: [40.0; 4],
            b_nm_s_per_rad: [2.0; 4],
        };
        let now = Instant::from_ticks(1_000);
        // In the drive: p_des = sign·gear·θ_d, kp = k/gear², kd = b/gear², no feed-forward.
        let mut drives = Drives::new(mit_robot(true));
        let frames = drives.servo_frames(&torques, Some(&terms), now).unwrap();
        assert!(frames.iter().any(|f| f.data() == mit::ENTER_MOTOR_MODE));
        let c = command_to(&frames, 2);
        let step = |range: f32, bits: u32| 2.0 * range / ((1u32 << bits) - 1) as f32;
        assert!((c.position_rad - (-0.6)).abs() <= step(12.5, 16), "{c:?}");
        assert!((c.kp_nm_per_rad - 10.0).abs() <= step(250.0, 12), "{c:?}");
        assert!((c.kd_nm_s_per_rad - 0.5).abs() <= step(2.5, 12), "{c:?}");
        assert!(c.torque_nm.abs() <= step(18.0, 12), "{c:?}");
        // In the controller: the torque at the motor, sign·τ/gear, no gains.
        let mut drives = Drives::new(mit_robot(false));
        let frames = drives.servo_frames(&torques, Some(&terms), now).unwrap();
        let c = command_to(&frames, 3);
        assert!((c.torque_nm - 1.0).abs() <= step(18.0, 12), "{c:?}");
        assert!(c.kp_nm_per_rad.abs() <= step(250.0, 12) && c.kd_nm_s_per_rad.abs() < 0.01);
    }

    #[test]
    fn a_mit_reply_of_eight_bytes_reports_its_fault_and_keeps_its_temperature() {
        let mut drives = Drives::new(mit_robot(false));
        let stamp = Instant::from_ticks(5_000);
        // Drive 2 (reply id 0x0F2): p 0x8000, v 0x800, t 0x7FF; 40 °C; sign −1, gear 2.
        let six = [0x02, 0x80, 0x00, 0x80, 0x07, 0xFF];
        let state = |data: &[u8], drives: &mut Drives| match drives.receive(0, 0x0F2, data, stamp) {
            Received::MitState {
                joint: Joint::HipL,
                state,
                fault,
            } => (state, fault),
            other => panic!("{other:?}"),
        };
        let (short, fault) = state(&six, &mut drives);
        assert!(!fault);
        assert_eq!(drives.temperature_c(Joint::HipL), None);
        let (long, fault) = state(&[0x02, 0x80, 0x00, 0x80, 0x07, 0xFF, 40, 0], &mut drives);
        assert!(!fault);
        assert_eq!(long, short);
        // The joint's angle: −(32768·25/65535 − 12.5)/2, by hand −0.0000954 rad.
        assert!((long.angle_rad + 0.000_095_4).abs() < 1e-6, "{long:?}");
        assert_eq!(drives.temperature_c(Joint::HipL), Some(40));
        assert_eq!(drives.mit_status(Joint::HipL).unwrap().stamp, stamp);
        let (_, fault) = state(&[0x02, 0x80, 0x00, 0x80, 0x07, 0xFF, 0xE2, 5], &mut drives);
        assert!(fault);
        assert_eq!(drives.temperature_c(Joint::HipL), Some(-30));
        // 7 bytes: malformed.
        assert!(matches!(
            drives.receive(0, 0x0F2, &[0x02, 0, 0, 0, 0, 0, 0], stamp),
            Received::Malformed(DriveError::Mit(Joint::HipL, MitError::Length { actual: 7 }))
        ));
    }
}
