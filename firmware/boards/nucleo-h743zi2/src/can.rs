//! FDCAN1 in classic-CAN mode as footfall-hal's driver traits: a frame type for embedded-can,
//! the receive interrupt that empties both RX FIFOs into the stamped queues (`footfall_hal::rx`),
//! and the transmit side, `footfall_hal::tx`'s priority queue in front of the three TX buffers,
//! refilled from the transmission-complete interrupt.
//!
//! ```text
//! FDCAN1_IT0 (RF1N, RF0N) ─► FIFO 1 (e-stop, clear, heartbeats, blob segments) into the urgent
//!                            queue, then FIFO 0 (feedback) into the feedback queue; each frame
//!                            stamped with the cycle counter; a lost message counted
//! FDCAN1_IT1 (TC)         ─► the TX buffers refilled from the queue
//! ```

use core::cell::RefCell;
use core::convert::Infallible;

use critical_section::Mutex;
use fdcan::frame::{FrameFormat, RxFrameInfo, TxFrameHeader};
use fdcan::{FdCanControl, Fifo0, Fifo1, NormalOperationMode, ReceiveOverrun, Rx, Tx};
use footfall_hal::embedded_can::{self, Id, StandardId};
use footfall_hal::rx::RxProducer;
use footfall_hal::tx::{QUEUE_FRAMES, TxQueue, TxStats};
use stm32h7xx_hal::can::Can;
use stm32h7xx_hal::pac::FDCAN1;

/// The FDCAN1 peripheral as the fdcan crate drives it.
pub type Can1 = Can<FDCAN1>;
/// FDCAN1 running (normal operation).
pub type Mode = NormalOperationMode;

/// A classic CAN 2.0A frame: what the bus client builds and reads. Extended identifiers are not
/// part of the protocol: the filters refuse them and `new` makes none.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CanFrame {
    id: StandardId,
    remote: bool,
    dlc: u8,
    data: [u8; 8],
}

impl embedded_can::Frame for CanFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        let Id::Standard(id) = id.into() else {
            return None;
        };
        if data.len() > 8 {
            return None;
        }
        let mut bytes = [0; 8];
        bytes[..data.len()].copy_from_slice(data);
        Some(CanFrame {
            id,
            remote: false,
            dlc: data.len() as u8,
            data: bytes,
        })
    }

    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        let Id::Standard(id) = id.into() else {
            return None;
        };
        (dlc <= 8).then_some(CanFrame {
            id,
            remote: true,
            dlc: dlc as u8,
            data: [0; 8],
        })
    }

    fn is_extended(&self) -> bool {
        false
    }

    fn is_remote_frame(&self) -> bool {
        self.remote
    }

    fn id(&self) -> Id {
        Id::Standard(self.id)
    }

    fn dlc(&self) -> usize {
        usize::from(self.dlc)
    }

    fn data(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            &self.data[..usize::from(self.dlc.min(8))]
        }
    }
}

impl CanFrame {
    /// The frame a received element holds; `None` for an extended identifier (never accepted
    /// by the filters). Only the first 8 bytes count: the bus is classic CAN.
    fn received(info: &RxFrameInfo, bytes: &[u8]) -> Option<CanFrame> {
        let fdcan::id::Id::Standard(id) = info.id else {
            return None;
        };
        let id = StandardId::new(id.as_raw())?;
        let len = usize::from(info.len).min(8).min(bytes.len());
        if info.rtr {
            embedded_can::Frame::new_remote(id, len)
        } else {
            embedded_can::Frame::new(id, &bytes[..len])
        }
    }

    // The header fdcan transmits this frame with. fdcan sets the RTR bit exactly when the
    // length is 0, so a remote frame goes out with DLC 0 (the controller sends none) and a data
    // frame of no bytes as a remote frame (the protocol has none).
    fn header(&self) -> Option<TxFrameHeader> {
        Some(TxFrameHeader {
            len: if self.remote { 0 } else { self.dlc.min(8) },
            frame_format: FrameFormat::Standard,
            id: fdcan::id::StandardId::new(self.id.as_raw())?.into(),
            bit_rate_switching: false,
            marker: None,
        })
    }

    // A frame taken back out of a TX buffer (its header and data words).
    fn from_buffer(header: TxFrameHeader, words: &[u32]) -> Option<CanFrame> {
        let fdcan::id::Id::Standard(id) = header.id else {
            return None;
        };
        let id = StandardId::new(id.as_raw())?;
        let mut bytes = [0u8; 8];
        for (chunk, word) in bytes.chunks_exact_mut(4).zip(words) {
            chunk.copy_from_slice(&word.to_le_bytes());
        }
        let len = usize::from(header.len).min(8);
        embedded_can::Frame::new(id, &bytes[..len])
    }
}

/// The receive interrupt's state: both FIFOs, the control (its flags), the queues' producers.
pub struct RxSide {
    pub fifo0: Rx<Can1, Mode, Fifo0>,
    pub fifo1: Rx<Can1, Mode, Fifo1>,
    pub control: FdCanControl<Can1, Mode>,
    pub feedback: RxProducer<'static, CanFrame, u32>,
    pub urgent: RxProducer<'static, CanFrame, u32>,
}

/// Handed from `main` to the receive interrupt once.
pub static RX: Mutex<RefCell<Option<RxSide>>> = Mutex::new(RefCell::new(None));

impl RxSide {
    /// One receive interrupt: the new-message flags cleared first (a frame after the drain
    /// raises the interrupt again), then FIFO 1 (the urgent frames), then FIFO 0.
    pub fn on_interrupt(&mut self) {
        self.control.clear_interrupts(
            fdcan::interrupt::Interrupts::RX_FIFO0_NEW_MSG
                | fdcan::interrupt::Interrupts::RX_FIFO1_NEW_MSG,
        );
        let control = &mut self.control;
        drain(
            |buf| self.fifo1.receive(buf),
            &mut self.urgent,
            || control.clear_interrupt(fdcan::interrupt::Interrupt::RxFifo1MsgLost),
        );
        drain(
            |buf| self.fifo0.receive(buf),
            &mut self.feedback,
            || control.clear_interrupt(fdcan::interrupt::Interrupt::RxFifo0MsgLost),
        );
    }
}

/// Empties a receive FIFO into its queue, each frame stamped with the cycle counter. A message
/// the FIFO lost (it came with the FIFO full) is counted once and its flag cleared.
fn drain(
    mut receive: impl FnMut(&mut [u8]) -> nb::Result<ReceiveOverrun<RxFrameInfo>, Infallible>,
    queue: &mut RxProducer<'static, CanFrame, u32>,
    mut clear_lost: impl FnMut(),
) {
    // A whole FD element: fdcan copies the element's length, which classic CAN keeps ≤ 8.
    let mut buf = [0u8; 64];
    loop {
        let info = match receive(&mut buf) {
            Ok(ReceiveOverrun::NoOverrun(info)) => info,
            Ok(ReceiveOverrun::Overrun(info)) => {
                queue.counts().fifo_overrun();
                clear_lost();
                info
            }
            Err(nb::Error::WouldBlock) => break,
            Err(nb::Error::Other(never)) => match never {},
        };
        if let Some(frame) = CanFrame::received(&info, &buf) {
            queue.push(frame, cortex_m::peripheral::DWT::cycle_count());
        }
    }
}

/// The transmit side: FDCAN1's three TX buffers (a priority queue in the peripheral) and the
/// queue in front of them, shared by the tick (which queues a cycle's frames) and the
/// transmission-complete interrupt (which refills the buffers as frames go out).
pub struct TxSide {
    pub tx: Tx<Can1, Mode>,
    pub queue: TxQueue<CanFrame, QUEUE_FRAMES>,
}

/// Handed from `main`; the tick and the TX interrupt both use it, in critical sections.
pub static TX: Mutex<RefCell<Option<TxSide>>> = Mutex::new(RefCell::new(None));

/// The TX buffers as embedded-can's transmit, for the queue to fill.
struct Buffers<'a>(&'a mut Tx<Can1, Mode>);

/// FDCAN's transmit cannot fail (fdcan's error type is `Infallible`); this is what `Can` needs.
#[derive(Debug)]
pub enum Never {}

impl embedded_can::Error for Never {
    fn kind(&self) -> embedded_can::ErrorKind {
        match *self {}
    }
}

impl embedded_can::nb::Can for Buffers<'_> {
    type Frame = CanFrame;
    type Error = Never;

    fn transmit(&mut self, frame: &CanFrame) -> nb::Result<Option<CanFrame>, Never> {
        let Some(header) = frame.header() else {
            // Not a standard identifier: cannot happen for a CanFrame; dropped, not sent.
            return Ok(None);
        };
        // With every buffer pending, fdcan takes a buffer of lower priority than this frame
        // back out for it; that frame returns to the queue.
        let mut data = [0u8; 8];
        data.copy_from_slice(&frame.data);
        match self
            .0
            .transmit_preserve(header, &data, &mut |_, header, words| {
                CanFrame::from_buffer(header, words)
            }) {
            Ok(Some(back)) => Ok(back),
            Ok(None) => Ok(None),
            Err(nb::Error::WouldBlock) => Err(nb::Error::WouldBlock),
            Err(nb::Error::Other(never)) => match never {},
        }
    }

    fn receive(&mut self) -> nb::Result<CanFrame, Never> {
        Err(nb::Error::WouldBlock)
    }
}

/// Runs `f` on the transmit side (nothing before `main` put it in place).
fn with_tx<R>(f: impl FnOnce(&mut TxSide) -> R) -> Option<R> {
    critical_section::with(|cs| TX.borrow_ref_mut(cs).as_mut().map(f))
}

/// Queues `frame` (and fills the free buffers from the queue).
pub fn send(frame: &CanFrame) -> nb::Result<(), Never> {
    with_tx(|s| s.queue.send(&mut Buffers(&mut s.tx), frame.clone()))
        .unwrap_or(Err(nb::Error::WouldBlock))
}

/// Pumps the queue, then drops the frames too late to matter; returns how many.
pub fn expire() -> usize {
    with_tx(|s| {
        let _ = s.queue.pump(&mut Buffers(&mut s.tx));
        s.queue.expire()
    })
    .unwrap_or(0)
}

/// Drops every queued frame.
pub fn discard() {
    with_tx(|s| s.queue.discard());
}

/// The queue's counts.
pub fn stats() -> Option<TxStats> {
    with_tx(|s| s.queue.stats())
}

/// The transmission-complete interrupt: its flag cleared, the buffers refilled from the queue.
pub fn refill() {
    with_tx(|s| {
        s.tx.clear_transmission_completed_flag();
        let _ = s.queue.pump(&mut Buffers(&mut s.tx));
    });
}

/// Lets every TX buffer raise transmission complete (TXBTIE), which fdcan does not set.
pub fn enable_tx_buffer_interrupts() {
    #[allow(unsafe_code, reason = "one register fdcan does not expose")]
    // SAFETY: TXBTIE is not a protected register (writable in any mode); nothing else writes
    // it, and this runs in main before the FDCAN interrupts are unmasked. The three bits are
    // the three TX buffers of stm32h7xx-hal's message RAM layout.
    unsafe {
        (*FDCAN1::ptr()).txbtie.write(|w| w.bits(0b111));
    }
}
