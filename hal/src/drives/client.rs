//! The controller's side of the ODrive and MIT drives of a [`RobotBus`]: what to send each
//! cycle, and what their frames say. [`crate::bus::BusRobot`] holds one and sends its frames.
//!
//! ```text
//!  kind    torque on (each cycle)                 torque off (each cycle)    e-stop (latched, 10 Hz)
//!  ODrive  [Clear_Errors] [Set_Controller_Mode   Set_Axis_State 1 (IDLE)    Estop
//!          torque, passthrough] [Set_Axis_State 8] (estimates keep coming)
//!          Set_Input_Torque τ_motor
//!  MIT     [enter motor mode] command (0,0,0,0,τ) exit motor mode (replied)  exit motor mode
//! ```
//!
//! Brackets: only on the way from torque-off. An ODrive axis stopped by `Estop` holds an error
//! until `Clear_Errors`, sent before the next closed-loop request, once an operator cleared the
//! stop. Reading back: `Get_Encoder_Estimates` (turns) and a MIT reply (rad) become the joint's
//! state through [`JointDrive::joint_state`]; an ODrive heartbeat with an axis error is the
//! drive's fault, and one that says the axis is not in closed loop 20 ms after it was asked to
//! be, while torque is on, is a drive that restarted (or dropped out on its own): either holds
//! the joint's reads failing, as a Footfall drive's fault bit and restart do.

use core::f32::consts::TAU;

use super::description::{Drive, JointDrive, RobotBus};
use super::mit::{self, MitCommand, MitError, MitReply};
use super::odrive::{self, AxisState, Cmd, EncoderEstimates, Heartbeat, OdriveError};
use crate::protocol::RawFrame;
use crate::types::{Duration, Instant, Joint, JointState, JointTorques, Sample, ServoTerms};

/// How long an ODrive axis may take to enter closed loop before a heartbeat that says
/// otherwise counts, µs (ODrive enters it within a control period once calibrated).
pub const CLOSED_LOOP_GRACE_US: u64 = 20_000;

/// The most frames one cycle sends to the drives: four per joint (an ODrive axis's way into
/// closed loop).
pub const MAX_FRAMES: usize = 16;

/// The frames of one call, in order.
pub type Frames = heapless::Vec<RawFrame, MAX_FRAMES>;

/// What a received frame was.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Received {
    /// Not a frame of these drives.
    NotOurs,
    /// A joint's new state.
    State(Joint, JointState),
    /// An ODrive heartbeat: the joint's fault, and whether the axis dropped out of closed loop.
    Heartbeat {
        /// The joint.
        joint: Joint,
        /// Its axis reports an error.
        fault: bool,
        /// Its axis left closed loop while torque was on.
        dropped_out: bool,
    },
    /// A frame of these drives' that the controller does not use (its own commands, as a
    /// drive would see them).
    Ignored,
    /// A frame of these drives' that did not decode.
    Malformed(DriveError),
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
    // ODrive: an Estop was sent; Clear_Errors must go before closed loop.
    needs_clear: [bool; 4],
    // MIT: motor mode was entered.
    motor_mode: [bool; 4],
    heartbeats: [Option<Sample<Heartbeat>>; 4],
}

impl Drives {
    /// The drives of `robot` (a validated description), all torque-off.
    pub fn new(robot: RobotBus) -> Self {
        Drives {
            robot,
            closed_loop_since: [None; 4],
            needs_clear: [false; 4],
            motor_mode: [false; 4],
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
                        if self.needs_clear[i] {
                            push(&mut out, odrive_id(node_id, Cmd::ClearErrors), &[0]);
                            self.needs_clear[i] = false;
                        }
                        push(
                            &mut out,
                            odrive_id(node_id, Cmd::SetControllerMode),
                            &odrive::torque_control_mode(),
                        );
                        push(
                            &mut out,
                            odrive_id(node_id, Cmd::SetAxisState),
                            &odrive::axis_state_request(AxisState::ClosedLoopControl),
                        );
                        self.closed_loop_since[i] = Some(now);
                    }
                    push(
                        &mut out,
                        odrive_id(node_id, Cmd::SetInputTorque),
                        &encoded[i][..4],
                    );
                }
                Drive::Mit { drive_id, .. } => {
                    if !self.motor_mode[i] {
                        push(&mut out, drive_id, &mit::ENTER_MOTOR_MODE);
                        self.motor_mode[i] = true;
                    }
                    push(&mut out, drive_id, &encoded[i]);
                }
            }
        }
        Ok(out)
    }

    /// The frames that remove torque from every foreign drive (sent each cycle torque is off:
    /// a lost one is sent again, and a MIT drive answers each with its state).
    pub fn off_frames(&mut self) -> Frames {
        let mut out = Frames::new();
        for (joint, d) in self.foreign() {
            let i = joint.index();
            match d.drive {
                Drive::Footfall => {}
                Drive::ODrive { node_id } => {
                    self.closed_loop_since[i] = None;
                    push(
                        &mut out,
                        odrive_id(node_id, Cmd::SetAxisState),
                        &odrive::axis_state_request(AxisState::Idle),
                    );
                }
                Drive::Mit { drive_id, .. } => {
                    self.motor_mode[i] = false;
                    push(&mut out, drive_id, &mit::EXIT_MOTOR_MODE);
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
                    self.closed_loop_since[i] = None;
                    self.needs_clear[i] = true;
                    push(&mut out, odrive_id(node_id, Cmd::Estop), &[]);
                }
                Drive::Mit { drive_id, .. } => {
                    self.motor_mode[i] = false;
                    push(&mut out, drive_id, &mit::EXIT_MOTOR_MODE);
                }
            }
        }
        out
    }

    /// The frame to set the present position of `joint`'s drive as its zero, if the drive can
    /// (MIT: the zero command, in rest mode; ODrive 0.6 has no CANSimple command for it).
    pub fn zero_frame(&self, joint: Joint) -> Option<RawFrame> {
        match self.robot.joint(joint).drive {
            Drive::Mit { drive_id, .. } => RawFrame::from_parts(drive_id, &mit::SET_ZERO),
            Drive::Footfall | Drive::ODrive { .. } => None,
        }
    }

    /// What a received frame (`id`, `data`) arriving at `stamp` says.
    pub fn receive(&mut self, id: u16, data: &[u8], stamp: Instant) -> Received {
        for (joint, d) in self.foreign() {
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
                            Received::State(joint, d.joint_state(r.position_rad, r.velocity_rad_s))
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
        let dropped_out = h.axis_state != AxisState::ClosedLoopControl
            && self.closed_loop_since[i].is_some_and(|since| {
                stamp
                    .checked_duration_since(since)
                    .is_some_and(|d| d >= Duration::from_ticks(CLOSED_LOOP_GRACE_US))
            });
        Received::Heartbeat {
            joint,
            fault: h.axis_error != 0,
            dropped_out,
        }
    }
}

fn odrive_id(node_id: u8, cmd: Cmd) -> u16 {
    // A validated description's node id is at most 63.
    odrive::frame_id(node_id, cmd).unwrap_or(0x7FF)
}

fn push(out: &mut Frames, id: u16, data: &[u8]) {
    // At most four frames a joint, four joints: the vector cannot fill; a validated
    // description's identifiers are 11-bit.
    if let Some(frame) = RawFrame::from_parts(id, data) {
        let _ = out.push(frame);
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
}
