//! An in-memory CAN controller for the bus client on QEMU (which has no bxCAN): frames pushed in
//! are received in order, with the arrival they were pushed with; transmitted frames are
//! counted and dropped.

use embedded_can::{ErrorKind, Frame as _, Id, StandardId};
use footfall_hal::bus::StampedReceive;
use footfall_hal::types::Instant;

/// A classic CAN data frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    id: StandardId,
    len: u8,
    data: [u8; 8],
}

impl embedded_can::Frame for Frame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        let Id::Standard(id) = id.into() else {
            return None;
        };
        Some(Frame {
            id,
            len: data.len() as u8,
            data: footfall_hal::protocol::padded(data)?,
        })
    }

    fn new_remote(_id: impl Into<Id>, _dlc: usize) -> Option<Self> {
        None
    }

    fn is_extended(&self) -> bool {
        false
    }

    fn is_remote_frame(&self) -> bool {
        false
    }

    fn id(&self) -> Id {
        Id::Standard(self.id)
    }

    fn dlc(&self) -> usize {
        self.len as usize
    }

    fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
}

/// This controller cannot fail.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Never {}

impl embedded_can::Error for Never {
    fn kind(&self) -> ErrorKind {
        match *self {}
    }
}

/// Capacity of the receive queue, frames.
pub const INBOX: usize = 16;

/// The controller: a receive queue and a transmit counter.
#[derive(Debug, Default)]
pub struct MemoryCan {
    inbox: [Option<(Frame, Option<Instant>)>; INBOX],
    head: usize,
    len: usize,
    /// Frames transmitted so far.
    pub sent: u32,
}

impl MemoryCan {
    /// Queues `frame` for reception, arrived when it is polled; false if the queue is full.
    pub fn push(&mut self, frame: Frame) -> bool {
        self.queue(frame, None)
    }

    /// Queues `frame` for reception, arrived at `at` (as a board's RX interrupt stamps it);
    /// false if the queue is full.
    pub fn push_arrived(&mut self, frame: Frame, at: Instant) -> bool {
        self.queue(frame, Some(at))
    }

    fn queue(&mut self, frame: Frame, at: Option<Instant>) -> bool {
        if self.len == INBOX {
            return false;
        }
        self.inbox[(self.head + self.len) % INBOX] = Some((frame, at));
        self.len += 1;
        true
    }
}

impl embedded_can::nb::Can for MemoryCan {
    type Frame = Frame;
    type Error = Never;

    fn transmit(&mut self, frame: &Frame) -> nb::Result<Option<Frame>, Never> {
        let _ = frame.id();
        self.sent = self.sent.wrapping_add(1);
        Ok(None)
    }

    fn receive(&mut self) -> nb::Result<Frame, Never> {
        self.receive_stamped(Instant::from_ticks(0))
            .map(|(frame, _)| frame)
    }
}

impl StampedReceive for MemoryCan {
    fn receive_stamped(&mut self, _now: Instant) -> nb::Result<(Frame, Option<Instant>), Never> {
        if self.len == 0 {
            return Err(nb::Error::WouldBlock);
        }
        let frame = self.inbox[self.head].take();
        self.head = (self.head + 1) % INBOX;
        self.len -= 1;
        frame.ok_or(nb::Error::WouldBlock)
    }
}
