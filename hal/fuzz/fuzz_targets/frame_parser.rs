//! The frame parser on arbitrary frames: it never panics, a frame it accepts re-encodes to the
//! same bytes, and no frame is longer on the wire than the worst-case bound.
//!
//! Input: two bytes of identifier (little-endian, masked to 11 bits), then up to 8 data bytes.
#![no_main]

use footfall_hal::protocol::schedule::{frame_bits, worst_case_frame_bits};
use footfall_hal::protocol::{Message, RawFrame};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|input: &[u8]| {
    let Some((id, data)) = input.split_first_chunk::<2>() else {
        return;
    };
    let id = u16::from_le_bytes(*id) & 0x7FF;
    let data = &data[..data.len().min(RawFrame::MAX_LEN)];
    let Some(frame) = RawFrame::from_parts(id, data) else {
        return;
    };
    if let Ok(message) = Message::parse(&frame) {
        assert_eq!(message.emit(), frame, "{message:?}");
    }
    assert!(frame_bits(&frame) <= worst_case_frame_bits(frame.len()));
});
