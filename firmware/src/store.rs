//! The learner's state in flash: saved between trials (torque off), wear-levelled over a ring
//! of slots, the newest sound record loaded at start.
//!
//! The flash is anything that implements `embedded-storage`'s [`NorFlash`] (a board's HAL):
//! erasing sets a sector to 0xFF, programming only clears bits, in words of `WRITE_SIZE` bytes.
//! The store owns a region of `slots` slots of `sectors_per_slot` erase sectors each:
//!
//! ```text
//! slot    header (one record, padded to WRITE_SIZE)                         payload
//! 0       magic "FFLS" | sequence u32 | length u32 | payload CRC | header CRC   the blob
//! 1       …
//! ```
//!
//! Integers are little-endian; both CRCs are CRC-32 (ISO-HDLC, as zlib, the blob's own), the
//! header's over the 16 bytes before it. The payload is the learner's state as a parameter
//! blob ([`crate::params`]), which carries its own checks (magic, version, fingerprint, CRC,
//! finite values).
//!
//! **Saving** erases the slot after the newest record (the oldest one, in a ring), programs the
//! payload, and programs the header last: the header is the commit. The newest record is never
//! touched by a save, so a power cut at any point of a save leaves it loadable: a save cut short
//! loses that save only, the trial it would have kept.
//!
//! **Loading** reads the slots' headers, takes the records whose header checks, newest
//! (highest sequence number) first, and returns the first whose payload passes its CRC (and,
//! with [`FlashStore::load_blob`], the blob's own checks). Nothing read from flash can make it
//! panic: a damaged record is skipped, and no record is `None`.
//!
//! **Wear**: each save erases one slot's sectors once, the slots in turn, so over any run of
//! saves the erase counts of the region's sectors differ by at most one. Sequence numbers are
//! u32: at a save per trial they do not run out.

use core::fmt;

use embedded_storage::nor_flash::{NorFlash, NorFlashError, NorFlashErrorKind};

use crate::params::{self, Loaded, ParamsError, Target};

/// The first four bytes of a record.
pub const RECORD_MAGIC: [u8; 4] = *b"FFLS";
/// Bytes of a record's header before padding.
pub const HEADER_BYTES: usize = 20;
/// Largest `WRITE_SIZE` the store handles, bytes (the STM32H7's flash word is 32).
pub const MAX_WRITE_SIZE: usize = 64;
// Bytes read from flash at a time while checking a payload's CRC.
const CHUNK: usize = 64;

const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Where the store lives in the flash.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Offset of the region in the flash, bytes; a multiple of `ERASE_SIZE`.
    pub base: u32,
    /// Slots in the ring; at least 2.
    pub slots: u32,
    /// Erase sectors per slot; at least 1.
    pub sectors_per_slot: u32,
}

/// Why the store could not save or load.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum StoreError {
    /// The layout does not fit the flash (fewer than 2 slots, no sectors, unaligned base, past
    /// the end) or the flash's `WRITE_SIZE` exceeds [`MAX_WRITE_SIZE`].
    BadLayout,
    /// The payload is larger than a slot holds.
    TooLarge {
        /// Bytes of the payload.
        len: usize,
        /// Bytes a slot holds.
        capacity: usize,
    },
    /// The buffer is smaller than the record's payload.
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
    },
    /// The flash reported an error.
    Flash(NorFlashErrorKind),
    /// No record's blob passed the blob's checks; the newest record's reason.
    Blob(ParamsError),
}

impl fmt::Display for StoreError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BadLayout => f.write_str("the store's layout does not fit the flash"),
            Self::TooLarge { len, capacity } => {
                write!(f, "payload of {len} bytes, a slot holds {capacity}")
            }
            Self::BufferTooSmall { needed } => write!(f, "buffer too small: {needed} bytes"),
            Self::Flash(kind) => write!(f, "flash error: {kind}"),
            Self::Blob(e) => write!(f, "no stored blob loads: {e}"),
        }
    }
}

impl core::error::Error for StoreError {}

fn flash_error<E: NorFlashError>(e: E) -> StoreError {
    StoreError::Flash(e.kind())
}

/// A sound record found in flash.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Record {
    /// Its slot, 0-based.
    pub slot: u32,
    /// Its sequence number: saves since the store was first used, from 1.
    pub sequence: u32,
    /// Bytes of its payload.
    pub len: usize,
}

#[derive(Clone, Copy)]
struct Header {
    sequence: u32,
    len: u32,
    payload_crc: u32,
}

impl Header {
    fn to_bytes(self) -> [u8; HEADER_BYTES] {
        let mut b = [0u8; HEADER_BYTES];
        b[..4].copy_from_slice(&RECORD_MAGIC);
        b[4..8].copy_from_slice(&self.sequence.to_le_bytes());
        b[8..12].copy_from_slice(&self.len.to_le_bytes());
        b[12..16].copy_from_slice(&self.payload_crc.to_le_bytes());
        let crc = CRC.checksum(&b[..16]);
        b[16..20].copy_from_slice(&crc.to_le_bytes());
        b
    }

    fn from_bytes(b: &[u8; HEADER_BYTES]) -> Option<Header> {
        let word = |i: usize| u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        (b[..4] == RECORD_MAGIC && CRC.checksum(&b[..16]) == word(16)).then(|| Header {
            sequence: word(4),
            len: word(8),
            payload_crc: word(12),
        })
    }
}

/// The learner's state in a region of a NOR flash (module doc).
pub struct FlashStore<F> {
    flash: F,
    layout: Layout,
}

impl<F: NorFlash> FlashStore<F> {
    /// The store over `layout` of `flash`, checked against the flash's geometry.
    pub fn new(flash: F, layout: Layout) -> Result<Self, StoreError> {
        let slot_bytes = (layout.sectors_per_slot as usize).checked_mul(F::ERASE_SIZE);
        let end = slot_bytes
            .and_then(|s| s.checked_mul(layout.slots as usize))
            .and_then(|r| r.checked_add(layout.base as usize));
        let fits = matches!(end, Some(end) if end <= flash.capacity() && end <= u32::MAX as usize);
        if layout.slots < 2
            || layout.sectors_per_slot == 0
            || !fits
            || F::ERASE_SIZE == 0
            || !(layout.base as usize).is_multiple_of(F::ERASE_SIZE)
            || F::WRITE_SIZE == 0
            || F::WRITE_SIZE > MAX_WRITE_SIZE
            || !CHUNK.is_multiple_of(F::READ_SIZE.max(1))
            || !header_area::<F>().is_multiple_of(F::READ_SIZE.max(1))
        {
            return Err(StoreError::BadLayout);
        }
        Ok(FlashStore { flash, layout })
    }

    /// The flash.
    pub fn flash(&self) -> &F {
        &self.flash
    }

    /// The flash, back.
    pub fn into_inner(self) -> F {
        self.flash
    }

    /// The layout.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Bytes of payload a slot holds.
    pub fn capacity(&self) -> usize {
        self.slot_bytes() - header_area::<F>()
    }

    fn slot_bytes(&self) -> usize {
        self.layout.sectors_per_slot as usize * F::ERASE_SIZE
    }

    fn slot_offset(&self, slot: u32) -> u32 {
        self.layout.base + slot * self.slot_bytes() as u32
    }

    // The slot's header if it checks and its length fits the slot.
    fn header(&mut self, slot: u32) -> Result<Option<Header>, StoreError> {
        let mut area = [0u8; HEADER_BYTES.next_multiple_of(CHUNK)];
        let n = header_area::<F>().min(area.len());
        self.flash
            .read(self.slot_offset(slot), &mut area[..n])
            .map_err(flash_error)?;
        let mut bytes = [0u8; HEADER_BYTES];
        bytes.copy_from_slice(&area[..HEADER_BYTES]);
        Ok(Header::from_bytes(&bytes).filter(|h| h.len as usize <= self.capacity()))
    }

    // Streams the payload of `slot` through `sink`, `CHUNK` bytes at a time.
    fn read_payload(
        &mut self,
        slot: u32,
        len: usize,
        mut sink: impl FnMut(usize, &[u8]),
    ) -> Result<(), StoreError> {
        let start = self.slot_offset(slot) + header_area::<F>() as u32;
        let mut buf = [0u8; CHUNK];
        let mut at = 0;
        while at < len {
            let n = (len - at).min(CHUNK);
            // Read whole READ_SIZE units; the tail past `len` is ignored.
            let read = n.next_multiple_of(F::READ_SIZE.max(1)).min(CHUNK);
            self.flash
                .read(start + at as u32, &mut buf[..read])
                .map_err(flash_error)?;
            sink(at, &buf[..n]);
            at += n;
        }
        Ok(())
    }

    // Whether the record's payload passes its CRC.
    fn payload_sound(&mut self, slot: u32, header: Header) -> Result<bool, StoreError> {
        let mut digest = CRC.digest();
        self.read_payload(slot, header.len as usize, |_, bytes| digest.update(bytes))?;
        Ok(digest.finalize() == header.payload_crc)
    }

    /// The sound records (header and payload CRC), newest first, in `out`; returns how many.
    /// With more sound records than `out` holds, the newest are kept.
    pub fn sound_records(&mut self, out: &mut [Option<Record>]) -> Result<usize, StoreError> {
        out.fill(None);
        for slot in 0..self.layout.slots {
            let Some(h) = self.header(slot)? else {
                continue;
            };
            if !self.payload_sound(slot, h)? {
                continue;
            }
            let record = Record {
                slot,
                sequence: h.sequence,
                len: h.len as usize,
            };
            // Into an empty entry, or over the oldest if it is older.
            let oldest = out
                .iter_mut()
                .min_by_key(|r| r.map_or(0, |r| u64::from(r.sequence) + 1));
            if let Some(entry) = oldest
                && entry.is_none_or(|r| r.sequence < record.sequence)
            {
                *entry = Some(record);
            }
        }
        out.sort_unstable_by_key(|r| core::cmp::Reverse(r.map(|r| r.sequence)));
        Ok(out.iter().filter(|r| r.is_some()).count())
    }

    /// The newest sound record (header and payload CRC), `None` if there is none.
    pub fn newest(&mut self) -> Result<Option<Record>, StoreError> {
        let mut one = [None];
        self.sound_records(&mut one)?;
        Ok(one[0])
    }

    /// Where `record`'s payload starts in the flash, bytes: for a flash the core reads
    /// memory-mapped, the payload can be used where it lies instead of copied into a buffer.
    pub fn payload_offset(&self, record: &Record) -> u32 {
        self.slot_offset(record.slot) + header_area::<F>() as u32
    }

    /// Copies the newest sound record's payload into `buf`; returns it, or `None` if there is
    /// no record.
    pub fn load<'b>(&mut self, buf: &'b mut [u8]) -> Result<Option<&'b [u8]>, StoreError> {
        let Some(record) = self.newest()? else {
            return Ok(None);
        };
        self.copy_payload(record, buf).map(Some)
    }

    fn copy_payload<'b>(
        &mut self,
        record: Record,
        buf: &'b mut [u8],
    ) -> Result<&'b [u8], StoreError> {
        if buf.len() < record.len {
            return Err(StoreError::BufferTooSmall { needed: record.len });
        }
        self.read_payload(record.slot, record.len, |at, bytes| {
            buf[at..at + bytes.len()].copy_from_slice(bytes)
        })?;
        Ok(&buf[..record.len])
    }

    /// Loads the newest record whose payload is a blob that passes every check of
    /// [`params::decode`] against `fingerprint` into `target`, reading through `buf`; a record
    /// whose blob is refused is passed over for the one before it. `Ok(None)`: no record.
    pub fn load_blob(
        &mut self,
        buf: &mut [u8],
        fingerprint: u32,
        mut target: Target<'_>,
    ) -> Result<Option<(Record, Loaded)>, StoreError> {
        let mut records = [None; 8];
        let n = self.sound_records(&mut records)?;
        let mut first_error = None;
        for record in records[..n].iter().flatten() {
            let blob = match self.copy_payload(*record, buf) {
                Ok(blob) => blob,
                Err(e) => {
                    first_error.get_or_insert(e);
                    continue;
                }
            };
            // Check first, so that a refused blob cannot half-load into `target`.
            match params::decode(blob, fingerprint, Target::None) {
                Ok(_) => {}
                Err(e) => {
                    first_error.get_or_insert(StoreError::Blob(e));
                    continue;
                }
            }
            let reborrow = match &mut target {
                Target::None => Target::None,
                Target::Policy(p) => Target::Policy(p),
                Target::Models(m) => Target::Models(m),
            };
            let loaded = params::decode(blob, fingerprint, reborrow).map_err(StoreError::Blob)?;
            return Ok(Some((*record, loaded)));
        }
        match first_error {
            Some(e) => Err(e),
            None => Ok(None),
        }
    }

    /// Saves `payload` as the newest record, in the slot after the newest one; returns the new
    /// record. A power cut during it leaves the records before it as they were.
    pub fn save(&mut self, payload: &[u8]) -> Result<Record, StoreError> {
        if payload.len() > self.capacity() {
            return Err(StoreError::TooLarge {
                len: payload.len(),
                capacity: self.capacity(),
            });
        }
        self.save_with(|w| w.write(payload))
    }

    /// Saves the payload that `fill` writes into the [`PayloadWriter`] it is given, in pieces
    /// of any size, as the newest record: [`FlashStore::save`] for a payload that is in no
    /// buffer (a board streams the learner's blob, [`crate::params::encode_into`]). The slot is
    /// erased first; the header, the commit, is programmed only if `fill` returns `Ok` and
    /// every byte went to flash. A payload longer than a slot fails with
    /// [`StoreError::TooLarge`] and leaves no record.
    pub fn save_with<E>(
        &mut self,
        fill: impl FnOnce(&mut PayloadWriter<'_, F>) -> Result<(), E>,
    ) -> Result<Record, E>
    where
        E: From<StoreError>,
    {
        // The slot after the newest sound record, so that a save never erases it; a sequence
        // number above every header that checks.
        let newest = self.newest()?;
        let mut sequence = 0u32;
        for slot in 0..self.layout.slots {
            if let Some(h) = self.header(slot)? {
                sequence = sequence.max(h.sequence);
            }
        }
        let sequence = sequence.saturating_add(1);
        let slot = newest.map_or(0, |r| (r.slot + 1) % self.layout.slots);
        let from = self.slot_offset(slot);
        self.flash
            .erase(from, from + self.slot_bytes() as u32)
            .map_err(flash_error)?;
        let capacity = self.capacity();
        let mut writer = PayloadWriter {
            flash: &mut self.flash,
            start: from + header_area::<F>() as u32,
            capacity,
            len: 0,
            word: [0xFF; MAX_WRITE_SIZE],
            fill: 0,
            digest: STORE_CRC.digest(),
        };
        fill(&mut writer)?;
        // The last word, padded with 0xFF.
        if writer.fill > 0 {
            let at = writer.start + (writer.len - writer.fill) as u32;
            writer.word[writer.fill..].fill(0xFF);
            writer
                .flash
                .write(at, &writer.word[..F::WRITE_SIZE])
                .map_err(flash_error)?;
        }
        let len = writer.len;
        let payload_crc = writer.digest.finalize();
        // The header, last: the commit.
        let header = Header {
            sequence,
            len: len as u32,
            payload_crc,
        };
        let mut area = [0xFFu8; HEADER_BYTES.next_multiple_of(MAX_WRITE_SIZE)];
        area[..HEADER_BYTES].copy_from_slice(&header.to_bytes());
        self.flash
            .write(from, &area[..header_area::<F>()])
            .map_err(flash_error)?;
        Ok(Record {
            slot,
            sequence,
            len,
        })
    }
}

// The CRC for a payload streamed through a `PayloadWriter` (a static: its digest borrows it).
static STORE_CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// A save's payload on its way into the erased slot ([`FlashStore::save_with`]): whole words go
/// to flash as they fill, each programmed once.
pub struct PayloadWriter<'a, F> {
    flash: &'a mut F,
    start: u32,
    capacity: usize,
    // Bytes written so far; the last `fill` of them wait in `word`.
    len: usize,
    word: [u8; MAX_WRITE_SIZE],
    fill: usize,
    digest: crc::Digest<'static, u32>,
}

impl<F: NorFlash> PayloadWriter<'_, F> {
    /// Appends `bytes` to the payload.
    pub fn write(&mut self, mut bytes: &[u8]) -> Result<(), StoreError> {
        if self.len + bytes.len() > self.capacity {
            return Err(StoreError::TooLarge {
                len: self.len + bytes.len(),
                capacity: self.capacity,
            });
        }
        self.digest.update(bytes);
        let word = F::WRITE_SIZE;
        // Top up a part-filled word first.
        if self.fill > 0 {
            let n = (word - self.fill).min(bytes.len());
            self.word[self.fill..self.fill + n].copy_from_slice(&bytes[..n]);
            (self.fill, self.len, bytes) = (self.fill + n, self.len + n, &bytes[n..]);
            if self.fill < word {
                return Ok(());
            }
            let at = self.start + (self.len - word) as u32;
            self.flash
                .write(at, &self.word[..word])
                .map_err(flash_error)?;
            self.fill = 0;
        }
        // Whole words straight from `bytes`; the rest waits.
        let whole = bytes.len() - bytes.len() % word;
        if whole > 0 {
            self.flash
                .write(self.start + self.len as u32, &bytes[..whole])
                .map_err(flash_error)?;
            self.len += whole;
        }
        let tail = &bytes[whole..];
        self.word[..tail.len()].copy_from_slice(tail);
        self.fill = tail.len();
        self.len += tail.len();
        Ok(())
    }

    /// Bytes of payload written so far.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing was written yet.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl From<crate::params::ParamsError> for StoreError {
    fn from(e: crate::params::ParamsError) -> Self {
        StoreError::Blob(e)
    }
}

// Bytes the header takes in a slot: whole words, so the payload starts on a word.
const fn header_area<F: NorFlash>() -> usize {
    HEADER_BYTES.next_multiple_of(if F::WRITE_SIZE == 0 { 1 } else { F::WRITE_SIZE })
}

#[cfg(test)]
mod tests;
