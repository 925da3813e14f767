//! The robot traits the controller runs behind.
//!
//! Small capability traits in the style of embedded-hal 1.0: each implementation says what
//! it can do ([`JointEncoders`], [`FootContacts`], [`Boom`], [`JointMotors`]); all share one
//! [`ErrorType`], whose error reports an [`ErrorKind`] so that generic code can react to
//! failures of any implementation. A robot is anything with all four ([`Robot`]).
//!
//! Reads return the latest [`Sample`] the implementation has, with the time it was measured; they
//! do not block waiting for a fresh one. A simulator returns the state at the current simulated
//! time; a bus client returns the last value each node sent, so a node that went silent shows as
//! an old stamp, which the controller's safety gate turns into torque-off.

use crate::types::{
    Command, HipPosition, Instant, Joint, JointState, JointTorques, Leg, Sample, Sensors,
    ServoTerms, Topology,
};

/// Error of a robot implementation.
pub trait Error: core::fmt::Debug {
    /// Converts the error into a generic kind.
    fn kind(&self) -> ErrorKind;
}

impl Error for core::convert::Infallible {
    fn kind(&self) -> ErrorKind {
        match *self {}
    }
}

/// What went wrong, in terms generic code can act on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The transport to the robot failed (bus-off, socket error, peripheral fault).
    Bus,
    /// A node or device did not answer in time.
    Timeout,
    /// A device reported a fault of its own (over-temperature, encoder error, under-voltage…).
    DeviceFault,
    /// A request asked for something the robot does not have (a knee on the 3-link robot).
    Unsupported,
    /// A value was outside the range the device or the wire format can represent.
    OutOfRange,
    /// Anything else.
    Other,
}

impl ErrorKind {
    /// A short description of the kind.
    pub const fn description(self) -> &'static str {
        match self {
            ErrorKind::Bus => "transport to the robot failed",
            ErrorKind::Timeout => "a device did not answer in time",
            ErrorKind::DeviceFault => "a device reported a fault",
            ErrorKind::Unsupported => "the robot does not have this capability",
            ErrorKind::OutOfRange => "value out of range",
            ErrorKind::Other => "other robot error",
        }
    }
}

impl core::fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.description())
    }
}

impl Error for ErrorKind {
    fn kind(&self) -> ErrorKind {
        *self
    }
}

/// The error type shared by a robot's capability traits.
pub trait ErrorType {
    /// The error returned by this robot's methods.
    type Error: Error;
}

impl<T: ErrorType + ?Sized> ErrorType for &mut T {
    type Error = T::Error;
}

/// Joint encoders: angle and angular velocity of each joint.
pub trait JointEncoders: ErrorType {
    /// Which joints this robot has.
    fn topology(&self) -> Topology;

    /// The latest measurement of `joint`. Asking for a joint the robot does not have is an
    /// error of kind [`ErrorKind::Unsupported`].
    fn read_joint(&mut self, joint: Joint) -> Result<Sample<JointState>, Self::Error>;
}

/// Foot contact switches.
pub trait FootContacts: ErrorType {
    /// The latest state of `leg`'s foot switch, `true` when it is closed (foot on the ground).
    fn read_contact(&mut self, leg: Leg) -> Result<Sample<bool>, Self::Error>;
}

/// The boom: it holds the trunk upright and measures the hip position.
pub trait Boom: ErrorType {
    /// The latest hip position.
    fn read_hip(&mut self) -> Result<Sample<HipPosition>, Self::Error>;
}

/// Joint motors, commanded in torque.
pub trait JointMotors: ErrorType {
    /// Applies `torques` (N·m) to the joints present until the next command. Enables the drives
    /// if they were torque-off.
    fn set_torques(&mut self, torques: &JointTorques) -> Result<(), Self::Error>;

    /// Removes torque from every motor.
    fn torque_off(&mut self) -> Result<(), Self::Error>;

    /// Applies `torques`, or, on a drive that runs the PD law itself, the `terms` they were
    /// computed from (the same law, at the drive's rate). Drives that take torque only (the
    /// default) apply `torques`.
    fn set_servo(&mut self, torques: &JointTorques, terms: &ServoTerms) -> Result<(), Self::Error> {
        let _ = terms;
        self.set_torques(torques)
    }
}

/// A complete robot: encoders, foot switches, boom and motors.
pub trait Robot: JointEncoders + FootContacts + Boom + JointMotors {
    /// The robot's current time.
    fn now(&self) -> Instant;
}

impl<T: JointEncoders + ?Sized> JointEncoders for &mut T {
    fn topology(&self) -> Topology {
        T::topology(self)
    }
    fn read_joint(&mut self, joint: Joint) -> Result<Sample<JointState>, Self::Error> {
        T::read_joint(self, joint)
    }
}

impl<T: FootContacts + ?Sized> FootContacts for &mut T {
    fn read_contact(&mut self, leg: Leg) -> Result<Sample<bool>, Self::Error> {
        T::read_contact(self, leg)
    }
}

impl<T: Boom + ?Sized> Boom for &mut T {
    fn read_hip(&mut self) -> Result<Sample<HipPosition>, Self::Error> {
        T::read_hip(self)
    }
}

impl<T: JointMotors + ?Sized> JointMotors for &mut T {
    fn set_torques(&mut self, torques: &JointTorques) -> Result<(), Self::Error> {
        T::set_torques(self, torques)
    }
    fn torque_off(&mut self) -> Result<(), Self::Error> {
        T::torque_off(self)
    }
    fn set_servo(&mut self, torques: &JointTorques, terms: &ServoTerms) -> Result<(), Self::Error> {
        T::set_servo(self, torques, terms)
    }
}

impl<T: Robot + ?Sized> Robot for &mut T {
    fn now(&self) -> Instant {
        T::now(self)
    }
}

/// Reads one [`Sensors`] snapshot: every joint present, both foot switches, the boom.
pub fn read_sensors<R: Robot + ?Sized>(robot: &mut R) -> Result<Sensors, R::Error> {
    let mut sensors = Sensors {
        now: Instant::from_ticks(0),
        topology: robot.topology(),
        joints: [Sample::default(); 4],
        contacts: [Sample::default(); 2],
        hip: Sample::default(),
    };
    read_sensors_into(robot, &mut sensors)?;
    Ok(sensors)
}

/// [`read_sensors`] into the caller's snapshot, for a loop that keeps one: the snapshot is
/// not moved on return (on a Cortex-M4F copying it twice was ~650 instructions a tick,
/// `firmware/qemu/count.sh`). On an error, `sensors` holds what was read before it.
pub fn read_sensors_into<R: Robot + ?Sized>(
    robot: &mut R,
    sensors: &mut Sensors,
) -> Result<(), R::Error> {
    let topology = robot.topology();
    sensors.topology = topology;
    sensors.joints = [Sample::default(); 4];
    for joint in Joint::ALL {
        if topology.has(joint) {
            sensors.joints[joint.index()] = robot.read_joint(joint)?;
        }
    }
    sensors.contacts = [
        robot.read_contact(Leg::Left)?,
        robot.read_contact(Leg::Right)?,
    ];
    sensors.hip = robot.read_hip()?;
    sensors.now = robot.now();
    Ok(())
}

/// Sends `command` to the motors, with the servo's `terms` for drives that run the PD law
/// themselves ([`JointMotors::set_servo`]).
pub fn apply_servo<R: JointMotors + ?Sized>(
    robot: &mut R,
    command: &Command,
    terms: &ServoTerms,
) -> Result<(), R::Error> {
    match command {
        Command::Torques(torques) => robot.set_servo(torques, terms),
        Command::TorqueOff => robot.torque_off(),
    }
}

/// Sends `command` to the motors.
pub fn apply<R: JointMotors + ?Sized>(robot: &mut R, command: &Command) -> Result<(), R::Error> {
    match command {
        Command::Torques(torques) => robot.set_torques(torques),
        Command::TorqueOff => robot.torque_off(),
    }
}

pub mod mock {
    //! A scripted test double: sensor values set by the test, commands recorded.

    use super::*;

    /// A robot whose sensor readings are set by the test and whose last command is recorded.
    ///
    /// Setting a value stamps it with the current time; a value not set again keeps its old
    /// stamp, as a silent bus node would.
    #[derive(Debug, Clone)]
    pub struct ScriptedRobot {
        topology: Topology,
        now: Instant,
        joints: [Sample<JointState>; 4],
        contacts: [Sample<bool>; 2],
        hip: Sample<HipPosition>,
        torques: JointTorques,
        torque_off: bool,
        fail_next: Option<ErrorKind>,
    }

    impl ScriptedRobot {
        /// A robot at time zero with every reading zero, torque off.
        pub fn new(topology: Topology) -> Self {
            ScriptedRobot {
                topology,
                now: Instant::from_ticks(0),
                joints: [Sample::default(); 4],
                contacts: [Sample::default(); 2],
                hip: Sample::default(),
                torques: JointTorques::ZERO,
                torque_off: true,
                fail_next: None,
            }
        }

        /// Sets the robot's clock.
        pub fn set_time(&mut self, now: Instant) {
            self.now = now;
        }

        /// Sets a joint's reading, stamped now.
        pub fn set_joint(&mut self, joint: Joint, state: JointState) {
            self.joints[joint.index()] = Sample {
                value: state,
                stamp: self.now,
            };
        }

        /// Sets a foot switch, stamped now.
        pub fn set_contact(&mut self, leg: Leg, closed: bool) {
            self.contacts[leg.index()] = Sample {
                value: closed,
                stamp: self.now,
            };
        }

        /// Sets the boom reading, stamped now.
        pub fn set_hip(&mut self, hip: HipPosition) {
            self.hip = Sample {
                value: hip,
                stamp: self.now,
            };
        }

        /// Makes the next call fail with `kind`.
        pub fn fail_next(&mut self, kind: ErrorKind) {
            self.fail_next = Some(kind);
        }

        /// The torques last commanded.
        pub fn torques(&self) -> JointTorques {
            self.torques
        }

        /// Whether the motors are torque-off.
        pub fn torque_is_off(&self) -> bool {
            self.torque_off
        }

        fn check(&mut self) -> Result<(), ErrorKind> {
            match self.fail_next.take() {
                Some(kind) => Err(kind),
                None => Ok(()),
            }
        }
    }

    impl ErrorType for ScriptedRobot {
        type Error = ErrorKind;
    }

    impl JointEncoders for ScriptedRobot {
        fn topology(&self) -> Topology {
            self.topology
        }
        fn read_joint(&mut self, joint: Joint) -> Result<Sample<JointState>, ErrorKind> {
            self.check()?;
            if !self.topology.has(joint) {
                return Err(ErrorKind::Unsupported);
            }
            Ok(self.joints[joint.index()])
        }
    }

    impl FootContacts for ScriptedRobot {
        fn read_contact(&mut self, leg: Leg) -> Result<Sample<bool>, ErrorKind> {
            self.check()?;
            Ok(self.contacts[leg.index()])
        }
    }

    impl Boom for ScriptedRobot {
        fn read_hip(&mut self) -> Result<Sample<HipPosition>, ErrorKind> {
            self.check()?;
            Ok(self.hip)
        }
    }

    impl JointMotors for ScriptedRobot {
        fn set_torques(&mut self, torques: &JointTorques) -> Result<(), ErrorKind> {
            self.check()?;
            self.torques = *torques;
            self.torque_off = false;
            Ok(())
        }
        fn torque_off(&mut self) -> Result<(), ErrorKind> {
            self.check()?;
            self.torques = JointTorques::ZERO;
            self.torque_off = true;
            Ok(())
        }
    }

    impl Robot for ScriptedRobot {
        fn now(&self) -> Instant {
            self.now
        }
    }
}

#[cfg(test)]
mod tests {
    use super::mock::ScriptedRobot;
    use super::*;

    #[test]
    fn hips_only_robot_reads_no_knees() {
        let mut robot = ScriptedRobot::new(Topology::HipsOnly);
        robot.set_time(Instant::from_ticks(5));
        let state = JointState {
            angle_rad: 0.1,
            velocity_rad_s: -0.2,
        };
        robot.set_joint(Joint::HipR, state);
        let s = read_sensors(&mut robot).unwrap();
        assert_eq!(s.joint(Joint::HipR), state);
        assert_eq!(s.joints[Joint::HipR.index()].stamp, Instant::from_ticks(5));
        assert_eq!(
            robot.read_joint(Joint::KneeL).unwrap_err().kind(),
            ErrorKind::Unsupported
        );
    }

    #[test]
    fn a_failing_read_is_reported_with_its_kind() {
        let mut robot = ScriptedRobot::new(Topology::HipsAndKnees);
        robot.fail_next(ErrorKind::Timeout);
        assert_eq!(
            read_sensors(&mut robot).unwrap_err().kind(),
            ErrorKind::Timeout
        );
        // The failure is consumed; the next read succeeds.
        assert!(read_sensors(&mut robot).is_ok());
    }

    #[test]
    fn an_old_value_keeps_its_old_stamp() {
        let mut robot = ScriptedRobot::new(Topology::HipsAndKnees);
        robot.set_time(Instant::from_ticks(1_000));
        robot.set_contact(Leg::Left, true);
        robot.set_time(Instant::from_ticks(9_000));
        robot.set_contact(Leg::Right, false);
        let s = read_sensors(&mut robot).unwrap();
        assert_eq!(s.contacts[0].stamp, Instant::from_ticks(1_000));
        assert_eq!(s.contacts[1].stamp, Instant::from_ticks(9_000));
        assert!(s.contact(Leg::Left));
    }

    #[test]
    fn generic_code_runs_through_a_mutable_reference() {
        fn drive<R: Robot>(mut r: R) -> Result<(), R::Error> {
            let _ = read_sensors(&mut r)?;
            apply(
                &mut r,
                &Command::Torques(JointTorques([1.0, 2.0, 3.0, 4.0])),
            )
        }
        let mut robot = ScriptedRobot::new(Topology::HipsAndKnees);
        drive(&mut robot).unwrap();
        // Passed through untouched: bit-equal.
        assert_eq!(
            robot.torques().get(Joint::KneeR).to_bits(),
            4.0f32.to_bits()
        );
        assert!(!robot.torque_is_off());
    }
}
