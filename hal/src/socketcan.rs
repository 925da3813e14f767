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
//!   designed; each becomes a [`SocketError`] from `receive`, bus-off distinguished;
//! - the kernel's receive time stamp on every frame (`SO_TIMESTAMPNS`) and its count of frames
//!   lost to a full receive queue (`SO_RXQ_OVFL`): [`SocketBus`] is a
//!   [`StampedReceive`](crate::bus::StampedReceive), so a reading's age is its age since it
//!   came off the wire, not since it was read ([`SocketBus::kernel_drops`] counts the losses).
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
use std::os::fd::{AsFd, AsRawFd};
use std::time::{Duration, SystemTime};
use std::vec::Vec;
use std::{format, vec};

use nix::sys::socket::sockopt;

use ::socketcan::errors::{
    CAN_ERR_ACK, CAN_ERR_BUSERROR, CAN_ERR_BUSOFF, CAN_ERR_CNT, CAN_ERR_CRTL, CAN_ERR_PROT,
    CAN_ERR_RESTARTED, CAN_ERR_TRX, CAN_ERR_TX_TIMEOUT,
};
use ::socketcan::{
    CanError, CanFilter, CanFrame, CanSocket, NonBlockingCan, Socket, SocketOptions,
};

use crate::can::StampedReceive;
use crate::protocol::ids::{self, Filter, Role};
use crate::types::Instant;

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
/// unless it takes everything (mask 0), and but for the e-stop's: any frame on 0x000 stops the
/// robot, a remote frame too ([`crate::protocol::emergency_stop_of`]).
pub const fn kernel_filter(filter: Filter) -> (u32, u32) {
    if filter.mask == 0 {
        return (0, 0);
    }
    let remote = if filter.id == ids::EMERGENCY_STOP && filter.mask == 0x7FF {
        0
    } else {
        CAN_RTR_FLAG
    };
    (filter.id as u32, filter.mask as u32 | CAN_EFF_FLAG | remote)
}

/// A raw CAN socket set up for one role of the protocol; an [`embedded_can::nb::Can`] that
/// stamps each frame with its arrival ([`StampedReceive`]).
#[derive(Debug)]
pub struct SocketBus {
    socket: CanSocket,
    kernel_drops: u32,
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
        enable_receive_meta(&socket)?;
        Ok(SocketBus {
            socket,
            kernel_drops: 0,
        })
    }

    /// Frames the kernel dropped because this socket's receive queue was full, as of the last
    /// frame received (`SO_RXQ_OVFL`): 0 on a socket that is read in time.
    pub fn kernel_drops(&self) -> u32 {
        self.kernel_drops
    }

    /// The next frame with its arrival on the wall clock (the kernel's stamp), or an error
    /// frame as its error.
    fn next(&mut self) -> nb::Result<(CanFrame, Option<SystemTime>), SocketError> {
        let received = receive_with_meta(&self.socket).map_err(|e| match e.kind() {
            io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted => nb::Error::WouldBlock,
            _ => nb::Error::Other(SocketError::Io(e)),
        })?;
        self.kernel_drops = self.kernel_drops.max(received.dropped_before);
        match received.frame {
            CanFrame::Error(frame) => Err(nb::Error::Other(SocketError::from_socketcan(
                ::socketcan::Error::from(frame.into_error()),
            ))),
            frame => Ok((frame, received.arrival)),
        }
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

    /// A full socket or interface queue (`EAGAIN`; `ENOBUFS`, which a `can0` whose transmit
    /// queue of `txqueuelen` frames is full returns) is `WouldBlock`: back-pressure, which a
    /// [`crate::tx::Queued`] in front of the socket waits out.
    fn transmit(&mut self, frame: &CanFrame) -> nb::Result<Option<CanFrame>, SocketError> {
        match NonBlockingCan::transmit(&mut self.socket, frame) {
            Err(nb::Error::Other(::socketcan::Error::Io(e)))
                if e.raw_os_error() == Some(libc::ENOBUFS) =>
            {
                Err(nb::Error::WouldBlock)
            }
            other => other.map_err(|e| e.map(SocketError::from_socketcan)),
        }
    }

    /// The next frame; an error frame from the kernel is returned as an error.
    fn receive(&mut self) -> nb::Result<CanFrame, SocketError> {
        self.next().map(|(frame, _)| frame)
    }
}

impl StampedReceive for SocketBus {
    /// The next frame, stamped with the kernel's receive time moved onto the caller's clock:
    /// `now` less the frame's age on the wall clock (clamped at 0 when the wall clock stepped
    /// back between the two readings).
    fn receive_stamped(
        &mut self,
        now: Instant,
    ) -> nb::Result<(CanFrame, Option<Instant>), SocketError> {
        let (frame, arrival) = self.next()?;
        let stamp = arrival.map(|at| {
            let age = SystemTime::now().duration_since(at).unwrap_or_default();
            arrival_on(now, age)
        });
        Ok((frame, stamp))
    }

    /// [`SocketBus::kernel_drops`].
    fn frames_lost(&self) -> u32 {
        self.kernel_drops
    }
}

/// The time `age` before `now` on the caller's clock (its start if `age` is longer).
fn arrival_on(now: Instant, age: Duration) -> Instant {
    let age_us = u64::try_from(age.as_micros()).unwrap_or(u64::MAX);
    Instant::from_ticks(now.as_ticks().saturating_sub(age_us))
}

/// A frame as the kernel handed it over, with what the kernel knows of its arrival.
#[derive(Debug, Clone, Copy)]
pub struct Received {
    /// The frame (data, remote or error frame).
    pub frame: CanFrame,
    /// When the kernel took the frame in (`SO_TIMESTAMPNS`, CLOCK_REALTIME), if
    /// [`enable_receive_meta`] was called on the socket: the frame's arrival, not the time it
    /// was read.
    pub arrival: Option<SystemTime>,
    /// Frames this socket has lost since it was opened because its receive queue was full
    /// (`SO_RXQ_OVFL`), as counted when this frame was queued: 0 until the first loss.
    pub dropped_before: u32,
}

/// Asks the kernel to attach, to every frame `socket` receives, its arrival time
/// (`SO_TIMESTAMPNS`) and the socket's count of frames lost to a full receive queue
/// (`SO_RXQ_OVFL`); [`receive_with_meta`] reads both.
pub fn enable_receive_meta(socket: &CanSocket) -> io::Result<()> {
    let fd = socket.as_fd();
    sockopt_set(fd, sockopt::ReceiveTimestampns, &true)?;
    sockopt_set(fd, sockopt::RxqOvfl, &1)?;
    Ok(())
}

fn sockopt_set<O: nix::sys::socket::SetSockOpt>(
    fd: std::os::fd::BorrowedFd<'_>,
    opt: O,
    value: &O::Val,
) -> io::Result<()> {
    nix::sys::socket::setsockopt(&fd, opt, value).map_err(io::Error::from)
}

/// Sets the socket's receive buffer to at least `bytes`: `SO_RCVBUFFORCE` where the process may
/// (root, `CAP_NET_ADMIN`), else `SO_RCVBUF`, which the kernel caps at `net.core.rmem_max`.
/// Returns the buffer the kernel granted, in bytes of its accounting (it doubles the request for
/// its bookkeeping, and each CAN frame costs the size of its socket buffer, ~0.5–1 KiB, not 16
/// bytes).
pub fn set_receive_buffer(socket: &CanSocket, bytes: usize) -> io::Result<usize> {
    let fd = socket.as_fd();
    if sockopt_set(fd, sockopt::RcvBufForce, &bytes).is_err() {
        sockopt_set(fd, sockopt::RcvBuf, &bytes)?;
    }
    receive_buffer(socket)
}

/// The socket's receive buffer, in bytes of the kernel's accounting (`SO_RCVBUF`).
pub fn receive_buffer(socket: &CanSocket) -> io::Result<usize> {
    nix::sys::socket::getsockopt(&socket.as_fd(), sockopt::RcvBuf).map_err(io::Error::from)
}

/// The frames `socket` has lost since it was opened because its receive queue was full: the
/// kernel's `sk_drops` (`SO_MEMINFO`). Unlike [`Received::dropped_before`] this needs no frame
/// to arrive after the loss.
pub fn socket_drops(socket: &CanSocket) -> io::Result<u32> {
    // u32 sk_meminfo[SK_MEMINFO_VARS] (linux/sock_diag.h); DROPS is its last entry.
    let mut info = [0u8; 4 * (libc::SK_MEMINFO_DROPS as usize + 1)];
    let n = socket.get_socket_option_bytes(libc::SOL_SOCKET, libc::SO_MEMINFO, &mut info)?;
    let at = 4 * libc::SK_MEMINFO_DROPS as usize;
    if n < at + 4 {
        return Err(io::Error::new(
            io::ErrorKind::Unsupported,
            "SO_MEMINFO without a drop count: this kernel is older than Linux 3.19",
        ));
    }
    Ok(u32::from_ne_bytes([
        info[at],
        info[at + 1],
        info[at + 2],
        info[at + 3],
    ]))
}

/// `sizeof(struct can_frame)`: `CAN_MTU`.
const CAN_MTU: usize = 16;

/// Reads one frame from `socket` with its arrival time and the socket's drop count
/// ([`enable_receive_meta`] first, or both stay empty). Blocks, times out or returns
/// `WouldBlock` as the socket is set to. A CAN FD frame (the protocol sends none) is an
/// `InvalidData` error, not a truncated classic frame.
pub fn receive_with_meta(socket: &CanSocket) -> io::Result<Received> {
    use nix::sys::socket::{ControlMessageOwned, MsgFlags, recvmsg};
    let mut bytes = [0u8; CAN_MTU];
    let mut cmsg = nix::cmsg_space!(nix::sys::time::TimeSpec, u32);
    let (len, arrival, dropped_before) = {
        let mut iov = [std::io::IoSliceMut::new(&mut bytes)];
        let msg = recvmsg::<()>(
            socket.as_raw_fd(),
            &mut iov,
            Some(&mut cmsg),
            MsgFlags::MSG_TRUNC,
        )
        .map_err(io::Error::from)?;
        let mut arrival = None;
        let mut dropped = 0;
        for c in msg.cmsgs().map_err(io::Error::from)? {
            match c {
                ControlMessageOwned::ScmTimestampns(t) => {
                    arrival = Some(
                        SystemTime::UNIX_EPOCH
                            + Duration::new(t.tv_sec() as u64, t.tv_nsec() as u32),
                    );
                }
                ControlMessageOwned::RxqOvfl(n) => dropped = n,
                _ => {}
            }
        }
        (msg.bytes, arrival, dropped)
    };
    if len != CAN_MTU {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!(
                "a {len}-byte CAN frame where a classic frame has {CAN_MTU}: CAN FD on this interface?"
            ),
        ));
    }
    Ok(Received {
        frame: frame_from_bytes(&bytes),
        arrival,
        dropped_before,
    })
}

/// A classic `struct can_frame` (linux/can.h) as the kernel wrote it.
fn frame_from_bytes(bytes: &[u8; CAN_MTU]) -> CanFrame {
    let mut raw = ::socketcan::frame::can_frame_default();
    raw.can_id = u32::from_ne_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]);
    raw.can_dlc = bytes[4];
    raw.len8_dlc = bytes[7];
    raw.data.copy_from_slice(&bytes[8..16]);
    CanFrame::from(raw)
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
        assert!(
            passes(CAN_RTR_FLAG),
            "a remote frame on the e-stop's identifier is a stop"
        );
        assert!(
            !passes(CAN_EFF_FLAG),
            "extended 0 is not the e-stop's identifier"
        );
        assert!(!passes(0x010), "the controller's own COMMAND");
        assert!(!passes(0x030));
        assert_eq!(kernel_filter(Role::Monitor.filters()[0]), (0, 0));
    }

    #[test]
    fn a_kernel_can_frame_decodes_to_its_identifier_flags_and_data() {
        use ::socketcan::{EmbeddedFrame, Frame};
        // struct can_frame (linux/can.h): can_id (host order), len, two pad bytes, len8_dlc,
        // eight data bytes.
        let mut bytes = [0u8; CAN_MTU];
        bytes[..4].copy_from_slice(&0x123u32.to_ne_bytes());
        bytes[4] = 3;
        bytes[8..11].copy_from_slice(&[0xA1, 0xB2, 0xC3]);
        bytes[11] = 0xFF; // beyond len: not part of the frame
        let CanFrame::Data(f) = frame_from_bytes(&bytes) else {
            panic!("a data frame")
        };
        assert_eq!(f.raw_id(), 0x123);
        assert!(!f.is_extended());
        assert_eq!(f.data(), &[0xA1, 0xB2, 0xC3]);

        bytes[..4].copy_from_slice(&(0x1234_5678u32 | CAN_EFF_FLAG).to_ne_bytes());
        let f = frame_from_bytes(&bytes);
        assert!(f.is_extended() && f.raw_id() == 0x1234_5678);

        // An error frame carries its class in the identifier and always eight bytes.
        bytes[..4].copy_from_slice(&(0x2000_0000u32 | CAN_ERR_BUSOFF).to_ne_bytes());
        let CanFrame::Error(e) = frame_from_bytes(&bytes) else {
            panic!("an error frame")
        };
        assert_eq!(e.error_bits() & CAN_ERR_BUSOFF, CAN_ERR_BUSOFF);
    }

    #[test]
    fn a_frame_s_age_on_the_wall_clock_moves_onto_the_caller_s_clock() {
        let now = Instant::from_ticks(50_000);
        assert_eq!(
            arrival_on(now, Duration::from_micros(1_250)),
            Instant::from_ticks(48_750)
        );
        assert_eq!(arrival_on(now, Duration::ZERO), now);
        // Sub-microsecond ages round down to the tick; older than the clock: its start.
        assert_eq!(arrival_on(now, Duration::from_nanos(999)), now);
        assert_eq!(
            arrival_on(now, Duration::from_secs(3600)),
            Instant::from_ticks(0)
        );
    }

    #[test]
    fn opening_a_missing_interface_is_an_io_error() {
        // No such interface here (and, on this kernel, no SocketCAN at all): an error, not a
        // panic.
        let err = SocketBus::open("footfall-none0", Role::Controller).unwrap_err();
        assert!(matches!(err, SocketError::Io(_)), "{err}");
    }
}
