//! What the client counts ([`BusStats`]) and how its calls fail ([`BusError`]).

use super::*;

/// What the client has seen and done since it started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BusStats {
    /// Frames received, malformed ones included.
    pub frames_received: u32,
    /// Frames handed to the driver.
    pub frames_sent: u32,
    /// Received frames that did not decode and were ignored.
    pub malformed: u32,
    /// Why the last malformed frame was refused.
    pub last_malformed: Option<protocol::Error>,
    /// Errors the driver returned on receive (error frames, bus-off, I/O).
    pub receive_errors: u32,
    /// Frames the driver displaced from its transmit queue that could not be sent later.
    pub transmit_dropped: u32,
    /// Times a node restarted: its heartbeat said `Boot`, or its sequence went back.
    pub node_restarts: u32,
    /// Frames the driver lost on receive ([`StampedReceive::frames_lost`]), as of the last
    /// poll; the client's heartbeat carries it (saturated at 255).
    pub receive_lost: u32,
    /// Frames still in the driver's transmit queue when their cycle ended, dropped
    /// ([`StampedReceive::expire_transmits`]).
    pub transmit_late: u32,
    /// Cycles whose frames did not all go out before the next cycle began.
    pub late_cycles: u32,
    /// `CLEAR` frames from a node other than the tool: ignored.
    pub clears_ignored: u32,
}

/// An error of the bus client.
#[derive(Debug, Clone, PartialEq)]
pub enum BusError<E> {
    /// The driver failed (an error frame, bus-off, an I/O error).
    Can(E),
    /// The driver's transmit queue is full.
    TransmitBusy,
    /// Frames missed their cycle (still queued when the next began) for
    /// [`crate::tx::LATE_CYCLES_FAULT`] cycles in a row: the bus cannot carry the schedule.
    TransmitLate(u32),
    /// The robot has no such joint.
    Unsupported(Joint),
    /// A value cannot be put on the wire (a torque NaN or beyond ±32.767 N·m); torque-off was
    /// sent instead.
    Encode(protocol::Error),
    /// The joint's drive reports a fault.
    DriveFault(Joint),
    /// The joint's drive (an ODrive axis) is in a procedure of its own: its power-up or a
    /// calibration. Its reads wait for it to end.
    DriveBusy(Joint),
    /// The joint's drive (an ODrive axis) has been in a procedure of its own for
    /// [`crate::drives::client::PROCEDURE_TIMEOUT_US`]: a fault.
    DriveStuck(Joint),
    /// The joint's drive restarted (its heartbeat said `Boot`, or its sequence went back): what
    /// it knew is gone, and it stays refused until a new client.
    DriveRestarted(Joint),
    /// An emergency stop is latched.
    EmergencyStop(EmergencyStopRepr),
    /// The joint's drive is an ODrive or MIT drive, and this client is
    /// [`FootfallOnly`]: build it with [`Drives`] ([`BusRobot::with_blob_storage`]).
    DriveKindUnsupported(Joint),
    /// An ODrive or MIT drive cannot take the command (a torque beyond its encoding range);
    /// torque-off was sent instead.
    DriveEncode(DriveError),
    /// The driver's frame type refused a classic CAN frame.
    FrameType,
}

impl<E: embedded_can::Error> Error for BusError<E> {
    fn kind(&self) -> ErrorKind {
        match self {
            BusError::Can(_) | BusError::TransmitBusy | BusError::TransmitLate(_) => ErrorKind::Bus,
            BusError::Unsupported(_) | BusError::DriveKindUnsupported(_) => ErrorKind::Unsupported,
            BusError::Encode(_) | BusError::DriveEncode(_) => ErrorKind::OutOfRange,
            BusError::DriveFault(_)
            | BusError::DriveBusy(_)
            | BusError::DriveStuck(_)
            | BusError::DriveRestarted(_)
            | BusError::EmergencyStop(_) => ErrorKind::DeviceFault,
            BusError::FrameType => ErrorKind::Other,
        }
    }
}

impl<E: fmt::Debug> fmt::Display for BusError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BusError::Can(e) => write!(f, "CAN driver error: {e:?}"),
            BusError::TransmitBusy => f.write_str(
                "CAN transmit queue full: the bus is jammed or off (check its wiring, its \
                 termination and that every node runs at 1 Mbit/s)",
            ),
            BusError::TransmitLate(n) => write!(
                f,
                "frames missed their control cycle {n} cycles in a row: the bus is busier than \
                 the schedule allows (see `footfall-controller` for the bus load; put a leg's \
                 drives on a second bus)"
            ),
            BusError::Unsupported(j) => write!(f, "the robot has no {j:?}"),
            BusError::DriveKindUnsupported(j) => write!(
                f,
                "the {j:?} drive is an ODrive or MIT drive, which this build's bus client \
                 (FootfallOnly) does not run: build it with footfall_hal::drives::client::Drives"
            ),
            BusError::Encode(e) => write!(f, "cannot encode the command ({e}); torque-off sent"),
            BusError::DriveFault(j) => write!(f, "the {j:?} drive reports a fault"),
            BusError::DriveBusy(j) => write!(
                f,
                "the {j:?} drive (ODrive) is in a procedure of its own (power-up, calibration): \
                 its reads wait for it to end"
            ),
            BusError::DriveStuck(j) => write!(
                f,
                "the {j:?} drive (ODrive) has been in a procedure of its own (power-up, \
                 calibration) for {} s: see its state with `footfall-controller check`, finish \
                 or stop the procedure in odrivetool, or turn off its axis.config.startup_* \
                 flags, then restart the controller",
                crate::drives::client::PROCEDURE_TIMEOUT_US / 1_000_000
            ),
            BusError::DriveRestarted(j) => write!(
                f,
                "the {j:?} drive restarted (its heartbeat sequence began again): check its \
                 power and wiring, then restart the controller"
            ),
            BusError::EmergencyStop(e) => {
                write!(f, "emergency stop from {} ({})", e.source_name(), e.reason)
            }
            BusError::FrameType => f.write_str("the driver's frame type refused a CAN frame"),
            BusError::DriveEncode(e) => write!(f, "cannot send the command ({e}); torque-off sent"),
        }
    }
}

impl<E: fmt::Debug> core::error::Error for BusError<E> {}
