//! `CLEAR` (0x001): the tool's clear of a latched e-stop or fault (docs/protocol.md, "CLEAR").

use super::super::{Error, Node};
use super::FaultCode;
use super::check_len;

/// The flag bit of a `CLEAR` that clears the e-stop latch.
pub const CLEAR_EMERGENCY_STOP: u8 = 1 << 0;
/// The flag bit of a `CLEAR` that clears the controller's faults that wait for an operator.
pub const CLEAR_FAULTS: u8 = 1 << 1;

/// A view over the data of a `CLEAR` frame.
#[derive(Debug, Clone)]
pub struct ClearPacket<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> ClearPacket<T> {
    /// The data length, bytes.
    pub const LEN: usize = 2;

    /// A view without a length check; accessors may panic on a short buffer.
    pub const fn new_unchecked(buffer: T) -> Self {
        ClearPacket { buffer }
    }

    /// A view whose accessors never panic: the length is checked here.
    pub fn new_checked(buffer: T) -> Result<Self, Error> {
        let packet = Self::new_unchecked(buffer);
        packet.check_len()?;
        Ok(packet)
    }

    /// Checks the length.
    pub fn check_len(&self) -> Result<(), Error> {
        check_len("Clear", self.buffer.as_ref().len(), 2, 2)
    }

    /// The buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// The raw source node id.
    pub fn source(&self) -> u8 {
        self.buffer.as_ref()[0]
    }

    /// The raw flag byte: what to clear.
    pub fn flags(&self) -> u8 {
        self.buffer.as_ref()[1]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> ClearPacket<T> {
    /// Sets the raw source node id.
    pub fn set_source(&mut self, v: u8) {
        self.buffer.as_mut()[0] = v;
    }

    /// Sets the raw flag byte.
    pub fn set_flags(&mut self, v: u8) {
        self.buffer.as_mut()[1] = v;
    }
}

/// An operator's clear, from the tool: the latches it names are cleared, torque stays off. The
/// controller goes back to its rest between trials and starts the next trial after it, as
/// after a fall; a drive that latched an e-stop takes torque again only after a torque-off
/// `COMMAND`. Obeyed from the tool ([`Node::Tool`]) only: a `CLEAR` from any other node is
/// ignored and counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ClearRepr {
    /// Who sent it.
    pub source: Node,
    /// Clear a latched emergency stop: the controller's and every drive's.
    pub emergency_stop: bool,
    /// Clear the controller's latched faults that wait for an operator (stale, non-finite or
    /// out-of-range readings, a robot or bus error).
    pub faults: bool,
}

impl ClearRepr {
    /// The tool's clear of everything an operator may clear.
    pub const TOOL_ALL: ClearRepr = ClearRepr {
        source: Node::Tool,
        emergency_stop: true,
        faults: true,
    };

    /// Decodes and validates: a node id, and a flag byte with at least one of bits 0–1 set and
    /// the reserved bits 2–7 clear.
    pub fn parse<T: AsRef<[u8]>>(packet: &ClearPacket<T>) -> Result<Self, Error> {
        let source = Node::from_id(packet.source()).ok_or(Error::OutOfRange {
            signal: "Source",
            raw: packet.source() as i64,
        })?;
        let flags = packet.flags();
        if flags == 0 || flags & !(CLEAR_EMERGENCY_STOP | CLEAR_FAULTS) != 0 {
            return Err(Error::OutOfRange {
                signal: "ClearFlags",
                raw: flags as i64,
            });
        }
        Ok(ClearRepr {
            source,
            emergency_stop: flags & CLEAR_EMERGENCY_STOP != 0,
            faults: flags & CLEAR_FAULTS != 0,
        })
    }

    /// Whether this clear covers a latched gate fault `code`: an e-stop by its flag, any
    /// other by the faults' flag.
    pub const fn covers(&self, code: FaultCode) -> bool {
        match code {
            FaultCode::EmergencyStop => self.emergency_stop,
            _ => self.faults,
        }
    }

    /// The data length, bytes.
    pub const fn buffer_len(&self) -> usize {
        2
    }

    /// Encodes into `packet`. A clear of nothing is never sent: such a repr encodes with the
    /// flag byte 0, which every receiver refuses.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut ClearPacket<T>) {
        packet.set_source(self.source.id());
        let mut flags = 0;
        if self.emergency_stop {
            flags |= CLEAR_EMERGENCY_STOP;
        }
        if self.faults {
            flags |= CLEAR_FAULTS;
        }
        packet.set_flags(flags);
    }
}
