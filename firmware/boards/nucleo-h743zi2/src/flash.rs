//! Flash bank 2 of the STM32H743ZI (1 MiB at 0x0810_0000, eight sectors of 128 KiB) as
//! embedded-storage's `NorFlash`, for `footfall_firmware::store::FlashStore`.
//!
//! stm32h7xx-hal's `UnlockedFlashBank` does the programming: a 256-bit flash word (32 bytes) at
//! a time, each word programmed once after an erase (the flash's ECC refuses a second program
//! of a word), sectors erased whole. This wrapper unlocks the bank for one operation at a time
//! (it locks again when the operation returns) and checks every offset and length against the
//! bank and the word and sector sizes first, returning an error where the HAL would pad, slice
//! out of bounds or erase a sector other than the one named. Bank 2 holds no code: erasing and
//! programming it does not stall the program running from bank 1 (the banks read while the
//! other writes).

use embedded_storage::nor_flash::{ErrorType, NorFlash, ReadNorFlash};
use footfall_board::h743::{SECTOR_BYTES, WORD_BYTES};
use footfall_board::persist::MappedFlash;
use stm32h7xx_hal::flash::{Error, LockedFlashBank};

/// Bank 2, for the learner's state.
pub struct Bank2 {
    bank: LockedFlashBank,
}

impl Bank2 {
    /// The bank, from the HAL's split of the flash (`FlashExt::split`'s second bank).
    pub fn new(bank: LockedFlashBank) -> Self {
        Bank2 { bank }
    }

    // `offset..offset + len` within the bank, or OutOfBounds.
    fn check(&self, offset: u32, len: usize) -> Result<usize, Error> {
        let from = offset as usize;
        match from.checked_add(len) {
            Some(end) if end <= self.bank.len() => Ok(from),
            _ => Err(Error::OutOfBounds),
        }
    }
}

impl MappedFlash for Bank2 {
    /// The bank's bytes as the core reads them (memory-mapped; the data cache is off).
    fn mapped(&self) -> &[u8] {
        self.bank.read_all()
    }
}

impl ErrorType for Bank2 {
    type Error = Error;
}

impl ReadNorFlash for Bank2 {
    const READ_SIZE: usize = 1;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), Error> {
        let from = self.check(offset, bytes.len())?;
        let src = self
            .mapped()
            .get(from..from + bytes.len())
            .ok_or(Error::OutOfBounds)?;
        bytes.copy_from_slice(src);
        Ok(())
    }

    fn capacity(&self) -> usize {
        self.bank.len()
    }
}

impl NorFlash for Bank2 {
    const WRITE_SIZE: usize = WORD_BYTES;
    const ERASE_SIZE: usize = SECTOR_BYTES;

    fn erase(&mut self, from: u32, to: u32) -> Result<(), Error> {
        if to < from {
            return Err(Error::OutOfBounds);
        }
        let start = self.check(from, (to - from) as usize)?;
        if !start.is_multiple_of(SECTOR_BYTES) || !(to as usize).is_multiple_of(SECTOR_BYTES) {
            return Err(Error::NotAligned);
        }
        let mut unlocked = self.bank.unlocked();
        for sector in start / SECTOR_BYTES..to as usize / SECTOR_BYTES {
            unlocked.erase_sector(sector as u8)?;
        }
        Ok(())
    }

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), Error> {
        let start = self.check(offset, bytes.len())?;
        if !start.is_multiple_of(WORD_BYTES) || !bytes.len().is_multiple_of(WORD_BYTES) {
            return Err(Error::NotAligned);
        }
        self.bank.unlocked().program(start, bytes.iter())
    }
}
