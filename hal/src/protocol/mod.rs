//! The Footfall CAN protocol: who sends what on the bus, and the codec of every frame.
//!
//! # The bus
//!
//! Classic CAN 2.0A: 11-bit identifiers, at most 8 data bytes, 1 Mbit/s, every multi-byte signal
//! a little-endian scaled integer. On CAN the identifier is also the priority: when two nodes
//! start a frame at once, the lower identifier wins arbitration bit by bit and the other node
//! retries after it, so the identifiers below are ordered by urgency:
//! e-stop < command < feedback < heartbeats < segmented transfer.
//!
//! The nodes ([`ids::Node`]): the controller; one drive per joint (four on the 5-link robot,
//! two on the 3-link one); the boom board, which measures the hip position; and an optional
//! tool (a PC) that sends policies, e-stops and the operator's clear.
//!
//! # One 1 ms cycle
//!
//! ```text
//!  t = 0      controller ── COMMAND 0x010 (4 torques or torque-off) ──► all drives, boom board
//!             each drive: sample encoder + foot switch, apply the torque, then
//!  ≤ 0.84 ms  drive j    ── DRIVE_FEEDBACK 0x020+j (angle, velocity, switch, fault) ──► controller
//!             boom board ── BOOM_FEEDBACK 0x028 (hip x, z), on every second COMMAND ──► controller
//!  t = 1 ms   the controller's next tick reads the newest of each and sends the next COMMAND
//!
//!  every 100 ms, each node: HEARTBEAT 0x700+node (state, error code, sequence, frames lost)
//!  any time, any node:      EMERGENCY_STOP 0x000 (source, reason), repeated every 100 ms while active
//!  on demand, tool:         CLEAR 0x001 (source, what): an operator's clear of the latches
//!  on demand, tool:         BLOB_SEGMENT 0x780 (≤ 1 per 10 ms) ◄─► BLOB_STATUS 0x781 controller
//! ```
//!
//! The COMMAND frame is the cycle's sync: nodes sample when it arrives, so every reading of a
//! cycle belongs to the same instant, and a controller in lockstep with a simulator advances
//! the simulation by exactly one period per COMMAND. A node that stops answering leaves its last
//! reading in place with an old time stamp, which the controller's safety gate turns into
//! torque-off ([`crate::bus`]).
//!
//! # Modules
//!
//! - [`ids`]: the nodes, the identifiers, receive filters per role.
//! - [`signals`]: the scaled integers on the wire (angle, velocity, torque, hip position) as
//!   validated newtypes with SI conversions.
//! - [`messages`]: the `Packet` view and validated `Repr` of every cycle, heartbeat, e-stop and
//!   clear message, in the style of smoltcp's `wire` module.
//! - [`segmented`]: blobs (a learned policy, parameters) in 7-byte segments with a CRC-32C, the
//!   sender and a fixed-capacity reassembler.
//! - [`schedule`]: the worst-case bit-stuffed frame length, the bus schedule of one robot, and
//!   its bus load (58.0 % of 1 Mbit/s for the 5-link robot, 59.4 % with a blob transfer running).
//!
//! [`Message::parse`] turns any [`RawFrame`] into one of the messages or a clear [`Error`]; it
//! never panics, whatever the bytes (`hal/fuzz`). [`Message::emit`] is its inverse. The file
//! `hal/footfall.dbc` describes the same frames for standard CAN tools, and `hal/tests/dbc.rs`
//! checks the two against each other.

pub mod ids;
pub mod messages;
pub mod schedule;
pub mod segmented;
pub mod signals;

use core::fmt;

use embedded_can::{Id, StandardId};

pub use ids::{MessageId, Node};
pub use messages::{
    BoomFeedbackRepr, ClearRepr, CommandRepr, DriveFeedbackRepr, EmergencyStopRepr, ErrorCode,
    FaultCode, HeartbeatRepr, JointCommand, NodeState,
};
pub use segmented::{SegmentRepr, TransferStatusRepr};

use messages::{
    BoomFeedbackPacket, ClearPacket, CommandPacket, DriveFeedbackPacket, EmergencyStopPacket,
    HeartbeatPacket,
};
use segmented::{SegmentPacket, TransferStatusPacket};

use crate::types::Joint;

/// Why a frame could not be decoded, or a value could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Error {
    /// The frame has a 29-bit identifier; the protocol uses 11-bit identifiers only.
    ExtendedId,
    /// A remote (RTR) frame; the protocol sends none.
    RemoteFrame,
    /// More than 8 data bytes: not a classic CAN frame.
    TooLong {
        /// The number of data bytes.
        len: usize,
    },
    /// The identifier is not one of the protocol's.
    UnknownId(u16),
    /// The data field has the wrong length for its message.
    Length {
        /// The layout that was expected (the DBC message name, or a segment type).
        message: &'static str,
        /// The shortest length allowed, bytes.
        min: u8,
        /// The longest length allowed, bytes.
        max: u8,
        /// The length of the frame, bytes.
        actual: u8,
    },
    /// A signal's raw value is outside the range the protocol defines for it.
    OutOfRange {
        /// The signal, by its DBC name.
        signal: &'static str,
        /// The raw value on the wire (or the rounded value that could not be encoded).
        raw: i64,
    },
    /// A value to be encoded is NaN or infinite.
    NonFinite {
        /// The signal, by its DBC name.
        signal: &'static str,
    },
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Error::ExtendedId => f.write_str("29-bit identifier; the protocol uses 11-bit ones"),
            Error::RemoteFrame => f.write_str("remote frame; the protocol sends none"),
            Error::TooLong { len } => write!(f, "{len} data bytes; classic CAN carries at most 8"),
            Error::UnknownId(id) => write!(f, "unknown identifier 0x{id:03X}"),
            Error::Length {
                message,
                min,
                max,
                actual,
            } if min == max => {
                write!(f, "{message} frame has {actual} data bytes, expected {min}")
            }
            Error::Length {
                message,
                min,
                max,
                actual,
            } => write!(
                f,
                "{message} frame has {actual} data bytes, expected {min} to {max}"
            ),
            Error::OutOfRange { signal, raw } => write!(f, "{signal} = {raw} is out of range"),
            Error::NonFinite { signal } => write!(f, "{signal} is NaN or infinite"),
        }
    }
}

impl core::error::Error for Error {}

/// `data` (at most 8 bytes) zero-padded to 8, or `None` if it is longer: a frame's payload
/// copied in place. Each length is a copy of known size, so it compiles to a few loads and
/// stores where `buf[..len].copy_from_slice(data)` calls a byte-by-byte `memcpy` (~60
/// instructions for 8 bytes on a Cortex-M4F, twice per frame: `firmware/qemu/count.sh`).
#[inline]
pub fn padded(data: &[u8]) -> Option<[u8; 8]> {
    let mut out = [0u8; 8];
    match *data {
        [] => {}
        [a] => out[0] = a,
        [a, b] => out[..2].copy_from_slice(&[a, b]),
        [a, b, c] => out[..3].copy_from_slice(&[a, b, c]),
        [a, b, c, d] => out[..4].copy_from_slice(&[a, b, c, d]),
        [a, b, c, d, e] => out[..5].copy_from_slice(&[a, b, c, d, e]),
        [a, b, c, d, e, f] => out[..6].copy_from_slice(&[a, b, c, d, e, f]),
        [a, b, c, d, e, f, g] => out[..7].copy_from_slice(&[a, b, c, d, e, f, g]),
        [a, b, c, d, e, f, g, h] => out = [a, b, c, d, e, f, g, h],
        _ => return None,
    }
    Some(out)
}

/// A classic CAN data frame with an 11-bit identifier: what the codec reads and writes.
///
/// Independent of any driver's frame type; [`RawFrame::from_can`] and [`RawFrame::to_can`]
/// convert from and to any [`embedded_can::Frame`].
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct RawFrame {
    id: StandardId,
    len: u8,
    data: [u8; 8],
}

impl RawFrame {
    /// The most data bytes a classic CAN frame carries.
    pub const MAX_LEN: usize = 8;

    /// A frame with `data` (at most 8 bytes), or `None` if it is longer.
    pub fn new(id: StandardId, data: &[u8]) -> Option<RawFrame> {
        Some(RawFrame {
            id,
            len: data.len() as u8,
            data: padded(data)?,
        })
    }

    /// A frame from a raw identifier (at most 0x7FF) and data (at most 8 bytes).
    pub fn from_parts(raw_id: u16, data: &[u8]) -> Option<RawFrame> {
        RawFrame::new(StandardId::new(raw_id)?, data)
    }

    /// A frame of `len` zero bytes (`len` clamped to 8).
    pub(crate) fn zeroed(id: StandardId, len: usize) -> RawFrame {
        RawFrame {
            id,
            len: len.min(Self::MAX_LEN) as u8,
            data: [0; 8],
        }
    }

    /// Converts a driver's frame, refusing what the protocol never sends: extended
    /// identifiers, remote frames, more than 8 bytes.
    pub fn from_can<F: embedded_can::Frame>(frame: &F) -> Result<RawFrame, Error> {
        let (id, data) = classic_data(frame)?;
        RawFrame::new(id, data).ok_or(Error::TooLong { len: data.len() })
    }

    /// This frame as a driver's frame type (`None` only if that type refuses a classic frame).
    pub fn to_can<F: embedded_can::Frame>(&self) -> Option<F> {
        F::new(self.id, self.data())
    }

    /// The identifier.
    pub const fn id(&self) -> StandardId {
        self.id
    }

    /// The identifier as a number, 0 ..= 0x7FF.
    pub fn raw_id(&self) -> u16 {
        self.id.as_raw()
    }

    /// The data bytes.
    pub fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }

    /// The data bytes, for writing.
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data[..self.len as usize]
    }

    /// The number of data bytes (the DLC), 0 ..= 8.
    pub const fn len(&self) -> usize {
        self.len as usize
    }

    /// Whether the frame has no data bytes.
    pub const fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl fmt::Debug for RawFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "RawFrame(0x{:03X} [{}]", self.raw_id(), self.len)?;
        for b in self.data() {
            write!(f, " {b:02X}")?;
        }
        f.write_str(")")
    }
}

/// Any message of the protocol, decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Message {
    /// `EMERGENCY_STOP` (0x000): every drive removes torque and latches.
    EmergencyStop(EmergencyStopRepr),
    /// `CLEAR` (0x001): an operator's clear of latched e-stops and faults, from the tool.
    Clear(ClearRepr),
    /// `COMMAND` (0x010): the torques of one cycle, and the cycle's sync.
    Command(CommandRepr),
    /// `DRIVE_FEEDBACK` (0x020 + joint): one drive's reading.
    DriveFeedback {
        /// The drive's joint (from the identifier).
        joint: Joint,
        /// The reading.
        feedback: DriveFeedbackRepr,
    },
    /// `BOOM_FEEDBACK` (0x028): the hip position.
    BoomFeedback(BoomFeedbackRepr),
    /// `HEARTBEAT` (0x700 + node): a node's state.
    Heartbeat {
        /// The node (from the identifier).
        node: Node,
        /// Its state.
        heartbeat: HeartbeatRepr,
    },
    /// `BLOB_SEGMENT` (0x780): part of a segmented transfer.
    BlobSegment(SegmentRepr),
    /// `BLOB_STATUS` (0x781): the receiver's answer to a segmented transfer.
    BlobStatus(TransferStatusRepr),
}

/// A driver's frame as the codec reads it: its standard identifier and its data, if it is a
/// classic data frame (not extended, not remote, at most 8 bytes).
pub(crate) fn classic_data<F: embedded_can::Frame>(
    frame: &F,
) -> Result<(StandardId, &[u8]), Error> {
    let id = match frame.id() {
        Id::Standard(id) => id,
        Id::Extended(_) => return Err(Error::ExtendedId),
    };
    if frame.is_remote_frame() {
        return Err(Error::RemoteFrame);
    }
    let data = frame.data();
    if data.len() > RawFrame::MAX_LEN {
        return Err(Error::TooLong { len: data.len() });
    }
    Ok((id, data))
}

/// The e-stop that a received frame is, if it is on the e-stop identifier (standard 0x000):
/// any frame there stops the robot, whatever its length or payload, data or remote
/// ([`EmergencyStopRepr::of_any`]). Every receiver that obeys e-stops (the bus client, a drive)
/// asks this before it decodes, so that a malformed stop is a stop (and counted as malformed
/// too), never a frame dropped.
pub fn emergency_stop_of<F: embedded_can::Frame>(frame: &F) -> Option<EmergencyStopRepr> {
    match frame.id() {
        Id::Standard(id) if id.as_raw() == ids::EMERGENCY_STOP => {
            Some(EmergencyStopRepr::of_any(if frame.is_remote_frame() {
                &[]
            } else {
                frame.data()
            }))
        }
        _ => None,
    }
}

impl Message {
    /// Decodes a frame. Never panics: unknown identifiers, wrong lengths and out-of-range
    /// values are errors.
    pub fn parse(frame: &RawFrame) -> Result<Message, Error> {
        Message::decode(frame.raw_id(), frame.data())
    }

    /// Decodes a driver's frame as it is, without copying it into a [`RawFrame`] first (the
    /// receive path of the bus client and the drives): extended, remote and over-long frames
    /// are errors, as in [`RawFrame::from_can`], and the rest as in [`Message::parse`].
    pub fn from_can<F: embedded_can::Frame>(frame: &F) -> Result<Message, Error> {
        let (id, data) = classic_data(frame)?;
        Message::decode(id.as_raw(), data)
    }

    fn decode(raw_id: u16, data: &[u8]) -> Result<Message, Error> {
        let id = MessageId::from_raw(raw_id).ok_or(Error::UnknownId(raw_id))?;
        Ok(match id {
            MessageId::EmergencyStop => Message::EmergencyStop(EmergencyStopRepr::parse(
                &EmergencyStopPacket::new_checked(data)?,
            )?),
            MessageId::Clear => Message::Clear(ClearRepr::parse(&ClearPacket::new_checked(data)?)?),
            MessageId::Command => {
                Message::Command(CommandRepr::parse(&CommandPacket::new_checked(data)?)?)
            }
            MessageId::DriveFeedback(joint) => Message::DriveFeedback {
                joint,
                feedback: DriveFeedbackRepr::parse(&DriveFeedbackPacket::new_checked(data)?)?,
            },
            MessageId::BoomFeedback => Message::BoomFeedback(BoomFeedbackRepr::parse(
                &BoomFeedbackPacket::new_checked(data)?,
            )?),
            MessageId::Heartbeat(node) => Message::Heartbeat {
                node,
                heartbeat: HeartbeatRepr::parse(&HeartbeatPacket::new_checked(data)?)?,
            },
            MessageId::BlobSegment => {
                Message::BlobSegment(SegmentRepr::parse(&SegmentPacket::new_checked(data)?)?)
            }
            MessageId::BlobStatus => Message::BlobStatus(TransferStatusRepr::parse(
                &TransferStatusPacket::new_checked(data)?,
            )?),
        })
    }

    /// The message's identifier.
    pub const fn id(&self) -> MessageId {
        match *self {
            Message::EmergencyStop(_) => MessageId::EmergencyStop,
            Message::Clear(_) => MessageId::Clear,
            Message::Command(_) => MessageId::Command,
            Message::DriveFeedback { joint, .. } => MessageId::DriveFeedback(joint),
            Message::BoomFeedback(_) => MessageId::BoomFeedback,
            Message::Heartbeat { node, .. } => MessageId::Heartbeat(node),
            Message::BlobSegment(_) => MessageId::BlobSegment,
            Message::BlobStatus(_) => MessageId::BlobStatus,
        }
    }

    /// The length of the data field [`Message::emit`] writes, bytes.
    pub fn buffer_len(&self) -> usize {
        match self {
            Message::EmergencyStop(r) => r.buffer_len(),
            Message::Clear(r) => r.buffer_len(),
            Message::Command(r) => r.buffer_len(),
            Message::DriveFeedback { feedback, .. } => feedback.buffer_len(),
            Message::BoomFeedback(r) => r.buffer_len(),
            Message::Heartbeat { heartbeat, .. } => heartbeat.buffer_len(),
            Message::BlobSegment(r) => r.buffer_len(),
            Message::BlobStatus(r) => r.buffer_len(),
        }
    }

    /// Encodes the message as a frame.
    pub fn emit(&self) -> RawFrame {
        let mut frame = RawFrame::zeroed(self.id().standard_id(), self.buffer_len());
        let data = frame.data_mut();
        match self {
            Message::EmergencyStop(r) => r.emit(&mut EmergencyStopPacket::new_unchecked(data)),
            Message::Clear(r) => r.emit(&mut ClearPacket::new_unchecked(data)),
            Message::Command(r) => r.emit(&mut CommandPacket::new_unchecked(data)),
            Message::DriveFeedback { feedback, .. } => {
                feedback.emit(&mut DriveFeedbackPacket::new_unchecked(data))
            }
            Message::BoomFeedback(r) => r.emit(&mut BoomFeedbackPacket::new_unchecked(data)),
            Message::Heartbeat { heartbeat, .. } => {
                heartbeat.emit(&mut HeartbeatPacket::new_unchecked(data))
            }
            Message::BlobSegment(r) => r.emit(&mut SegmentPacket::new_unchecked(data)),
            Message::BlobStatus(r) => r.emit(&mut TransferStatusPacket::new_unchecked(data)),
        }
        frame
    }
}

/// Checks that a data field's length is in `min ..= max`.
pub(crate) const fn check_len(
    message: &'static str,
    actual: usize,
    min: u8,
    max: u8,
) -> Result<(), Error> {
    if actual < min as usize || actual > max as usize {
        // A frame longer than 255 bytes cannot exist here; saturate for the report.
        let actual = if actual > 255 { 255 } else { actual as u8 };
        Err(Error::Length {
            message,
            min,
            max,
            actual,
        })
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_payload_is_padded_as_a_slice_copy_pads_it() {
        let bytes: [u8; 10] = [0xA5, 0x01, 0xFF, 0x80, 0x7F, 0x00, 0x3C, 0xC3, 0x11, 0x22];
        for len in 0..=10 {
            let data = &bytes[..len];
            let expected = (len <= 8).then(|| {
                let mut out = [0u8; 8];
                out[..len].copy_from_slice(data);
                out
            });
            assert_eq!(padded(data), expected, "{len} bytes");
            let frame = RawFrame::from_parts(0x020, data);
            assert_eq!(
                frame.map(|f| f.data().to_vec()),
                expected.map(|_| data.to_vec())
            );
        }
    }

    #[test]
    fn an_unknown_identifier_is_rejected_by_number() {
        let frame = RawFrame::from_parts(0x123, &[0; 4]).unwrap();
        assert_eq!(Message::parse(&frame), Err(Error::UnknownId(0x123)));
    }

    #[test]
    fn a_wrong_length_names_the_message_and_both_lengths() {
        let frame = RawFrame::from_parts(0x010, &[0; 7]).unwrap();
        let err = Message::parse(&frame).unwrap_err();
        assert_eq!(
            err,
            Error::Length {
                message: "Command",
                min: 8,
                max: 8,
                actual: 7
            }
        );
        extern crate std;
        use std::string::ToString;
        assert_eq!(
            err.to_string(),
            "Command frame has 7 data bytes, expected 8"
        );
    }

    #[test]
    fn raw_frame_refuses_more_than_eight_bytes() {
        assert!(RawFrame::from_parts(0x010, &[0; 9]).is_none());
        assert!(RawFrame::from_parts(0x800, &[0; 1]).is_none());
        let f = RawFrame::from_parts(0x7FF, &[1, 2, 3]).unwrap();
        assert_eq!(
            (f.raw_id(), f.data(), f.len()),
            (0x7FF, &[1u8, 2, 3][..], 3)
        );
    }
}
