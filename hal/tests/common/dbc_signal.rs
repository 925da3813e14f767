//! A DBC signal's raw value read from a frame's data, in either byte order, from the DBC rules.
//!
//! A bit's position is `byte · 8 + bit`, bit 0 the least significant of its byte.
//! - Intel (`@1`): the start bit is the signal's least significant bit; the signal runs up
//!   through the positions from there.
//! - Motorola (`@0`): the start bit is the signal's most significant bit; the signal runs down
//!   through its byte (bit 7 to bit 0) and on from bit 7 of the next byte.
//!
//! Physical = raw · factor + offset, for integer signals; a `SIG_VALTYPE_` float signal's raw
//! value is the bits of the float.

use can_dbc::{ByteOrder, Signal, ValueType};

/// The positions a signal covers, its least significant bit first.
pub fn bit_positions(s: &Signal) -> Vec<u64> {
    match s.byte_order {
        ByteOrder::LittleEndian => (s.start_bit..s.start_bit + s.size).collect(),
        ByteOrder::BigEndian => {
            let mut at = s.start_bit;
            let mut msb_first = Vec::new();
            for _ in 0..s.size {
                msb_first.push(at);
                // Bit 0 of a byte is followed by bit 7 of the next one.
                at = if at.is_multiple_of(8) {
                    at + 15
                } else {
                    at - 1
                };
            }
            msb_first.reverse();
            msb_first
        }
    }
}

/// A signal's raw value, unsigned (panics if the signal reaches past `data`).
pub fn raw(s: &Signal, data: &[u8]) -> u64 {
    bit_positions(s)
        .iter()
        .enumerate()
        .fold(0, |acc, (i, &at)| {
            let bit = (data[(at / 8) as usize] >> (at % 8)) & 1;
            acc | (u64::from(bit) << i)
        })
}

/// An integer signal's physical value: its raw value, sign-extended if signed, scaled.
pub fn physical(s: &Signal, data: &[u8]) -> f64 {
    let r = raw(s, data);
    let value = match s.value_type {
        ValueType::Unsigned => r as f64,
        ValueType::Signed => {
            let unused = 64 - s.size;
            (((r << unused) as i64) >> unused) as f64
        }
    };
    value * s.factor + s.offset
}
