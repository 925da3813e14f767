//! The values that cross the robot boundary, in SI units.
//!
//! Angles follow the paper's Table III: a hip angle is the thigh's angle from the downward
//! vertical, positive when the foot is behind the hip; a knee angle is the shin relative to the
//! thigh, positive in flexion. Positions are the hip's, measured by the boom: x forward (the
//! walking direction), z up.

/// A point in time, in microseconds since an arbitrary epoch chosen by the robot.
pub type Instant = fugit::MonotonicTimerInstantU64<1_000_000>;
/// A span of time, in microseconds.
pub type Duration = fugit::TimerDurationU64<1_000_000>;

/// A leg of the biped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Leg {
    /// The left leg.
    Left = 0,
    /// The right leg.
    Right = 1,
}

impl Leg {
    /// Both legs, left first: the order of every per-leg array.
    pub const BOTH: [Leg; 2] = [Leg::Left, Leg::Right];

    /// The other leg.
    pub const fn other(self) -> Leg {
        match self {
            Leg::Left => Leg::Right,
            Leg::Right => Leg::Left,
        }
    }

    /// Index into per-leg arrays.
    pub const fn index(self) -> usize {
        self as usize
    }
}

/// A joint of the biped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Joint {
    /// Left hip.
    HipL = 0,
    /// Left knee.
    KneeL = 1,
    /// Right hip.
    HipR = 2,
    /// Right knee.
    KneeR = 3,
}

impl Joint {
    /// All four joints: the order of every per-joint array.
    pub const ALL: [Joint; 4] = [Joint::HipL, Joint::KneeL, Joint::HipR, Joint::KneeR];

    /// Index into per-joint arrays.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The hip of a leg.
    pub const fn hip(leg: Leg) -> Joint {
        match leg {
            Leg::Left => Joint::HipL,
            Leg::Right => Joint::HipR,
        }
    }

    /// The knee of a leg.
    pub const fn knee(leg: Leg) -> Joint {
        match leg {
            Leg::Left => Joint::KneeL,
            Leg::Right => Joint::KneeR,
        }
    }

    /// The leg this joint belongs to.
    pub const fn leg(self) -> Leg {
        match self {
            Joint::HipL | Joint::KneeL => Leg::Left,
            Joint::HipR | Joint::KneeR => Leg::Right,
        }
    }

    /// Whether this is a knee.
    pub const fn is_knee(self) -> bool {
        matches!(self, Joint::KneeL | Joint::KneeR)
    }
}

/// Which joints a robot has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topology {
    /// The 3-link robot: a trunk and two straight legs, hips only.
    HipsOnly,
    /// The 5-link robot: hips and knees.
    HipsAndKnees,
}

impl Topology {
    /// The joints present, in [`Joint::ALL`] order.
    pub const fn joints(self) -> &'static [Joint] {
        match self {
            Topology::HipsOnly => &[Joint::HipL, Joint::HipR],
            Topology::HipsAndKnees => &Joint::ALL,
        }
    }

    /// Whether `joint` is present.
    pub const fn has(self, joint: Joint) -> bool {
        match self {
            Topology::HipsOnly => !joint.is_knee(),
            Topology::HipsAndKnees => true,
        }
    }
}

/// One joint's measured state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointState {
    /// Joint angle, rad (Table III convention).
    pub angle_rad: f32,
    /// Joint angular velocity, rad/s.
    pub velocity_rad_s: f32,
}

/// The hip (trunk) position measured by the boom.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HipPosition {
    /// Horizontal position, m, positive in the walking direction.
    pub x_m: f32,
    /// Height of the hip above the ground surface directly below it, m (on flat ground, the boom's
    /// height reading; on a slope, the simulator reports the height above the slope).
    pub z_m: f32,
}

/// A measured value and the time it was measured.
///
/// The time stamp lets the controller see stale data: a bus node that stopped answering leaves its
/// last sample in place, with an old stamp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample<T> {
    /// The value.
    pub value: T,
    /// When it was measured.
    pub stamp: Instant,
}

impl<T: Default> Default for Sample<T> {
    fn default() -> Self {
        Sample {
            value: T::default(),
            stamp: Instant::from_ticks(0),
        }
    }
}

/// Everything the controller reads in one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensors {
    /// The robot's time when this snapshot was taken.
    pub now: Instant,
    /// Which joints are present; entries of absent joints are default and carry no meaning.
    pub topology: Topology,
    /// Joint states in [`Joint::ALL`] order.
    pub joints: [Sample<JointState>; 4],
    /// Foot contact switches in [`Leg::BOTH`] order, `true` when the foot is on the ground.
    pub contacts: [Sample<bool>; 2],
    /// Hip position from the boom.
    pub hip: Sample<HipPosition>,
}

impl Sensors {
    /// The state of `joint`.
    pub fn joint(&self, joint: Joint) -> JointState {
        self.joints[joint.index()].value
    }

    /// Whether `leg`'s foot switch is closed.
    pub fn contact(&self, leg: Leg) -> bool {
        self.contacts[leg.index()].value
    }
}

/// The terms of eq. (8) the servo used this tick, per joint in [`Joint::ALL`] order: for a
/// drive that runs the PD law itself (a MIT drive with `servo = "drive"`) instead of taking its
/// torque.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ServoTerms {
    /// θ_d, rad.
    pub target_rad: [f32; 4],
    /// k, N·m/rad.
    pub k_nm_per_rad: [f32; 4],
    /// b, N·m·s/rad.
    pub b_nm_s_per_rad: [f32; 4],
}

/// Joint torques, N·m, in [`Joint::ALL`] order. Torques of absent joints are ignored.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointTorques(pub [f32; 4]);

impl JointTorques {
    /// All torques zero (motors powered, holding no torque).
    pub const ZERO: JointTorques = JointTorques([0.0; 4]);

    /// The torque of `joint`, N·m.
    pub fn get(&self, joint: Joint) -> f32 {
        self.0[joint.index()]
    }

    /// Sets the torque of `joint`, N·m.
    pub fn set(&mut self, joint: Joint, torque_nm: f32) {
        self.0[joint.index()] = torque_nm;
    }
}

/// What the controller asks of the motors for the next tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Apply these torques until the next command.
    Torques(JointTorques),
    /// Remove torque from every motor (drives disabled, joints free).
    TorqueOff,
}
