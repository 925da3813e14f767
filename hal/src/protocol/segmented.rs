//! Segmented transfer: a blob (a learned policy, parameters) sent to a running controller in
//! 7-byte segments, checked by a CRC-32C over the whole blob.
//!
//! ```text
//! tool                                        controller
//!  BLOB_SEGMENT START  kind, length, CRC-32C ─►  Reassembler: fits? → BLOB_STATUS Ready
//!  BLOB_SEGMENT DATA   seq 0, bytes 0..7     ─►  in order? → copied, CRC updated
//!  BLOB_SEGMENT DATA   seq 1, bytes 7..14    ─►  …
//!  …                   (≤ 1 segment per 10 ms)
//!  BLOB_SEGMENT DATA   last, 1..7 bytes      ─►  length reached, CRC equal → BLOB_STATUS Complete
//! ```
//!
//! A `BLOB_SEGMENT` frame starts with a header byte: bits 7–6 the segment type (0 START, 1 DATA,
//! 2 ABORT), bits 5–0 the blob kind (START), the sequence number modulo 64 (DATA) or zero
//! (ABORT).
//!
//! ```text
//! START  8 B   [0] 0b00kkkkkk  [1..4] total length u24 (1 ..= 16 MiB − 1)  [4..8] CRC-32C u32
//! DATA   2–8 B [0] 0b01ssssss  [1..] payload: 7 bytes, except the last segment (the remainder)
//! ABORT  1 B   [0] 0b10000000
//! BLOB_STATUS 5 B  [0] status  [1] blob kind (0: none)  [2..5] bytes received u24
//! ```
//!
//! CAN delivers a sender's frames in order and retransmits corrupted ones, so a segment is lost
//! only when a receiver's queue overflows. The receiver does not ask for it again: any gap,
//! repeat or wrong length ends the transfer with a status, and the tool starts over. The
//! sequence number finds a lost segment at once; the CRC-32C (Castagnoli: Hamming distance 4 up
//! to 2³¹ bits, where the zlib CRC-32 drops to 3 beyond ~11 KB — Koopman 2002) catches whatever
//! else. The controller answers with at most one `BLOB_STATUS` per 100 ms.
//!
//! [`Sender`] turns a blob into frames; [`Reassembler`] puts them back together into storage the
//! caller provides (an array on a board, a `Vec` on Linux), never allocating, in constant time
//! per segment (the CRC is updated as segments arrive, so the last one costs no more than the
//! first).

use crc::{CRC_32_ISCSI, Crc, Digest};

use super::{Error, RawFrame, check_len};

/// The CRC of a whole blob: CRC-32C (iSCSI, Castagnoli).
pub static BLOB_CRC: Crc<u32> = Crc::<u32>::new(&CRC_32_ISCSI);

/// The longest blob a transfer can announce, bytes (24-bit length: 16 MiB − 1). The firmware's
/// full learned state is ~800 KB, the policy alone ~19 KB.
pub const MAX_BLOB_LEN: u32 = 0xFF_FFFF;
/// Payload bytes per `DATA` segment.
pub const SEGMENT_PAYLOAD: usize = 7;
/// The sender's pace: at most one segment per this period, µs. 10 ms keeps the 5-link robot's
/// worst-case load under 60 % with a transfer running (see [`super::schedule`]): 700 B/s, the
/// 19 KB policy in ~28 s.
pub const SEGMENT_PERIOD_US: u32 = 10_000;
/// The receiver's pace: at most one `BLOB_STATUS` per this period, µs.
pub const STATUS_MIN_INTERVAL_US: u32 = 100_000;
/// Sequence numbers count modulo this.
pub const SEQUENCE_MODULO: u8 = 64;

const TYPE_START: u8 = 0;
const TYPE_DATA: u8 = 1;
const TYPE_ABORT: u8 = 2;

/// What a blob is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum BlobKind {
    /// The firmware's learned-state blob ("FFLP": policy, optionally value and map), which
    /// checks itself again when loaded.
    LearnedState = 1,
    /// Controller parameters.
    Parameters = 2,
}

impl BlobKind {
    /// The kind with wire code `code`.
    pub const fn from_code(code: u8) -> Option<BlobKind> {
        match code {
            1 => Some(BlobKind::LearnedState),
            2 => Some(BlobKind::Parameters),
            _ => None,
        }
    }

    /// The wire code.
    pub const fn code(self) -> u8 {
        self as u8
    }
}

// ---------------------------------------------------------------------------------------------
// BLOB_SEGMENT

/// A view over the data of a `BLOB_SEGMENT` frame.
#[derive(Debug, Clone)]
pub struct SegmentPacket<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> SegmentPacket<T> {
    /// A view without a length check; accessors may panic on a short buffer.
    pub const fn new_unchecked(buffer: T) -> Self {
        SegmentPacket { buffer }
    }

    /// A view whose accessors never panic: the length (1 ..= 8) is checked here. Accessors of
    /// a START's fields read zeros past the end of a shorter frame; [`SegmentRepr::parse`]
    /// checks the length for each segment type.
    pub fn new_checked(buffer: T) -> Result<Self, Error> {
        let packet = Self::new_unchecked(buffer);
        packet.check_len()?;
        Ok(packet)
    }

    /// Checks the length.
    pub fn check_len(&self) -> Result<(), Error> {
        check_len("BlobSegment", self.buffer.as_ref().len(), 1, 8)
    }

    /// The buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    fn byte(&self, at: usize) -> u8 {
        self.buffer.as_ref().get(at).copied().unwrap_or(0)
    }

    /// The segment type (bits 7–6 of the header).
    pub fn segment_type(&self) -> u8 {
        self.byte(0) >> 6
    }

    /// The low six bits of the header: kind, sequence number or zero.
    pub fn header_low(&self) -> u8 {
        self.byte(0) & 0x3F
    }

    /// START: the total length.
    pub fn total_len(&self) -> u32 {
        u32::from_le_bytes([self.byte(1), self.byte(2), self.byte(3), 0])
    }

    /// START: the CRC-32C of the blob.
    pub fn crc(&self) -> u32 {
        u32::from_le_bytes([self.byte(4), self.byte(5), self.byte(6), self.byte(7)])
    }

    /// DATA: the payload (everything after the header).
    pub fn payload(&self) -> &[u8] {
        self.buffer.as_ref().get(1..).unwrap_or(&[])
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> SegmentPacket<T> {
    /// Sets the header byte from a type (2 bits) and the low six bits.
    pub fn set_header(&mut self, segment_type: u8, low: u8) {
        self.buffer.as_mut()[0] = (segment_type << 6) | (low & 0x3F);
    }

    /// START: sets the total length (24 bits) and the CRC.
    pub fn set_start_fields(&mut self, total_len: u32, crc: u32) {
        let b = self.buffer.as_mut();
        b[1..4].copy_from_slice(&total_len.to_le_bytes()[..3]);
        b[4..8].copy_from_slice(&crc.to_le_bytes());
    }

    /// DATA: the payload, for writing.
    pub fn payload_mut(&mut self) -> &mut [u8] {
        &mut self.buffer.as_mut()[1..]
    }
}

/// The payload of one `DATA` segment: a sequence number and 1 ..= 7 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct DataSegment {
    sequence: u8,
    len: u8,
    bytes: [u8; SEGMENT_PAYLOAD],
}

impl DataSegment {
    /// A segment, or `None` if `sequence ≥ 64` or the payload is empty or longer than 7 bytes.
    pub fn new(sequence: u8, payload: &[u8]) -> Option<DataSegment> {
        if sequence >= SEQUENCE_MODULO || payload.is_empty() || payload.len() > SEGMENT_PAYLOAD {
            return None;
        }
        let mut bytes = [0; SEGMENT_PAYLOAD];
        bytes[..payload.len()].copy_from_slice(payload);
        Some(DataSegment {
            sequence,
            len: payload.len() as u8,
            bytes,
        })
    }

    /// The sequence number, 0 ..= 63.
    pub const fn sequence(&self) -> u8 {
        self.sequence
    }

    /// The payload bytes.
    pub fn payload(&self) -> &[u8] {
        &self.bytes[..self.len as usize]
    }
}

/// A `BLOB_SEGMENT`, decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SegmentRepr {
    /// Begins a transfer (and abandons any under way).
    Start {
        /// What the blob is.
        kind: BlobKind,
        /// Its length, bytes, 1 ..= [`MAX_BLOB_LEN`].
        len: u32,
        /// Its CRC-32C ([`BLOB_CRC`]).
        crc: u32,
    },
    /// The next bytes.
    Data(DataSegment),
    /// The sender gives up the transfer under way.
    Abort,
}

impl SegmentRepr {
    /// Decodes and validates: the type, the kind, the length of each type, a non-zero total
    /// length, zero reserved bits.
    pub fn parse<T: AsRef<[u8]>>(packet: &SegmentPacket<T>) -> Result<Self, Error> {
        let len = packet.buffer.as_ref().len();
        match packet.segment_type() {
            TYPE_START => {
                check_len("BlobSegment start", len, 8, 8)?;
                let kind = BlobKind::from_code(packet.header_low()).ok_or(Error::OutOfRange {
                    signal: "BlobKind",
                    raw: packet.header_low() as i64,
                })?;
                let total = packet.total_len();
                if total == 0 {
                    return Err(Error::OutOfRange {
                        signal: "TotalLength",
                        raw: 0,
                    });
                }
                Ok(SegmentRepr::Start {
                    kind,
                    len: total,
                    crc: packet.crc(),
                })
            }
            TYPE_DATA => {
                check_len("BlobSegment data", len, 2, 8)?;
                // new() cannot fail here: sequence < 64 (six bits), payload 1 ..= 7 bytes.
                DataSegment::new(packet.header_low(), packet.payload())
                    .map(SegmentRepr::Data)
                    .ok_or(Error::Length {
                        message: "BlobSegment data",
                        min: 2,
                        max: 8,
                        actual: len as u8,
                    })
            }
            TYPE_ABORT => {
                check_len("BlobSegment abort", len, 1, 1)?;
                if packet.header_low() != 0 {
                    return Err(Error::OutOfRange {
                        signal: "SegmentHeader",
                        raw: packet.byte(0) as i64,
                    });
                }
                Ok(SegmentRepr::Abort)
            }
            other => Err(Error::OutOfRange {
                signal: "SegmentType",
                raw: other as i64,
            }),
        }
    }

    /// The data length, bytes.
    pub fn buffer_len(&self) -> usize {
        match self {
            SegmentRepr::Start { .. } => 8,
            SegmentRepr::Data(d) => 1 + d.payload().len(),
            SegmentRepr::Abort => 1,
        }
    }

    /// Encodes into `packet` (of [`SegmentRepr::buffer_len`] bytes). A START's length is
    /// written modulo 2²⁴: build one only with `len ≤ MAX_BLOB_LEN`, as [`Sender`] does.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut SegmentPacket<T>) {
        match self {
            SegmentRepr::Start { kind, len, crc } => {
                packet.set_header(TYPE_START, kind.code());
                packet.set_start_fields(*len, *crc);
            }
            SegmentRepr::Data(d) => {
                packet.set_header(TYPE_DATA, d.sequence());
                packet.payload_mut().copy_from_slice(d.payload());
            }
            SegmentRepr::Abort => packet.set_header(TYPE_ABORT, 0),
        }
    }

    /// As a frame.
    pub fn to_frame(&self) -> RawFrame {
        super::Message::BlobSegment(*self).emit()
    }
}

// ---------------------------------------------------------------------------------------------
// BLOB_STATUS

/// Why a transfer failed. The receiver drops what it had (except a completed blob, which a
/// failure never touches) and waits for a new START.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TransferError {
    /// All bytes arrived, but their CRC-32C differs from the START's.
    CrcMismatch,
    /// The announced length exceeds the receiver's storage.
    TooLarge,
    /// A segment arrived out of order (one was lost or repeated).
    SequenceError,
    /// A segment had the wrong number of bytes (7, or the remainder for the last).
    LengthMismatch,
    /// DATA without a START.
    NotStarted,
    /// A completed blob has not been taken yet; a new START is refused until it is.
    Busy,
}

impl TransferError {
    /// A short description.
    pub const fn description(self) -> &'static str {
        match self {
            TransferError::CrcMismatch => "blob CRC mismatch",
            TransferError::TooLarge => "blob larger than the receiver's storage",
            TransferError::SequenceError => "segment out of sequence",
            TransferError::LengthMismatch => "segment of the wrong length",
            TransferError::NotStarted => "segment without a start",
            TransferError::Busy => "a completed blob is still waiting to be taken",
        }
    }
}

impl core::fmt::Display for TransferError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.description())
    }
}

impl core::error::Error for TransferError {}

/// The receiver's state of a transfer, as `BLOB_STATUS` reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TransferStatus {
    /// A START was accepted; send the data (code 0).
    Ready,
    /// The blob is complete and its CRC matched (code 1).
    Complete,
    /// The sender's ABORT was honoured (code 2).
    Aborted,
    /// The transfer failed (codes 3 ..= 8).
    Failed(TransferError),
}

impl TransferStatus {
    /// The wire code.
    pub const fn code(self) -> u8 {
        match self {
            TransferStatus::Ready => 0,
            TransferStatus::Complete => 1,
            TransferStatus::Aborted => 2,
            TransferStatus::Failed(TransferError::CrcMismatch) => 3,
            TransferStatus::Failed(TransferError::TooLarge) => 4,
            TransferStatus::Failed(TransferError::SequenceError) => 5,
            TransferStatus::Failed(TransferError::LengthMismatch) => 6,
            TransferStatus::Failed(TransferError::NotStarted) => 7,
            TransferStatus::Failed(TransferError::Busy) => 8,
        }
    }

    /// The status with wire code `code`.
    pub const fn from_code(code: u8) -> Option<TransferStatus> {
        Some(match code {
            0 => TransferStatus::Ready,
            1 => TransferStatus::Complete,
            2 => TransferStatus::Aborted,
            3 => TransferStatus::Failed(TransferError::CrcMismatch),
            4 => TransferStatus::Failed(TransferError::TooLarge),
            5 => TransferStatus::Failed(TransferError::SequenceError),
            6 => TransferStatus::Failed(TransferError::LengthMismatch),
            7 => TransferStatus::Failed(TransferError::NotStarted),
            8 => TransferStatus::Failed(TransferError::Busy),
            _ => return None,
        })
    }
}

/// A view over the data of a `BLOB_STATUS` frame.
#[derive(Debug, Clone)]
pub struct TransferStatusPacket<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> TransferStatusPacket<T> {
    /// The data length, bytes.
    pub const LEN: usize = 5;

    /// A view without a length check; accessors may panic on a short buffer.
    pub const fn new_unchecked(buffer: T) -> Self {
        TransferStatusPacket { buffer }
    }

    /// A view whose accessors never panic: the length is checked here.
    pub fn new_checked(buffer: T) -> Result<Self, Error> {
        let packet = Self::new_unchecked(buffer);
        packet.check_len()?;
        Ok(packet)
    }

    /// Checks the length.
    pub fn check_len(&self) -> Result<(), Error> {
        check_len("BlobStatus", self.buffer.as_ref().len(), 5, 5)
    }

    /// The buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// The raw status code.
    pub fn status(&self) -> u8 {
        self.buffer.as_ref()[0]
    }

    /// The raw blob kind (0: none).
    pub fn kind(&self) -> u8 {
        self.buffer.as_ref()[1]
    }

    /// The bytes received.
    pub fn received(&self) -> u32 {
        let b = self.buffer.as_ref();
        u32::from_le_bytes([b[2], b[3], b[4], 0])
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> TransferStatusPacket<T> {
    /// Sets the fields (`received` modulo 2²⁴).
    pub fn set_fields(&mut self, status: u8, kind: u8, received: u32) {
        let b = self.buffer.as_mut();
        b[0] = status;
        b[1] = kind;
        b[2..5].copy_from_slice(&received.to_le_bytes()[..3]);
    }
}

/// A `BLOB_STATUS`, decoded: the receiver's answer to a transfer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TransferStatusRepr {
    /// The state of the transfer.
    pub status: TransferStatus,
    /// The kind of the blob it concerns, if known.
    pub kind: Option<BlobKind>,
    /// Bytes the receiver holds after the event (≤ [`MAX_BLOB_LEN`]).
    pub received: u32,
}

impl TransferStatusRepr {
    /// Decodes and validates the status and the kind.
    pub fn parse<T: AsRef<[u8]>>(packet: &TransferStatusPacket<T>) -> Result<Self, Error> {
        let status = TransferStatus::from_code(packet.status()).ok_or(Error::OutOfRange {
            signal: "Status",
            raw: packet.status() as i64,
        })?;
        let kind = match packet.kind() {
            0 => None,
            code => Some(BlobKind::from_code(code).ok_or(Error::OutOfRange {
                signal: "BlobKind",
                raw: code as i64,
            })?),
        };
        Ok(TransferStatusRepr {
            status,
            kind,
            received: packet.received(),
        })
    }

    /// The data length, bytes.
    pub const fn buffer_len(&self) -> usize {
        5
    }

    /// Encodes into `packet`.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut TransferStatusPacket<T>) {
        let kind = match self.kind {
            Some(k) => k.code(),
            None => 0,
        };
        packet.set_fields(self.status.code(), kind, self.received.min(MAX_BLOB_LEN));
    }
}

// ---------------------------------------------------------------------------------------------
// Sender

/// Cuts a blob into `BLOB_SEGMENT` frames: a START, then DATA segments in order.
///
/// The caller paces them (one per [`SEGMENT_PERIOD_US`]), waits for `Ready` after the START,
/// and starts over ([`Sender::restart`]) if the receiver reports a failure.
#[derive(Debug, Clone)]
pub struct Sender<'a> {
    kind: BlobKind,
    blob: &'a [u8],
    crc: u32,
    offset: usize,
    sequence: u8,
    started: bool,
}

impl<'a> Sender<'a> {
    /// A sender of `blob`, or `None` if it is empty or longer than [`MAX_BLOB_LEN`].
    pub fn new(kind: BlobKind, blob: &'a [u8]) -> Option<Sender<'a>> {
        if blob.is_empty() || blob.len() > MAX_BLOB_LEN as usize {
            return None;
        }
        Some(Sender {
            kind,
            blob,
            crc: BLOB_CRC.checksum(blob),
            offset: 0,
            sequence: 0,
            started: false,
        })
    }

    /// The CRC-32C the START announces.
    pub const fn crc(&self) -> u32 {
        self.crc
    }

    /// Frames in the whole transfer: the START and ⌈len / 7⌉ DATA segments.
    pub const fn frames_total(&self) -> usize {
        1 + self.blob.len().div_ceil(SEGMENT_PAYLOAD)
    }

    /// Whether every frame has been handed out.
    pub const fn is_done(&self) -> bool {
        self.started && self.offset == self.blob.len()
    }

    /// Begins again with the START.
    pub fn restart(&mut self) {
        self.offset = 0;
        self.sequence = 0;
        self.started = false;
    }

    /// The segment that gives up the transfer.
    pub fn abort_frame() -> RawFrame {
        SegmentRepr::Abort.to_frame()
    }

    /// The next segment, or `None` when all are out.
    pub fn next_segment(&mut self) -> Option<SegmentRepr> {
        if !self.started {
            self.started = true;
            return Some(SegmentRepr::Start {
                kind: self.kind,
                len: self.blob.len() as u32,
                crc: self.crc,
            });
        }
        let rest = self.blob.get(self.offset..).unwrap_or(&[]);
        let chunk = rest.get(..SEGMENT_PAYLOAD).unwrap_or(rest);
        let segment = DataSegment::new(self.sequence, chunk)?;
        self.offset += chunk.len();
        self.sequence = (self.sequence + 1) % SEQUENCE_MODULO;
        Some(SegmentRepr::Data(segment))
    }
}

impl Iterator for Sender<'_> {
    type Item = RawFrame;

    fn next(&mut self) -> Option<RawFrame> {
        self.next_segment().map(|s| s.to_frame())
    }
}

// ---------------------------------------------------------------------------------------------
// Reassembler

/// What a segment did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Progress {
    /// A START was accepted.
    Started {
        /// The blob's kind.
        kind: BlobKind,
        /// Its announced length, bytes.
        len: u32,
    },
    /// Bytes were added.
    Receiving {
        /// Bytes held.
        received: u32,
        /// Bytes announced.
        len: u32,
    },
    /// The last bytes arrived and the CRC matched: [`Reassembler::blob`] has it.
    Complete {
        /// The blob's kind.
        kind: BlobKind,
        /// Its length, bytes.
        len: u32,
    },
    /// The transfer under way was aborted by its sender.
    Aborted,
    /// An ABORT with no transfer under way.
    Ignored,
}

enum State {
    Idle,
    Receiving {
        kind: BlobKind,
        len: u32,
        crc: u32,
        received: u32,
        next_sequence: u8,
        digest: Digest<'static, u32>,
    },
    Complete {
        kind: BlobKind,
        len: u32,
    },
}

/// Puts a segmented blob back together into caller-provided storage.
///
/// The storage's length is the capacity; a START that announces more is refused
/// ([`TransferError::TooLarge`]). Nothing allocates, and each segment costs a copy of at most
/// 7 bytes and a CRC update of the same bytes.
pub struct Reassembler<B> {
    storage: B,
    state: State,
}

impl<B: AsRef<[u8]> + AsMut<[u8]>> Reassembler<B> {
    /// A reassembler with `storage` as its buffer, idle.
    pub fn new(storage: B) -> Self {
        Reassembler {
            storage,
            state: State::Idle,
        }
    }

    /// The largest blob it accepts, bytes.
    pub fn capacity(&self) -> usize {
        self.storage.as_ref().len()
    }

    /// Bytes held: of the transfer under way, or of the completed blob.
    pub fn received(&self) -> u32 {
        match self.state {
            State::Idle => 0,
            State::Receiving { received, .. } => received,
            State::Complete { len, .. } => len,
        }
    }

    /// The kind of the transfer under way or of the completed blob.
    pub fn kind(&self) -> Option<BlobKind> {
        match self.state {
            State::Idle => None,
            State::Receiving { kind, .. } | State::Complete { kind, .. } => Some(kind),
        }
    }

    /// The completed blob, if there is one.
    pub fn blob(&self) -> Option<(BlobKind, &[u8])> {
        match self.state {
            State::Complete { kind, len } => {
                Some((kind, self.storage.as_ref().get(..len as usize)?))
            }
            _ => None,
        }
    }

    /// Drops the completed blob (or any transfer under way); the next START is accepted.
    pub fn release(&mut self) {
        self.state = State::Idle;
    }

    /// Takes one segment. An error ends the transfer under way (a completed blob stays).
    pub fn receive(&mut self, segment: &SegmentRepr) -> Result<Progress, TransferError> {
        match *segment {
            SegmentRepr::Start { kind, len, crc } => {
                if matches!(self.state, State::Complete { .. }) {
                    return Err(TransferError::Busy);
                }
                if len as usize > self.capacity() {
                    self.state = State::Idle;
                    return Err(TransferError::TooLarge);
                }
                self.state = State::Receiving {
                    kind,
                    len,
                    crc,
                    received: 0,
                    next_sequence: 0,
                    digest: BLOB_CRC.digest(),
                };
                Ok(Progress::Started { kind, len })
            }
            SegmentRepr::Abort => match self.state {
                State::Receiving { .. } => {
                    self.state = State::Idle;
                    Ok(Progress::Aborted)
                }
                _ => Ok(Progress::Ignored),
            },
            SegmentRepr::Data(data) => self.receive_data(&data),
        }
    }

    fn receive_data(&mut self, data: &DataSegment) -> Result<Progress, TransferError> {
        let (kind, len, crc, received, next_sequence) = match self.state {
            State::Receiving {
                kind,
                len,
                crc,
                received,
                next_sequence,
                ..
            } => (kind, len, crc, received, next_sequence),
            _ => return Err(TransferError::NotStarted),
        };
        let payload = data.payload();
        // Every segment carries 7 bytes but the last, which carries the remainder.
        let expected = (len.saturating_sub(received) as usize).min(SEGMENT_PAYLOAD);
        let check = if data.sequence() != next_sequence {
            Err(TransferError::SequenceError)
        } else if payload.len() != expected {
            Err(TransferError::LengthMismatch)
        } else {
            Ok(())
        };
        if let Err(e) = check {
            self.state = State::Idle;
            return Err(e);
        }
        let start = received as usize;
        let end = start + payload.len();
        // In bounds: end ≤ len ≤ capacity, checked at START and just above.
        if let Some(dst) = self.storage.as_mut().get_mut(start..end) {
            dst.copy_from_slice(payload);
        }
        let received = end as u32;
        if let State::Receiving {
            digest,
            received: held,
            next_sequence: next,
            ..
        } = &mut self.state
        {
            digest.update(payload);
            *held = received;
            *next = (next_sequence + 1) % SEQUENCE_MODULO;
        }
        if received < len {
            return Ok(Progress::Receiving { received, len });
        }
        let State::Receiving { digest, .. } = core::mem::replace(&mut self.state, State::Idle)
        else {
            return Err(TransferError::NotStarted);
        };
        if digest.finalize() != crc {
            return Err(TransferError::CrcMismatch);
        }
        self.state = State::Complete { kind, len };
        Ok(Progress::Complete { kind, len })
    }

    /// The `BLOB_STATUS` to answer an outcome of [`Reassembler::receive`] with, if it needs
    /// one: START accepted, complete, aborted, or failed. Plain progress needs none.
    pub fn status_for(
        &self,
        outcome: &Result<Progress, TransferError>,
    ) -> Option<TransferStatusRepr> {
        let status = match outcome {
            Ok(Progress::Started { .. }) => TransferStatus::Ready,
            Ok(Progress::Complete { .. }) => TransferStatus::Complete,
            Ok(Progress::Aborted) => TransferStatus::Aborted,
            Ok(Progress::Receiving { .. } | Progress::Ignored) => return None,
            Err(e) => TransferStatus::Failed(*e),
        };
        Some(TransferStatusRepr {
            status,
            kind: self.kind(),
            received: self.received(),
        })
    }
}

impl<B> core::fmt::Debug for Reassembler<B> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let mut d = f.debug_struct("Reassembler");
        match self.state {
            State::Idle => d.field("state", &"idle"),
            State::Receiving {
                kind,
                len,
                received,
                next_sequence,
                ..
            } => d
                .field("state", &"receiving")
                .field("kind", &kind)
                .field("len", &len)
                .field("received", &received)
                .field("next_sequence", &next_sequence),
            State::Complete { kind, len } => d
                .field("state", &"complete")
                .field("kind", &kind)
                .field("len", &len),
        };
        d.finish()
    }
}

#[cfg(test)]
mod tests;
