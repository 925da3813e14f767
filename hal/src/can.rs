//! What the bus client needs of a CAN driver beyond embedded-can's `Can`: the arrival of what it
//! receives ([`StampedReceive`], [`Unstamped`] for a driver that cannot tell) and, for a driver
//! with a transmit queue, what that queue did ([`TxStats`]); and [`MemoryFrame`], the frame of
//! in-memory buses and tests.
//!
//! The bus client ([`crate::bus`]), the transmit queue ([`crate::tx`]), the routing of two
//! interfaces ([`crate::drives::routed`]) and SocketCAN ([`crate::socketcan`], feature
//! `socketcan`) all read this module; it reads none of them.

use embedded_can::nb::Can;
use embedded_can::{Frame, Id};

use crate::protocol;
use crate::types::Instant;

/// The receive side of a CAN driver that knows when each frame arrived.
///
/// embedded-can's `receive` carries no time, and a reading's time is its arrival
/// (docs/protocol.md): a frame that waited in a queue is as old as its wait. Drivers that can
/// tell implement this: SocketCAN (the kernel's receive stamp), a board's RX queue (the
/// interrupt's stamp). [`Unstamped`] wraps a driver that cannot.
pub trait StampedReceive: Can {
    /// The next frame and when it arrived, on the clock of `now` (the caller's time of this
    /// call); `None` when the driver cannot tell, and the frame counts as arrived `now`.
    fn receive_stamped(
        &mut self,
        now: Instant,
    ) -> nb::Result<(Self::Frame, Option<Instant>), Self::Error>;

    /// Frames the driver knows it lost on receive since it started (a FIFO overrun, a full
    /// queue or socket): the client reports them in its heartbeat ([`BusStats::receive_lost`]).
    /// 0 for a driver that cannot tell.
    fn frames_lost(&self) -> u32 {
        0
    }

    /// Frames queued in the driver for the control cycle that is ending which have not gone out
    /// yet: dropped (their cycle is over), their count returned. The client calls it before each
    /// cycle's command ([`crate::tx`]). 0 for a driver without a queue of its own.
    fn expire_transmits(&mut self) -> usize {
        0
    }

    /// Drops every frame waiting in the driver's own transmit queue (an operator's clear: a
    /// stop queued before it must not reach a drive after the clear). Nothing to do for a
    /// driver without a queue.
    fn discard_transmits(&mut self) {}

    /// Moves frames waiting in the driver's own transmit queue into the hardware as far as it
    /// takes them, and returns how many still wait (a driver polled by its caller between
    /// cycles; one with a transmit interrupt pumps there). 0 for a driver without a queue.
    fn pump_transmits(&mut self) -> usize {
        0
    }

    /// The driver's transmit queue's counts, if it has one ([`crate::tx::Queued`]).
    fn transmit_stats(&self) -> Option<TxStats> {
        None
    }

    /// The bus (of a robot's description) the frame last received came from: a drive is known
    /// by its bus and identifier together. 0 for a driver of one bus;
    /// [`crate::drives::routed::Routed`] tells which of its buses.
    fn received_bus(&self) -> u8 {
        0
    }

    /// Sends `frame` on bus `bus` only: a drive's frame, which goes on its bus whatever other
    /// bus has a drive of the same identifier. A driver of one bus sends it there (`transmit`).
    fn transmit_on(
        &mut self,
        bus: u8,
        frame: &Self::Frame,
    ) -> nb::Result<Option<Self::Frame>, Self::Error> {
        let _ = bus;
        self.transmit(frame)
    }
}

/// A CAN driver that cannot tell when frames arrived (a peripheral polled in the tick, an
/// in-memory test double): every frame it gives counts as arrived when it was polled.
#[derive(Debug, Clone, Default)]
pub struct Unstamped<C>(pub C);

impl<C: Can> Can for Unstamped<C> {
    type Frame = C::Frame;
    type Error = C::Error;

    fn transmit(&mut self, frame: &C::Frame) -> nb::Result<Option<C::Frame>, C::Error> {
        self.0.transmit(frame)
    }

    fn receive(&mut self) -> nb::Result<C::Frame, C::Error> {
        self.0.receive()
    }
}

impl<C: Can> StampedReceive for Unstamped<C> {
    fn receive_stamped(
        &mut self,
        _now: Instant,
    ) -> nb::Result<(C::Frame, Option<Instant>), C::Error> {
        self.0.receive().map(|frame| (frame, None))
    }
}

/// What a queue has done since it started.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TxStats {
    /// Frames that had to wait in the queue (the hardware was full when they were sent).
    pub queued: u32,
    /// Frames still queued when their cycle ended ([`TxQueue::expire`](crate::tx::TxQueue::expire)): they never went out.
    pub expired: u32,
    /// Frames refused because the queue was full (the least urgent of the queue and the new
    /// frame is the one refused).
    pub refused: u32,
    /// Frames the hardware took back for a more urgent one (bxCAN's mailbox swap), re-queued.
    pub displaced: u32,
    /// The most frames the queue held at once.
    pub high_water: u32,
}

/// A classic CAN frame held in memory: any identifier, up to 8 data bytes, data or remote. For
/// in-memory buses and tests (host-sim's `MemoryBus`); real buses have their own frame type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MemoryFrame {
    id: Id,
    len: u8,
    data: [u8; 8],
    remote: bool,
}

impl Frame for MemoryFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        Some(MemoryFrame {
            id: id.into(),
            len: data.len() as u8,
            data: protocol::padded(data)?,
            remote: false,
        })
    }

    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        Some(MemoryFrame {
            id: id.into(),
            len: u8::try_from(dlc).ok().filter(|&n| n <= 8)?,
            data: [0; 8],
            remote: true,
        })
    }

    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }

    fn is_remote_frame(&self) -> bool {
        self.remote
    }

    fn id(&self) -> Id {
        self.id
    }

    fn dlc(&self) -> usize {
        usize::from(self.len)
    }

    fn data(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            &self.data[..usize::from(self.len)]
        }
    }
}
