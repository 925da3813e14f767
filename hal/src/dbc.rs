//! Frames decoded through DBC files (the `dbc` feature): what `footfall-controller monitor`
//! shows of a live bus, and what the tests check the codecs against.
//!
//! The files are parsed by the maintained `can-dbc` crate; a signal's value is read here from
//! the DBC rules. A bit's position is `byte · 8 + bit`, bit 0 the least significant of its byte.
//! - Intel (`@1`): the start bit is the signal's least significant bit; the signal runs up
//!   through the positions from there.
//! - Motorola (`@0`): the start bit is the signal's most significant bit; the signal runs down
//!   through its byte (bit 7 to bit 0) and on from bit 7 of the next byte.
//!
//! Physical = raw · factor + offset, for integer signals; a `SIG_VALTYPE_` float signal's raw
//! value is the bits of the float. A multiplexed signal is read only when the multiplexer
//! holds its value. Nothing here panics on a frame's bytes: a signal past the frame's data is
//! reported, not read.

use std::collections::BTreeMap;
use std::format;
use std::string::{String, ToString};
use std::vec::Vec;

pub use can_dbc;
use can_dbc::{
    ByteOrder, Dbc, MessageId, MultiplexIndicator, Signal, SignalExtendedValueType, ValueType,
};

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
                    at.saturating_sub(1)
                };
            }
            msb_first.reverse();
            msb_first
        }
    }
}

/// A signal's raw value, unsigned; `None` if the signal reaches past `data`.
pub fn raw(s: &Signal, data: &[u8]) -> Option<u64> {
    bit_positions(s)
        .iter()
        .enumerate()
        .try_fold(0, |acc, (i, &at)| {
            let byte = *data.get(usize::try_from(at / 8).ok()?)?;
            let bit = (byte >> (at % 8)) & 1;
            Some(acc | (u64::from(bit) << i))
        })
}

/// An integer signal's physical value: its raw value, sign-extended if signed, scaled; `None`
/// if the signal reaches past `data`.
pub fn physical(s: &Signal, data: &[u8]) -> Option<f64> {
    let r = raw(s, data)?;
    let value = match s.value_type {
        ValueType::Unsigned => r as f64,
        ValueType::Signed => {
            let unused = 64u64.saturating_sub(s.size) as u32;
            (((r << unused) as i64) >> unused) as f64
        }
    };
    Some(value * s.factor + s.offset)
}

/// One signal of a decoded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalValue<'d> {
    /// The signal's name.
    pub name: &'d str,
    /// Its physical value (`None`: the frame is too short for it).
    pub value: Option<f64>,
    /// Its unit, as the DBC writes it.
    pub unit: &'d str,
    /// The name the DBC's value table gives the value, if any.
    pub label: Option<&'d str>,
}

/// A frame decoded.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded<'d> {
    /// The message's name.
    pub name: &'d str,
    /// The node that sends it.
    pub transmitter: &'d str,
    /// The length the DBC gives it, bytes.
    pub dbc_len: u64,
    /// Its signals, in the DBC's order (multiplexed ones only when selected).
    pub signals: Vec<SignalValue<'d>>,
}

#[derive(Debug, Clone)]
struct Entry {
    name: String,
    transmitter: String,
    len: u64,
    signals: Vec<(Signal, bool, BTreeMap<i64, String>)>,
}

/// Messages by standard identifier, from one or more DBC files (and messages of one file put
/// on other identifiers: a drive's messages for each of its node ids).
#[derive(Debug, Clone, Default)]
pub struct Decoder {
    messages: BTreeMap<u16, Entry>,
}

/// A DBC file that does not parse.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseError(pub String);

impl core::fmt::Display for ParseError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "the DBC does not parse: {}", self.0)
    }
}

impl std::error::Error for ParseError {}

/// Parses a DBC file's text.
pub fn parse(text: &str) -> Result<Dbc, ParseError> {
    Dbc::try_from(text).map_err(|e| ParseError(format!("{e:?}")))
}

/// A message's standard identifier, if it has one.
pub fn standard_id(id: MessageId) -> Option<u16> {
    match id {
        MessageId::Standard(id) => Some(id),
        MessageId::Extended(_) => None,
    }
}

impl Decoder {
    /// No messages.
    pub fn new() -> Decoder {
        Decoder::default()
    }

    /// Every standard-identifier message of `dbc`, on its own identifier (replacing any there).
    pub fn add_all(&mut self, dbc: &Dbc) -> usize {
        let mut added = 0;
        for m in &dbc.messages {
            if let Some(id) = standard_id(m.id) {
                self.add_as(dbc, m, id, m.name.clone(), |_| {});
                added += 1;
            }
        }
        added
    }

    /// `message` of `dbc` on identifier `id` under `name`, its signals first passed through
    /// `adjust` (a drive model's scale, say).
    pub fn add_as(
        &mut self,
        dbc: &Dbc,
        message: &can_dbc::Message,
        id: u16,
        name: String,
        mut adjust: impl FnMut(&mut Signal),
    ) {
        let signals = message
            .signals
            .iter()
            .map(|s| {
                let float = matches!(
                    dbc.extended_value_type_for_signal(message.id, &s.name),
                    Some(SignalExtendedValueType::IEEEfloat32Bit)
                );
                let labels = dbc
                    .value_descriptions_for_signal(message.id, &s.name)
                    .map(|v| {
                        v.iter()
                            .map(|d| (d.id, d.description.clone()))
                            .collect::<BTreeMap<_, _>>()
                    })
                    .unwrap_or_default();
                let mut s = s.clone();
                adjust(&mut s);
                (s, float, labels)
            })
            .collect();
        self.messages.insert(
            id,
            Entry {
                name,
                transmitter: message.transmitter.clone().unwrap_or_default(),
                len: message.size,
                signals,
            },
        );
    }

    /// Whether a message is known on `id`.
    pub fn knows(&self, id: u16) -> bool {
        self.messages.contains_key(&id)
    }

    /// The messages known, by identifier: (id, name, transmitter).
    pub fn messages(&self) -> impl Iterator<Item = (u16, &str, &str)> {
        self.messages
            .iter()
            .map(|(&id, e)| (id, e.name.as_str(), e.transmitter.as_str()))
    }

    /// The frame on `id` with `data`, decoded; `None` for an identifier no DBC has.
    pub fn decode(&self, id: u16, data: &[u8]) -> Option<Decoded<'_>> {
        let entry = self.messages.get(&id)?;
        let selector = entry
            .signals
            .iter()
            .find(|(s, ..)| matches!(s.multiplexer_indicator, MultiplexIndicator::Multiplexor))
            .and_then(|(s, ..)| raw(s, data));
        let signals = entry
            .signals
            .iter()
            .filter(|(s, ..)| match s.multiplexer_indicator {
                MultiplexIndicator::MultiplexedSignal(n) => selector == Some(n),
                _ => true,
            })
            .map(|(s, float, labels)| {
                let value = if *float {
                    raw(s, data).map(|r| f64::from(f32::from_bits(r as u32)))
                } else {
                    physical(s, data)
                };
                let label = value
                    .filter(|v| v.fract() == 0.0)
                    .and_then(|v| labels.get(&(v as i64)))
                    .map(String::as_str);
                SignalValue {
                    name: &s.name,
                    value,
                    unit: &s.unit,
                    label,
                }
            })
            .collect();
        Some(Decoded {
            name: &entry.name,
            transmitter: &entry.transmitter,
            dbc_len: entry.len,
            signals,
        })
    }
}

impl Decoded<'_> {
    /// `Name sig=value unit sig=value …`, in one line.
    pub fn line(&self) -> String {
        let mut out = self.name.to_string();
        for s in &self.signals {
            out.push(' ');
            out.push_str(s.name);
            out.push('=');
            match (s.value, s.label) {
                (_, Some(label)) => out.push_str(label),
                (Some(v), None) => {
                    let text = if v.fract() == 0.0 && v.abs() < 1e15 {
                        format!("{v:.0}")
                    } else {
                        format!("{v:.4}")
                    };
                    out.push_str(&text);
                    if !s.unit.is_empty() {
                        out.push_str(s.unit);
                    }
                }
                (None, None) => out.push('?'),
            }
        }
        out
    }
}
