//! A robot's bus description: which drive sits on each joint, on which bus, and how its units
//! map to the joint's.
//!
//! [`RobotBus`] is the no_std form the bus client runs with; `robot-bus.toml` (feature `toml`,
//! [`super::file`]) is how a user writes it. [`RobotBus::builtin`] is Footfall's own robot: every
//! joint a Footfall drive, one bus, the foot switches in the drives' feedback. It is what runs
//! when no file is given.
//!
//! A joint's angle and torque against its drive's (motor side, SI units):
//!
//! ```text
//!   θ_joint = sign · θ_motor / gear + zero_offset        θ̇_joint = sign · θ̇_motor / gear
//!   τ_motor = sign · τ_joint / gear                      (÷ torque constant if the drive takes A)
//! ```
//!
//! An ODrive or MIT joint's torque goes to its drive in f32, in the drive's own codec (ODrive's
//! f32 N·m; MIT's 12 bits over ±T_MAX): Footfall's i16 COMMAND slot (±32.767 N·m) carries only
//! Footfall drives' torques.
//!
//! A drive is known by its bus and its identifier together: two buses may each have an ODrive
//! axis of one node id (or a MIT drive of one id), two joints to the controller.
//!
//! [`RobotBus::validate`] refuses what cannot work, each with the fix named: identifiers that
//! collide with each other or with Footfall's own on the same bus, a MIT drive that answers on
//! the e-stop's identifier 0x000, encoding ranges that cannot carry the joint's limits, a
//! gear, sign or limit that is not a number.

use core::fmt;

use super::mit::MitRanges;
use super::odrive::MAX_NODE_ID;
use crate::protocol::ids::{Filter, MessageId, Role};
use crate::types::{Joint, JointState, Leg, Topology};

/// The protocol a joint's drive speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DriveKind {
    /// Footfall's own ([`crate::protocol`]).
    Footfall,
    /// ODrive's CANSimple, in torque control.
    ODrive,
    /// The MIT mini-cheetah protocol ([`super::mit`]).
    Mit,
}

/// The drive a leg's foot switch is wired to: its most distal joint's.
pub const fn switch_drive(topology: Topology, leg: Leg) -> Joint {
    match topology {
        Topology::HipsAndKnees => Joint::knee(leg),
        Topology::HipsOnly => Joint::hip(leg),
    }
}

/// How many CAN interfaces a robot may use (one per leg; the NUCLEO-F446RE has CAN1 and CAN2).
pub const MAX_BUSES: usize = 2;

/// The drive on a joint, and its address.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// A drive speaking Footfall's protocol ([`crate::protocol`]): its identifiers follow from
    /// the joint.
    Footfall,
    /// An ODrive axis (CANSimple 0.6) with this node id (`axis.config.can.node_id`).
    ODrive {
        /// 0..=63.
        node_id: u8,
    },
    /// A MIT-protocol actuator: commands on `drive_id`, replies on `reply_id` (its "CAN master
    /// id"), with the model's encoding ranges.
    Mit {
        /// The actuator's CAN id, 1..=0x7FF.
        drive_id: u16,
        /// The identifier its replies come on.
        reply_id: u16,
        /// The model's P_MAX, V_MAX, T_MAX, KP and KD ranges.
        ranges: MitRanges,
    },
}

impl Drive {
    /// The kind.
    pub const fn kind(&self) -> DriveKind {
        match self {
            Drive::Footfall => DriveKind::Footfall,
            Drive::ODrive { .. } => DriveKind::ODrive,
            Drive::Mit { .. } => DriveKind::Mit,
        }
    }
}

/// One joint's drive and the map between its units and the joint's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointDrive {
    /// The drive and its address.
    pub drive: Drive,
    /// Which bus (0 or 1) it is on.
    pub bus: u8,
    /// +1, or −1 where the motor turns the other way from the joint's positive direction.
    pub sign: f32,
    /// The joint's angle when the motor reads zero, rad.
    pub zero_offset_rad: f32,
    /// Motor turns per joint turn (1 for direct drive).
    pub gear_ratio: f32,
    /// For a drive that takes current instead of torque, its torque constant, N·m/A (at the
    /// motor). Every kind described here takes N·m (ODrive 0.6 in torque control, MIT; a
    /// Footfall drive joint N·m): [`RobotBus::validate`] refuses it on each.
    pub torque_constant_nm_per_a: Option<f32>,
    /// The most torque the drive is set up to give, at the joint, N·m.
    pub torque_limit_nm: f32,
    /// The fastest the drive is set up to turn, at the joint, rad/s.
    pub velocity_limit_rad_s: f32,
    /// Eq. (8) runs in the drive (a MIT drive: the controller sends θ_d, k and b each tick),
    /// not in the controller.
    pub servo_in_drive: bool,
}

impl JointDrive {
    /// A Footfall drive on bus 0, units as the joint's, with the drive's 5 N·m.
    pub const FOOTFALL: JointDrive = JointDrive {
        drive: Drive::Footfall,
        bus: 0,
        sign: 1.0,
        zero_offset_rad: 0.0,
        gear_ratio: 1.0,
        torque_constant_nm_per_a: None,
        torque_limit_nm: 5.0,
        velocity_limit_rad_s: 40.0,
        servo_in_drive: false,
    };

    /// The joint's state from the motor's angle (rad) and velocity (rad/s).
    pub fn joint_state(&self, motor_rad: f32, motor_rad_s: f32) -> JointState {
        JointState {
            angle_rad: self.sign * motor_rad / self.gear_ratio + self.zero_offset_rad,
            velocity_rad_s: self.sign * motor_rad_s / self.gear_ratio,
        }
    }

    /// The motor's angle (rad) and velocity (rad/s) of a joint state: the inverse of
    /// [`JointDrive::joint_state`] (the simulator's drives).
    pub fn motor_state(&self, joint: JointState) -> (f32, f32) {
        (
            self.sign * (joint.angle_rad - self.zero_offset_rad) * self.gear_ratio,
            self.sign * joint.velocity_rad_s * self.gear_ratio,
        )
    }

    /// What to send the drive for `joint_nm` at the joint: N·m at the motor, or A.
    pub fn drive_torque(&self, joint_nm: f32) -> f32 {
        let motor_nm = self.sign * joint_nm / self.gear_ratio;
        match self.torque_constant_nm_per_a {
            Some(kt) => motor_nm / kt,
            None => motor_nm,
        }
    }

    /// The joint torque of what a drive was sent: the inverse of [`JointDrive::drive_torque`].
    pub fn joint_torque(&self, drive_units: f32) -> f32 {
        let motor_nm = match self.torque_constant_nm_per_a {
            Some(kt) => drive_units * kt,
            None => drive_units,
        };
        self.sign * motor_nm * self.gear_ratio
    }
}

/// What the controller may ask of a joint, for [`RobotBus::check_mit_demands`]: the angles its
/// limits allow, and the largest servo gains of eq. (8) it uses there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointDemand {
    /// The joint's lower angle limit, rad.
    pub angle_min_rad: f32,
    /// The joint's upper angle limit, rad.
    pub angle_max_rad: f32,
    /// The largest stiffness k, N·m/rad (at the joint).
    pub k_max_nm_per_rad: f32,
    /// The largest damping b, N·m·s/rad (at the joint).
    pub b_max_nm_s_per_rad: f32,
}

/// Which node reports the foot switches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FootSwitches {
    /// A Footfall drive of each leg, in its feedback (the knee's, the hip's on the 3-link
    /// robot): Footfall's own robot.
    Drives,
    /// The boom board, in a 7th byte of its feedback (500 Hz; on its own 2 ms clock when no
    /// joint is a Footfall drive, as there is no `COMMAND` to answer).
    Boom,
}

/// A robot's bus: its joints' drives, the boom board's bus, where the foot switches come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotBus {
    /// The robot.
    pub topology: Topology,
    /// How many buses (1 or 2).
    pub buses: u8,
    /// Per joint ([`Joint::index`]); a joint the topology lacks is ignored.
    pub joints: [JointDrive; 4],
    /// The bus of the boom board (and the tool).
    pub boom_bus: u8,
    /// Where the foot switches come from.
    pub foot_switches: FootSwitches,
}

impl RobotBus {
    /// Footfall's own robot: Footfall drives, one bus, the switches in the drives' feedback.
    pub const fn builtin(topology: Topology) -> RobotBus {
        RobotBus {
            topology,
            buses: 1,
            joints: [JointDrive::FOOTFALL; 4],
            boom_bus: 0,
            foot_switches: FootSwitches::Drives,
        }
    }

    /// The drive of `joint`.
    pub fn joint(&self, joint: Joint) -> &JointDrive {
        &self.joints[joint.index()]
    }

    /// Whether any joint present has a Footfall drive: then the controller sends `COMMAND`.
    pub fn any_footfall(&self) -> bool {
        self.present().any(|(_, d)| d.drive == Drive::Footfall)
    }

    /// Whether every joint present is a Footfall drive on bus 0 (the client's fast path).
    pub fn all_footfall(&self) -> bool {
        self.present()
            .all(|(_, d)| d.drive == Drive::Footfall && d.bus == 0)
    }

    /// The joints present and their drives.
    pub fn present(&self) -> impl Iterator<Item = (Joint, &JointDrive)> {
        self.topology
            .joints()
            .iter()
            .map(|&j| (j, &self.joints[j.index()]))
    }

    /// The receive filters of `role` on `bus`: the protocol's ([`Role::filters`]) and what
    /// the ODrive and MIT drives there send (the controller) or are sent (the simulator's
    /// drives, [`Role::Node`]).
    pub fn filters(&self, role: Role, bus: u8) -> heapless::Vec<Filter, 16> {
        let mut v: heapless::Vec<Filter, 16> = role.filters().iter().copied().collect();
        for (_, d) in self.present().filter(|(_, d)| d.bus == bus) {
            let f = match (d.drive, role) {
                (Drive::Footfall, _) | (_, Role::Monitor) => continue,
                // An axis's 32 identifiers: its heartbeat and estimates, or its commands.
                (Drive::ODrive { node_id }, _) => Filter {
                    id: u16::from(node_id) << 5,
                    mask: 0x7E0,
                },
                (Drive::Mit { reply_id, .. }, Role::Controller) => Filter::exact(reply_id),
                (Drive::Mit { drive_id, .. }, Role::Node) => Filter::exact(drive_id),
            };
            if !v.contains(&f) {
                // 4 joints: the vector cannot fill.
                let _ = v.push(f);
            }
        }
        v
    }

    /// Whether a Footfall drive, or the boom, is on `bus`: then Footfall's identifiers are in
    /// use there.
    fn footfall_on(&self, bus: u8) -> bool {
        self.boom_bus == bus
            || self
                .present()
                .any(|(_, d)| d.bus == bus && d.drive == Drive::Footfall)
    }

    /// Checks the description; the first problem found, with its fix.
    pub fn validate(&self) -> Result<(), DescriptionError> {
        if !(1..=MAX_BUSES as u8).contains(&self.buses) {
            return Err(DescriptionError::Buses { count: self.buses });
        }
        if self.boom_bus >= self.buses {
            return Err(DescriptionError::NoSuchBus {
                what: Owner::Boom,
                bus: self.boom_bus,
                buses: self.buses,
            });
        }
        for (joint, d) in self.present() {
            self.validate_joint(joint, d)?;
        }
        if self.foot_switches == FootSwitches::Drives {
            for leg in [Leg::Left, Leg::Right] {
                let joint = switch_drive(self.topology, leg);
                if self.joint(joint).drive != Drive::Footfall {
                    return Err(DescriptionError::SwitchesOnForeignDrive { joint });
                }
            }
        }
        // Every identifier each joint's drive uses, against every other's on the same bus: the
        // client and the routing tell drives apart by bus and identifier.
        let present: heapless::Vec<(Joint, JointDrive), 4> =
            self.present().map(|(j, d)| (j, *d)).collect();
        for (i, &(a, da)) in present.iter().enumerate() {
            for &(b, db) in present[i + 1..].iter().filter(|(_, db)| db.bus == da.bus) {
                for (lo, hi, reply) in id_ranges(&da.drive) {
                    for (lo2, hi2, reply2) in id_ranges(&db.drive) {
                        // MIT drives may share a reply id (CubeMars' master id): the first
                        // byte of a reply names the drive.
                        let shared_reply =
                            reply && reply2 && mit_low_byte(&da.drive) != mit_low_byte(&db.drive);
                        if lo <= hi2 && lo2 <= hi && !shared_reply {
                            return Err(DescriptionError::Collision {
                                first: a,
                                second: b,
                                bus: da.bus,
                                id: lo.max(lo2),
                            });
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// Checks each MIT joint against what the controller may ask of it (`demands`, in
    /// [`Joint::ALL`] order), which the description alone does not say: P_MAX must carry the
    /// joint's angle limits to the motor (`sign`, `zero_offset_rad`, `gear_ratio`: a reply past
    /// it cannot say where the motor is, a target past it cannot be sent), and with
    /// `servo = "drive"` the servo's gains at the motor, k/gear² and b/gear², must be within
    /// KP_MAX and KD_MAX. The first problem found, with its fix.
    pub fn check_mit_demands(&self, demands: &[JointDemand; 4]) -> Result<(), DescriptionError> {
        for (joint, d) in self.present() {
            let Drive::Mit { ranges, .. } = d.drive else {
                continue;
            };
            let demand = demands[joint.index()];
            let (lo, hi) = (demand.angle_min_rad, demand.angle_max_rad);
            // |θ − zero_offset|·gear at either end: the motor's angle there, either sign (a NaN
            // limit is kept: `f32::max` would drop it).
            let (at_lo, at_hi) = (
                d.gear_ratio * (lo - d.zero_offset_rad).abs(),
                d.gear_ratio * (hi - d.zero_offset_rad).abs(),
            );
            let needed_rad = if at_lo.is_nan() || at_lo > at_hi {
                at_lo
            } else {
                at_hi
            };
            // A NaN is not within: refused.
            if needed_rad.is_nan() || needed_rad > ranges.position_rad {
                return Err(DescriptionError::MitPosition {
                    joint,
                    min_rad: lo,
                    max_rad: hi,
                    needed_rad,
                    p_max_rad: ranges.position_rad,
                });
            }
            if !d.servo_in_drive {
                continue;
            }
            let gear_sq = d.gear_ratio * d.gear_ratio;
            for (field, gain, range) in [
                ("kp_max", demand.k_max_nm_per_rad, ranges.kp_max_nm_per_rad),
                (
                    "kd_max",
                    demand.b_max_nm_s_per_rad,
                    ranges.kd_max_nm_s_per_rad,
                ),
            ] {
                let motor = gain / gear_sq;
                if motor.is_nan() || motor > range {
                    return Err(DescriptionError::MitGain {
                        joint,
                        field,
                        gain,
                        motor,
                        range,
                    });
                }
            }
        }
        Ok(())
    }

    fn validate_joint(&self, joint: Joint, d: &JointDrive) -> Result<(), DescriptionError> {
        let bad = |field: &'static str, value: f32, expected: &'static str| {
            Err(DescriptionError::Field {
                joint,
                field,
                value,
                expected,
            })
        };
        if d.bus >= self.buses {
            return Err(DescriptionError::NoSuchBus {
                what: Owner::Joint(joint),
                bus: d.bus,
                buses: self.buses,
            });
        }
        #[expect(clippy::float_cmp, reason = "a sign is exactly 1 or -1")]
        let signed = d.sign == 1.0 || d.sign == -1.0;
        if !signed {
            return bad("sign", d.sign, "1 or -1");
        }
        if !d.zero_offset_rad.is_finite() {
            return bad("zero_offset_rad", d.zero_offset_rad, "a finite angle");
        }
        if !(d.gear_ratio.is_finite() && d.gear_ratio > 0.0) {
            return bad(
                "gear_ratio",
                d.gear_ratio,
                "motor turns per joint turn, > 0",
            );
        }
        if let Some(kt) = d.torque_constant_nm_per_a
            && !(kt.is_finite() && kt > 0.0)
        {
            return bad("torque_constant_nm_per_a", kt, "N·m/A, > 0");
        }
        if d.torque_constant_nm_per_a.is_some()
            && matches!(d.drive, Drive::ODrive { .. } | Drive::Mit { .. })
        {
            return Err(DescriptionError::TorqueConstant { joint });
        }
        if !(d.torque_limit_nm.is_finite() && d.torque_limit_nm > 0.0) {
            return bad(
                "torque_limit_nm",
                d.torque_limit_nm,
                "N·m at the joint, > 0",
            );
        }
        if !(d.velocity_limit_rad_s.is_finite() && d.velocity_limit_rad_s > 0.0) {
            return bad(
                "velocity_limit_rad_s",
                d.velocity_limit_rad_s,
                "rad/s at the joint, > 0",
            );
        }
        if d.servo_in_drive && d.drive.kind() != DriveKind::Mit {
            return Err(DescriptionError::ServoInDrive { joint });
        }
        match d.drive {
            Drive::Footfall => {
                if d.bus != self.boom_bus {
                    return Err(DescriptionError::FootfallOffBoomBus { joint });
                }
                let identity = (d.sign, d.zero_offset_rad, d.gear_ratio) == (1.0, 0.0, 1.0);
                if !identity || d.torque_constant_nm_per_a.is_some() {
                    return Err(DescriptionError::FootfallUnits { joint });
                }
            }
            Drive::ODrive { node_id } => {
                if node_id > MAX_NODE_ID {
                    return Err(DescriptionError::OdriveNodeId { joint, node_id });
                }
            }
            Drive::Mit {
                drive_id,
                reply_id,
                ranges,
            } => {
                if ranges.validate().is_err() {
                    let (field, value) = [
                        ("p_max_rad", ranges.position_rad),
                        ("v_max_rad_s", ranges.velocity_rad_s),
                        ("t_max_nm", ranges.torque_nm),
                        ("kp_max", ranges.kp_max_nm_per_rad),
                        ("kd_max", ranges.kd_max_nm_s_per_rad),
                    ]
                    .into_iter()
                    .find(|(_, v)| !(v.is_finite() && *v > 0.0))
                    .unwrap_or(("t_max_nm", ranges.torque_nm));
                    return bad(field, value, "the model's range, > 0");
                }
                for (field, id) in [("drive_id", drive_id), ("reply_id", reply_id)] {
                    if id == 0 || id > 0x7FF {
                        return Err(DescriptionError::MitId { joint, field, id });
                    }
                }
                if drive_id == reply_id {
                    return Err(DescriptionError::MitId {
                        joint,
                        field: "reply_id",
                        id: reply_id,
                    });
                }
                // The torque the joint may need, at the motor, within T_MAX.
                let motor_nm = d.torque_limit_nm / d.gear_ratio;
                let motor_units = match d.torque_constant_nm_per_a {
                    Some(kt) => motor_nm / kt,
                    None => motor_nm,
                };
                if motor_units > ranges.torque_nm {
                    return Err(DescriptionError::MitRange {
                        joint,
                        field: "t_max_nm",
                        needed: motor_units,
                        range: ranges.torque_nm,
                    });
                }
                let motor_rad_s = d.velocity_limit_rad_s * d.gear_ratio;
                if motor_rad_s > ranges.velocity_rad_s {
                    return Err(DescriptionError::MitRange {
                        joint,
                        field: "v_max_rad_s",
                        needed: motor_rad_s,
                        range: ranges.velocity_rad_s,
                    });
                }
            }
        }
        // The controller's e-stop and heartbeat go on every bus; the rest of Footfall's
        // identifiers where Footfall nodes are.
        let everywhere = [
            crate::protocol::ids::EMERGENCY_STOP,
            crate::protocol::ids::HEARTBEAT_BASE
                + u16::from(crate::protocol::ids::Node::Controller.id()),
        ];
        for (lo, hi, _) in id_ranges(&d.drive) {
            if let Some(&id) = everywhere.iter().find(|&&id| (lo..=hi).contains(&id)) {
                return Err(DescriptionError::FootfallCollision {
                    joint,
                    bus: d.bus,
                    id,
                });
            }
        }
        if self.footfall_on(d.bus) {
            for (lo, hi, _) in id_ranges(&d.drive) {
                if let Some(id) = MessageId::ALL
                    .iter()
                    .map(|m| m.raw())
                    .find(|&id| (lo..=hi).contains(&id))
                {
                    return Err(DescriptionError::FootfallCollision {
                        joint,
                        bus: d.bus,
                        id,
                    });
                }
            }
        }
        Ok(())
    }
}

// The low byte of a MIT drive's id: the first byte of its replies.
fn mit_low_byte(drive: &Drive) -> Option<u8> {
    match *drive {
        Drive::Mit { drive_id, .. } => Some(drive_id as u8),
        Drive::Footfall | Drive::ODrive { .. } => None,
    }
}

// The identifiers a drive uses: (first, last, whether it is a MIT reply id) ranges.
fn id_ranges(drive: &Drive) -> heapless::Vec<(u16, u16, bool), 2> {
    let mut v = heapless::Vec::new();
    match *drive {
        // A Footfall drive's identifiers are Footfall's own, checked once for the bus.
        Drive::Footfall => {}
        Drive::ODrive { node_id } => {
            let base = u16::from(node_id) << 5;
            // An axis owns its 32 identifiers (CANSimple: node_id << 5 | cmd).
            let _ = v.push((base, base | 0x1F, false));
        }
        Drive::Mit {
            drive_id, reply_id, ..
        } => {
            let _ = v.push((drive_id, drive_id, false));
            let _ = v.push((reply_id, reply_id, true));
        }
    }
    v
}

/// What a bus number was given for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Owner {
    /// A joint's drive.
    Joint(Joint),
    /// The boom board.
    Boom,
}

/// What is wrong with a [`RobotBus`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum DescriptionError {
    /// Not 1 or 2 buses.
    Buses {
        /// The count given.
        count: u8,
    },
    /// A bus number beyond the buses described.
    NoSuchBus {
        /// Whose.
        what: Owner,
        /// The bus given.
        bus: u8,
        /// The buses there are.
        buses: u8,
    },
    /// A number that cannot be right.
    Field {
        /// The joint.
        joint: Joint,
        /// The field's name in the file.
        field: &'static str,
        /// Its value.
        value: f32,
        /// What it must be.
        expected: &'static str,
    },
    /// An ODrive node id beyond 6 bits.
    OdriveNodeId {
        /// The joint.
        joint: Joint,
        /// The id.
        node_id: u8,
    },
    /// A MIT identifier that cannot be used.
    MitId {
        /// The joint.
        joint: Joint,
        /// `drive_id` or `reply_id`.
        field: &'static str,
        /// The identifier.
        id: u16,
    },
    /// A MIT encoding range too small for the joint's limit.
    MitRange {
        /// The joint.
        joint: Joint,
        /// The range's field.
        field: &'static str,
        /// What the joint's limit needs at the motor.
        needed: f32,
        /// The range given.
        range: f32,
    },
    /// A MIT drive's P_MAX that cannot carry the joint's angle limits to the motor.
    MitPosition {
        /// The joint.
        joint: Joint,
        /// The joint's lower limit, rad.
        min_rad: f32,
        /// The joint's upper limit, rad.
        max_rad: f32,
        /// The motor angle the farther limit is, rad.
        needed_rad: f32,
        /// The drive's P_MAX, rad.
        p_max_rad: f32,
    },
    /// A servo gain beyond a MIT drive's range for it, with `servo = "drive"`.
    MitGain {
        /// The joint.
        joint: Joint,
        /// `kp_max` or `kd_max`.
        field: &'static str,
        /// The servo's gain at the joint (k, N·m/rad, or b, N·m·s/rad).
        gain: f32,
        /// The gain at the motor, ÷ gear².
        motor: f32,
        /// The drive's KP_MAX or KD_MAX.
        range: f32,
    },
    /// Two drives on one bus share an identifier (drives are told apart by bus and
    /// identifier: on two buses they may).
    Collision {
        /// One joint.
        first: Joint,
        /// The other.
        second: Joint,
        /// Their bus.
        bus: u8,
        /// The first shared identifier.
        id: u16,
    },
    /// A drive uses one of Footfall's identifiers on its bus: the controller's e-stop or
    /// heartbeat (sent on every bus), or any of Footfall's on a bus where Footfall nodes are.
    FootfallCollision {
        /// The joint.
        joint: Joint,
        /// Its bus.
        bus: u8,
        /// The identifier.
        id: u16,
    },
    /// A Footfall drive off the boom's bus (the COMMAND frame is sent there).
    FootfallOffBoomBus {
        /// The joint.
        joint: Joint,
    },
    /// A Footfall drive reports in joint units: it takes no sign, offset, gear or constant.
    FootfallUnits {
        /// The joint.
        joint: Joint,
    },
    /// A torque constant for a drive that takes N·m (ODrive in torque control, MIT).
    TorqueConstant {
        /// The joint.
        joint: Joint,
    },
    /// `servo = "drive"` on a drive that cannot run eq. (8) itself.
    ServoInDrive {
        /// The joint.
        joint: Joint,
    },
    /// The foot switches are said to be in the drives' feedback, but this switch drive is not
    /// a Footfall drive.
    SwitchesOnForeignDrive {
        /// The drive that would carry the switch.
        joint: Joint,
    },
}

/// The name of a joint in a description file.
pub const fn joint_key(joint: Joint) -> &'static str {
    match joint {
        Joint::HipL => "hip_l",
        Joint::KneeL => "knee_l",
        Joint::HipR => "hip_r",
        Joint::KneeR => "knee_r",
    }
}

impl fmt::Display for DescriptionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            DescriptionError::Buses { count } => write!(
                f,
                "{count} buses described: give one [[bus]] table, or two (one per leg)"
            ),
            DescriptionError::NoSuchBus { what, bus, buses } => {
                match what {
                    Owner::Joint(j) => write!(f, "joints.{}", joint_key(j))?,
                    Owner::Boom => f.write_str("boom")?,
                }
                write!(
                    f,
                    ": bus = {bus}, but {buses} bus(es) are described (numbered from 0): add a \
                     [[bus]] table or use bus = 0"
                )
            }
            DescriptionError::Field {
                joint,
                field,
                value,
                expected,
            } => write!(
                f,
                "joints.{}.{field} = {value}: expected {expected}",
                joint_key(joint)
            ),
            DescriptionError::OdriveNodeId { joint, node_id } => write!(
                f,
                "joints.{}.node_id = {node_id}: a CANSimple node id has 6 bits (0..=63); set \
                 the axis's axis.config.can.node_id and give the same here",
                joint_key(joint)
            ),
            DescriptionError::MitId { joint, field, id } => write!(
                f,
                "joints.{}.{field} = {id:#05x}: a MIT drive needs a command id and a different \
                 reply id (its CAN master id), both in 0x001..=0x7FF; 0x000 is Footfall's \
                 e-stop, which every node obeys: set the drive's master id to another value \
                 (e.g. 0x0F0 + its id) with the vendor's tool",
                joint_key(joint)
            ),
            DescriptionError::MitRange {
                joint,
                field,
                needed,
                range,
            } => write!(
                f,
                "joints.{}: the MIT drive's {field} = {range} (its model's, or \
                 mit_ranges.{field}) is under the {needed} the joint's limit needs at the motor: \
                 check that model names the actuator (or mit_ranges is its firmware's), or lower \
                 the joint's limit",
                joint_key(joint)
            ),
            DescriptionError::MitPosition {
                joint,
                min_rad,
                max_rad,
                needed_rad,
                p_max_rad,
            } => write!(
                f,
                "joints.{}: the controller's joint limits [{min_rad:.3}, {max_rad:.3}] rad are \
                 {needed_rad:.3} rad at the motor (from zero_offset_rad, × gear_ratio), beyond \
                 the MIT drive's P_MAX = {p_max_rad} rad (its model's, or mit_ranges.p_max_rad): \
                 check that model names the actuator and gear_ratio is the joint's, set \
                 zero_offset_rad so both limits lie within ±P_MAX, or use a drive with a wider \
                 position range",
                joint_key(joint)
            ),
            DescriptionError::MitGain {
                joint,
                field,
                gain,
                motor,
                range,
            } => {
                let (name, motor_name, unit) = if field == "kp_max" {
                    ("k", "kp", "N·m/rad")
                } else {
                    ("b", "kd", "N·m·s/rad")
                };
                write!(
                    f,
                    "joints.{}: servo = \"drive\" sends the servo's {name} = {gain} {unit} as \
                     {motor_name} = {name}/gear_ratio² = {motor} at the motor, over the MIT \
                     drive's {field} = {range} (its model's, or mit_ranges.{field}): use \
                     servo = \"controller\", lower --servo-gain-scale, or check that model \
                     names the actuator",
                    joint_key(joint)
                )
            }
            DescriptionError::Collision {
                first,
                second,
                bus,
                id,
            } => write!(
                f,
                "joints.{a} and joints.{b} are both on bus {bus} and both use identifier \
                 {id:#05x}: give one of them another id on its drive and in the file \
                 (joints.{b}.node_id for an ODrive axis, which uses node_id·32 .. \
                 node_id·32+31; drive_id or reply_id for a MIT drive), or put it on the other \
                 bus (joints.{b}.bus)",
                a = joint_key(first),
                b = joint_key(second)
            ),
            DescriptionError::FootfallCollision { joint, bus, id } => {
                write!(
                    f,
                    "joints.{}: its drive on bus {bus} uses identifier {id:#05x}, which is \
                     Footfall's {} on that bus (the e-stop and the controller's heartbeat are \
                     on every bus, the rest of Footfall's frames on the boom's): give it \
                     another id on the drive and in the file (ODrive node ids 2..=55, except \
                     0x3C; MIT ids away from 0x000, 0x001, 0x010, 0x020..0x028, 0x700..0x707, \
                     0x780, 0x781)",
                    joint_key(joint),
                    MessageId::from_raw(id).map_or("identifier", message_name)
                )?;
                let everywhere = id == crate::protocol::ids::EMERGENCY_STOP
                    || id
                        == crate::protocol::ids::HEARTBEAT_BASE
                            + u16::from(crate::protocol::ids::Node::Controller.id());
                if everywhere {
                    Ok(())
                } else {
                    f.write_str(", or put it on a bus without the boom (joints.")?;
                    write!(f, "{}.bus)", joint_key(joint))
                }
            }
            DescriptionError::FootfallOffBoomBus { joint } => write!(
                f,
                "joints.{}: a Footfall drive takes its torque from the COMMAND frame, sent on \
                 the boom's bus: put it on boom.bus",
                joint_key(joint)
            ),
            DescriptionError::FootfallUnits { joint } => write!(
                f,
                "joints.{}: a Footfall drive reports and takes joint units: remove its sign, \
                 zero_offset_rad, gear_ratio and torque_constant_nm_per_a",
                joint_key(joint)
            ),
            DescriptionError::TorqueConstant { joint } => write!(
                f,
                "joints.{}.torque_constant_nm_per_a: this drive takes torque in N·m (an ODrive \
                 axis in torque control converts with its own motor.config.torque_constant; a \
                 MIT drive's T_MAX is N·m): remove the field, and set the constant in the \
                 drive's own configuration",
                joint_key(joint)
            ),
            DescriptionError::ServoInDrive { joint } => write!(
                f,
                "joints.{}: servo = \"drive\" is for MIT drives, which run eq. (8) from the \
                 terms the controller sends; a Footfall drive takes torque, and ODrive's \
                 position mode is a P-PI cascade with other units: use servo = \"controller\"",
                joint_key(joint)
            ),
            DescriptionError::SwitchesOnForeignDrive { joint } => write!(
                f,
                "foot_switches = \"drives\", but joints.{} (the drive that would carry its \
                 leg's switch) is not a Footfall drive: wire the switches to the boom board \
                 and set foot_switches = \"boom\"",
                joint_key(joint)
            ),
        }
    }
}

fn message_name(id: MessageId) -> &'static str {
    match id {
        MessageId::EmergencyStop => "EMERGENCY_STOP",
        MessageId::Clear => "CLEAR",
        MessageId::Command => "COMMAND",
        MessageId::DriveFeedback(_) => "DRIVE_FEEDBACK",
        MessageId::BoomFeedback => "BOOM_FEEDBACK",
        MessageId::Heartbeat(_) => "HEARTBEAT",
        MessageId::BlobSegment => "BLOB_SEGMENT",
        MessageId::BlobStatus => "BLOB_STATUS",
    }
}

impl core::error::Error for DescriptionError {}

#[cfg(test)]
mod tests;
