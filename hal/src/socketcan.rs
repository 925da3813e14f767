//! SocketCAN on Linux: the driver of [`crate::bus::BusRobot`] for `can0` (the real robot) or
//! `vcan0` (tests).
//!
//! SocketCAN makes each CAN interface a network interface; a raw CAN socket bound to it sends
//! and receives frames, filters them in the kernel by identifier and mask, and — when asked —
//! delivers the controller's error conditions (bus errors, error-passive, bus-off) as *error
//! frames*. [`SocketBus::open`] does all three for a [`Role`] of the protocol:
//!
//! - non-blocking, so that [`crate::bus::BusRobot::poll`] drains what is there and returns;
//! - the role's receive filters ([`Role::filters`]), with extended and remote frames refused
//!   (the protocol sends none; a monitor takes everything);
//! - error frames for every error class except lost arbitration, which is CAN working as
//!   designed; each becomes a [`SocketError`] from `receive`, bus-off distinguished.
//!
//! ```no_run
//! use footfall_hal::bus::{BusConfig, BusRobot};
//! use footfall_hal::protocol::ids::Role;
//! use footfall_hal::socketcan::SocketBus;
//!
//! let socket = SocketBus::open("can0", Role::Controller)?;
//! let mut robot = BusRobot::new(socket, BusConfig::default());
//! # Ok::<(), footfall_hal::socketcan::SocketError>(())
//! ```
//!
//! The kernel of most CI machines has no SocketCAN: opening fails there with an I/O error. The
//! tests that need an interface are behind the `vcan_tests` feature.

use std::fmt;
use std::io;
use std::vec::Vec;

use ::socketcan::errors::{
    CAN_ERR_ACK, CAN_ERR_BUSERROR, CAN_ERR_BUSOFF, CAN_ERR_CNT, CAN_ERR_CRTL, CAN_ERR_PROT,
    CAN_ERR_RESTARTED, CAN_ERR_TRX, CAN_ERR_TX_TIMEOUT,
};
use ::socketcan::{
    CanError, CanFilter, CanFrame, CanSocket, NonBlockingCan, Socket, SocketOptions,
};

use crate::protocol::ids::{Filter, Role};

pub use ::socketcan as socketcan_crate;

/// The extended-frame flag of a SocketCAN `can_id` (kernel ABI, `linux/can.h`).
const CAN_EFF_FLAG: u32 = 0x8000_0000;
/// The remote-frame flag of a SocketCAN `can_id`.
const CAN_RTR_FLAG: u32 = 0x4000_0000;

/// The error classes reported as error frames: all but lost arbitration.
pub const ERROR_MASK: u32 = CAN_ERR_TX_TIMEOUT
    | CAN_ERR_CRTL
    | CAN_ERR_PROT
    | CAN_ERR_TRX
    | CAN_ERR_ACK
    | CAN_ERR_BUSOFF
    | CAN_ERR_BUSERROR
    | CAN_ERR_RESTARTED
    | CAN_ERR_CNT;

/// An error of the SocketCAN driver.
#[derive(Debug)]
pub enum SocketError {
    /// The CAN controller went bus-off: it no longer takes part in bus traffic until it is
    /// restarted (`ip link set can0 type can restart-ms …`).
    BusOff(CanError),
    /// Another error frame: protocol violation, missing ACK, error-passive, transceiver fault…
    ErrorFrame(CanError),
    /// The socket failed (no such interface, no SocketCAN in the kernel, interface down…).
    Io(io::Error),
    /// Another error of the socketcan crate.
    Other(::socketcan::Error),
}

impl SocketError {
    /// Whether the controller is bus-off.
    pub fn is_bus_off(&self) -> bool {
        matches!(self, SocketError::BusOff(_))
    }

    fn from_socketcan(e: ::socketcan::Error) -> SocketError {
        match e {
            ::socketcan::Error::Can(e) if e.is_bus_off() => SocketError::BusOff(e),
            ::socketcan::Error::Can(e) => SocketError::ErrorFrame(e),
            ::socketcan::Error::Io(e) => SocketError::Io(e),
            other => SocketError::Other(other),
        }
    }
}

impl embedded_can::Error for SocketError {
    fn kind(&self) -> embedded_can::ErrorKind {
        match self {
            SocketError::BusOff(e) | SocketError::ErrorFrame(e) => e.kind(),
            SocketError::Io(_) | SocketError::Other(_) => embedded_can::ErrorKind::Other,
        }
    }
}

impl fmt::Display for SocketError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SocketError::BusOff(e) => write!(f, "CAN bus-off: {e}"),
            SocketError::ErrorFrame(e) => write!(f, "CAN error frame: {e}"),
            SocketError::Io(e) => write!(f, "SocketCAN I/O error: {e}"),
            SocketError::Other(e) => write!(f, "SocketCAN error: {e}"),
        }
    }
}

impl std::error::Error for SocketError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            SocketError::BusOff(e) | SocketError::ErrorFrame(e) => Some(e),
            SocketError::Io(e) => Some(e),
            SocketError::Other(e) => Some(e),
        }
    }
}

impl From<io::Error> for SocketError {
    fn from(e: io::Error) -> Self {
        SocketError::Io(e)
    }
}

/// The kernel filter `(can_id, can_mask)` for a protocol filter: 11-bit data frames only,
/// unless it takes everything (mask 0).
pub const fn kernel_filter(filter: Filter) -> (u32, u32) {
    if filter.mask == 0 {
        return (0, 0);
    }
    (
        filter.id as u32,
        filter.mask as u32 | CAN_EFF_FLAG | CAN_RTR_FLAG,
    )
}

/// A raw CAN socket set up for one role of the protocol; an [`embedded_can::nb::Can`].
#[derive(Debug)]
pub struct SocketBus {
    socket: CanSocket,
}

impl SocketBus {
    /// Opens `interface` (e.g. `can0`, `vcan0`) with the filters of `role`.
    pub fn open(interface: &str, role: Role) -> Result<SocketBus, SocketError> {
        SocketBus::open_with_filters(interface, role.filters())
    }

    /// Opens `interface` with the given filters (a frame passes if any matches).
    pub fn open_with_filters(
        interface: &str,
        filters: &[Filter],
    ) -> Result<SocketBus, SocketError> {
        let socket = CanSocket::open(interface)?;
        socket.set_nonblocking(true)?;
        let kernel: Vec<CanFilter> = filters.iter().map(|&f| kernel_filter(f).into()).collect();
        socket.set_filters(&kernel)?;
        socket.set_error_filter(ERROR_MASK)?;
        Ok(SocketBus { socket })
    }

    /// The socket (for timestamps, loopback and other options).
    pub fn socket(&self) -> &CanSocket {
        &self.socket
    }

    /// Gives the socket back.
    pub fn into_inner(self) -> CanSocket {
        self.socket
    }
}

impl embedded_can::nb::Can for SocketBus {
    type Frame = CanFrame;
    type Error = SocketError;

    fn transmit(&mut self, frame: &CanFrame) -> nb::Result<Option<CanFrame>, SocketError> {
        NonBlockingCan::transmit(&mut self.socket, frame)
            .map_err(|e| e.map(SocketError::from_socketcan))
    }

    /// The next frame; an error frame from the kernel is returned as an error.
    fn receive(&mut self) -> nb::Result<CanFrame, SocketError> {
        NonBlockingCan::receive(&mut self.socket).map_err(|e| e.map(SocketError::from_socketcan))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_filters_refuse_extended_and_remote_frames() {
        // The kernel passes a frame when can_id & mask == filter_id & mask, on the 32-bit can_id
        // with its flag bits (linux/can.h, struct can_filter).
        let passes = |can_id: u32| {
            Role::Controller.filters().iter().any(|&f| {
                let (id, mask) = kernel_filter(f);
                can_id & mask == id & mask
            })
        };
        assert!(passes(0x023) && passes(0x028) && passes(0x000) && passes(0x705));
        assert!(!passes(0x023 | CAN_EFF_FLAG), "extended");
        assert!(!passes(0x023 | CAN_RTR_FLAG), "remote");
        assert!(!passes(0x010), "the controller's own COMMAND");
        assert!(!passes(0x030));
        assert_eq!(kernel_filter(Role::Monitor.filters()[0]), (0, 0));
    }

    #[test]
    fn opening_a_missing_interface_is_an_io_error() {
        // No such interface here (and, on this kernel, no SocketCAN at all): an error, not a
        // panic.
        let err = SocketBus::open("footfall-none0", Role::Controller).unwrap_err();
        assert!(matches!(err, SocketError::Io(_)), "{err}");
    }
}
