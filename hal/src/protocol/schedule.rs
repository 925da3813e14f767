//! The bus schedule of one robot, and its worst-case load.
//!
//! # Frame length
//!
//! A classic data frame with an 11-bit identifier and `n` data bytes has 34 + 8n bits that bit
//! stuffing applies to (start of frame, identifier, RTR, IDE, r0, DLC, data, CRC) and 13 that it
//! does not (CRC delimiter, ACK slot and delimiter, 7 bits end of frame, 3 bits intermission).
//! After five equal bits the transmitter inserts a complementary one, and a stuff bit can begin
//! the next run, so at worst every fourth bit after the first is a stuff bit:
//!
//! ```text
//! C(n) = 34 + 8n + 13 + ⌊(34 + 8n − 1) / 4⌋  bits        (55 for n = 0, 135 for n = 8)
//! ```
//!
//! This is eq. (2) of R. I. Davis, A. Burns, R. J. Bril, J. J. Lukkien, "Controller Area Network
//! (CAN) schedulability analysis: Refuted, revisited and revised", Real-Time Systems 35(3),
//! 2007, with g = 34 for 11-bit identifiers. [`worst_case_frame_bits`] computes it;
//! [`frame_bits`] counts the stuff bits of an actual frame (with its CRC-15), which the tests
//! hold under the bound.
//!
//! # Load
//!
//! The load is the fraction of the bit rate the schedule needs when every frame has its
//! worst-case length: U = Σᵢ C(nᵢ) / (Tᵢ · 1 Mbit/s), Tᵢ the period of a periodic message and
//! the minimum inter-arrival time of a sporadic one. For the 5-link robot:
//!
//! ```text
//! COMMAND              8 B  135 bit  1 kHz          135 000 bit/s
//! DRIVE_FEEDBACK ×4    4 B   95 bit  1 kHz          380 000
//! BOOM_FEEDBACK        6 B  115 bit  500 Hz          57 500
//! HEARTBEAT ×7         4 B   95 bit  10 Hz            6 650
//! EMERGENCY_STOP       2 B   75 bit  ≤ 10 Hz            750
//!                                              ───────────  58.0 % without a transfer
//! BLOB_SEGMENT         8 B  135 bit  ≤ 100 Hz        13 500
//! BLOB_STATUS          5 B  105 bit  ≤ 10 Hz          1 050
//!                                              ───────────  59.4 % ≤ 60 %
//! ```
//!
//! The 3-link robot needs 38.8 % (40.3 % with a transfer). [`cycle_response_bits`] checks the
//! other half of the schedule: every feedback frame of a cycle is on the wire within 0.84 ms of
//! the COMMAND being queued, even behind a segment already in transmission and an e-stop, so
//! the controller's next tick has all of them.

use super::RawFrame;
use super::ids::{MessageId, Node};
use crate::types::{Joint, Topology};

/// The bit rate, bit/s.
pub const BIT_RATE_BPS: u32 = 1_000_000;
/// The control cycle: one `COMMAND` and one `DRIVE_FEEDBACK` per drive per period, µs (1 kHz,
/// the controller's tick).
pub const CYCLE_PERIOD_US: u32 = 1_000;
/// The boom board answers every second `COMMAND`, µs. 500 Hz: one lost frame leaves the hip
/// reading 4 ms old, inside the safety gate's 5 ms stale timeout.
pub const BOOM_PERIOD_US: u32 = 2 * CYCLE_PERIOD_US;
/// Every node's heartbeat period, µs (10 Hz).
pub const HEARTBEAT_PERIOD_US: u32 = 100_000;
/// An active emergency stop is repeated with this period, µs.
pub const EMERGENCY_STOP_REPEAT_US: u32 = 100_000;
/// The worst-case load the schedule must stay under (docs/architecture.md, "The bus"): the rest
/// is margin for error frames, retransmissions and clock drift between nodes.
pub const LOAD_BUDGET: f32 = 0.60;

/// Bits of a classic frame with an 11-bit identifier that bit stuffing applies to, without data.
const STUFFED_OVERHEAD_BITS: u32 = 34;
/// Bits after the CRC that are never stuffed: CRC delimiter, ACK slot, ACK delimiter, end of
/// frame (7) and intermission (3).
const UNSTUFFED_TAIL_BITS: u32 = 13;

/// The longest a classic data frame with an 11-bit identifier and `data_len` bytes (clamped to
/// 8) can be on the wire, intermission included, bits (Davis et al. 2007, eq. (2)).
pub const fn worst_case_frame_bits(data_len: usize) -> u32 {
    let n = if data_len > 8 { 8 } else { data_len as u32 };
    let stuffed = STUFFED_OVERHEAD_BITS + 8 * n;
    stuffed + UNSTUFFED_TAIL_BITS + (stuffed - 1) / 4
}

/// The shortest a classic data frame with an 11-bit identifier and `data_len` bytes (clamped to
/// 8) can be on the wire, intermission included: no stuff bit at all, bits.
pub const fn nominal_frame_bits(data_len: usize) -> u32 {
    let n = if data_len > 8 { 8 } else { data_len as u32 };
    STUFFED_OVERHEAD_BITS + 8 * n + UNSTUFFED_TAIL_BITS
}

/// The CAN CRC-15 (polynomial 0x4599) of a bit sequence.
fn crc15(bits: &[bool]) -> u16 {
    let mut crc: u16 = 0;
    for &bit in bits {
        let feedback = bit ^ (crc & 0x4000 != 0);
        crc = (crc << 1) & 0x7FFF;
        if feedback {
            crc ^= 0x4599;
        }
    }
    crc
}

/// Stuff bits a transmitter inserts into `bits`.
fn stuff_bits(bits: &[bool]) -> u32 {
    let mut stuffed = 0;
    let mut last = None;
    let mut run = 0;
    for &bit in bits {
        if last == Some(bit) {
            run += 1;
        } else {
            last = Some(bit);
            run = 1;
        }
        if run == 5 {
            // The complementary stuff bit starts the next run.
            stuffed += 1;
            last = Some(!bit);
            run = 1;
        }
    }
    stuffed
}

/// The exact length of `frame` on the wire, its own stuff bits and intermission included, bits.
pub fn frame_bits(frame: &RawFrame) -> u32 {
    // SOF, 11 id, RTR, IDE, r0, 4 DLC, ≤ 64 data, 15 CRC.
    let mut bits = [false; 34 + 64];
    let mut len = 0;
    let mut push = |value: u32, width: u32| {
        for i in (0..width).rev() {
            bits[len] = value >> i & 1 != 0;
            len += 1;
        }
    };
    push(0, 1);
    push(u32::from(frame.raw_id()), 11);
    push(0, 3);
    push(frame.len() as u32, 4);
    for &byte in frame.data() {
        push(u32::from(byte), 8);
    }
    let crc = crc15(&bits[..len]);
    let total_stuffable = len + 15;
    for i in (0..15).rev() {
        bits[len] = crc >> i & 1 != 0;
        len += 1;
    }
    total_stuffable as u32 + stuff_bits(&bits[..len]) + UNSTUFFED_TAIL_BITS
}

/// How a message is released.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Traffic {
    /// The control cycle: `COMMAND`, feedback.
    Control,
    /// Heartbeats and e-stops.
    Service,
    /// A segmented transfer, when one is running.
    Transfer,
}

/// One message of the schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ScheduledMessage {
    /// The message.
    pub id: MessageId,
    /// Data bytes (the longest the message can be).
    pub data_len: u8,
    /// Period, or minimum time between two frames of a sporadic message, µs.
    pub period_us: u32,
    /// Which traffic it belongs to.
    pub traffic: Traffic,
}

impl ScheduledMessage {
    /// Its worst-case length, bits.
    pub const fn worst_case_bits(&self) -> u32 {
        worst_case_frame_bits(self.data_len as usize)
    }

    /// Its share of the bus, a fraction of [`BIT_RATE_BPS`].
    pub fn load(&self) -> f32 {
        let bits_per_s = self.worst_case_bits() as f64 * 1e6 / self.period_us as f64;
        (bits_per_s / BIT_RATE_BPS as f64) as f32
    }
}

const fn entry(id: MessageId, period_us: u32, traffic: Traffic) -> ScheduledMessage {
    ScheduledMessage {
        id,
        data_len: id.len_range().1,
        period_us,
        traffic,
    }
}

const ALL_MESSAGES: [ScheduledMessage; 16] = {
    use MessageId::*;
    use Traffic::*;
    let hb = HEARTBEAT_PERIOD_US;
    [
        entry(EmergencyStop, EMERGENCY_STOP_REPEAT_US, Service),
        entry(Command, CYCLE_PERIOD_US, Control),
        entry(DriveFeedback(Joint::HipL), CYCLE_PERIOD_US, Control),
        entry(DriveFeedback(Joint::KneeL), CYCLE_PERIOD_US, Control),
        entry(DriveFeedback(Joint::HipR), CYCLE_PERIOD_US, Control),
        entry(DriveFeedback(Joint::KneeR), CYCLE_PERIOD_US, Control),
        // Footfall's own robot: the foot switches are in the drives' feedback, and the boom's
        // frame has 6 bytes (7 with the switches: `drives::load`).
        ScheduledMessage {
            data_len: 6,
            ..entry(BoomFeedback, BOOM_PERIOD_US, Control)
        },
        entry(Heartbeat(Node::Controller), hb, Service),
        entry(Heartbeat(Node::Drive(Joint::HipL)), hb, Service),
        entry(Heartbeat(Node::Drive(Joint::KneeL)), hb, Service),
        entry(Heartbeat(Node::Drive(Joint::HipR)), hb, Service),
        entry(Heartbeat(Node::Drive(Joint::KneeR)), hb, Service),
        entry(Heartbeat(Node::Boom), hb, Service),
        entry(Heartbeat(Node::Tool), hb, Service),
        entry(BlobSegment, super::segmented::SEGMENT_PERIOD_US, Transfer),
        entry(
            BlobStatus,
            super::segmented::STATUS_MIN_INTERVAL_US,
            Transfer,
        ),
    ]
};

/// Whether a message is on the bus of a robot with `topology` (no drives for absent joints).
const fn present(id: MessageId, topology: Topology) -> bool {
    match id {
        MessageId::DriveFeedback(joint) | MessageId::Heartbeat(Node::Drive(joint)) => {
            topology.has(joint)
        }
        _ => true,
    }
}

/// Every message on the bus of a robot with `topology`, with its period.
pub fn schedule(topology: Topology) -> impl Iterator<Item = ScheduledMessage> {
    ALL_MESSAGES
        .into_iter()
        .filter(move |m| present(m.id, topology))
}

/// The worst-case load of `messages`, a fraction of [`BIT_RATE_BPS`].
pub fn load(messages: impl IntoIterator<Item = ScheduledMessage>) -> f32 {
    messages.into_iter().map(|m| m.load()).sum()
}

/// The worst-case load of a robot's bus, by traffic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadReport {
    /// The 1 kHz cycle.
    pub control: f32,
    /// Heartbeats and e-stops.
    pub service: f32,
    /// A segmented transfer at its pace.
    pub transfer: f32,
}

impl LoadReport {
    /// The worst-case load of a robot with `topology`.
    pub fn of(topology: Topology) -> LoadReport {
        let part = |t: Traffic| load(schedule(topology).filter(|m| m.traffic == t));
        LoadReport {
            control: part(Traffic::Control),
            service: part(Traffic::Service),
            transfer: part(Traffic::Transfer),
        }
    }

    /// Control and service traffic: the bus while walking.
    pub fn without_transfer(&self) -> f32 {
        self.control + self.service
    }

    /// Everything, a transfer included.
    pub fn total(&self) -> f32 {
        self.control + self.service + self.transfer
    }
}

/// The worst-case time from the controller queueing `COMMAND` to the end of the cycle's last
/// feedback frame, bits (µs at 1 Mbit/s): one frame of lower priority already being sent (CAN
/// does not preempt), an e-stop, the `COMMAND`, and every feedback frame of the cycle (the
/// boom's included), all at worst-case length. Heartbeats and segments have lower identifiers
/// than feedback only in the blocking term: arbitration puts them after it.
pub fn cycle_response_bits(topology: Topology) -> u32 {
    let blocking = schedule(topology)
        .filter(|m| m.id.raw() > MessageId::BoomFeedback.raw())
        .map(|m| m.worst_case_bits())
        .max()
        .unwrap_or(0);
    let ahead: u32 = schedule(topology)
        .filter(|m| m.id.raw() <= MessageId::BoomFeedback.raw())
        .map(|m| m.worst_case_bits())
        .sum();
    blocking + ahead
}

/// Counts frames seen on a bus, for a measured load (the HIL run logs frames through it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LoadMeter {
    frames: u64,
    bits: u64,
    worst_case_bits: u64,
}

impl LoadMeter {
    /// A meter that has seen nothing.
    pub const fn new() -> Self {
        LoadMeter {
            frames: 0,
            bits: 0,
            worst_case_bits: 0,
        }
    }

    /// Counts one frame.
    pub fn record(&mut self, frame: &RawFrame) {
        self.frames += 1;
        self.bits += u64::from(frame_bits(frame));
        self.worst_case_bits += u64::from(worst_case_frame_bits(frame.len()));
    }

    /// Frames counted.
    pub const fn frames(&self) -> u64 {
        self.frames
    }

    /// The load over `elapsed_us` with each frame's actual length, a fraction of the bit rate.
    pub fn load(&self, elapsed_us: u64) -> f32 {
        Self::fraction(self.bits, elapsed_us)
    }

    /// The load over `elapsed_us` had every frame had its worst-case length.
    pub fn worst_case_load(&self, elapsed_us: u64) -> f32 {
        Self::fraction(self.worst_case_bits, elapsed_us)
    }

    fn fraction(bits: u64, elapsed_us: u64) -> f32 {
        if elapsed_us == 0 {
            return 0.0;
        }
        // bits / (elapsed_us · 1e-6 s · BIT_RATE_BPS)
        (bits as f64 * 1e6 / (elapsed_us as f64 * BIT_RATE_BPS as f64)) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{CommandRepr, Message};
    use proptest::prelude::*;

    #[test]
    fn worst_case_lengths_match_davis_et_al() {
        // Davis et al. (2007), eq. (2) with g = 34: 55 bits for an empty and 135 for an 8-byte
        // frame with an 11-bit identifier, intermission included.
        assert_eq!(worst_case_frame_bits(0), 55);
        assert_eq!(worst_case_frame_bits(8), 135);
        // The brief's form: 44 + 8n + ⌊(34 + 8n − 1)/4⌋ + 3.
        for n in 0..=8u32 {
            assert_eq!(
                worst_case_frame_bits(n as usize),
                44 + 8 * n + (34 + 8 * n - 1) / 4 + 3
            );
        }
    }

    #[test]
    fn crc15_matches_the_catalogue_check_value() {
        // CRC-15/CAN of "123456789" is 0x059E (the reveng catalogue's check value).
        let mut bits = [false; 72];
        for (i, byte) in b"123456789".iter().enumerate() {
            for b in 0..8 {
                bits[8 * i + b] = byte >> (7 - b) & 1 != 0;
            }
        }
        assert_eq!(crc15(&bits), 0x059E);
    }

    #[test]
    fn an_all_zero_empty_frame_has_six_stuff_bits() {
        // Id 0, DLC 0: 19 zero bits, and the CRC of zeros is zero: 34 zeros, a stuff bit after
        // each fifth (the stuff bit, a one, does not join the next zeros): 6.
        let frame = RawFrame::from_parts(0, &[]).unwrap();
        assert_eq!(frame_bits(&frame), 34 + 6 + 13);
    }

    proptest! {
        #[test]
        fn no_frame_exceeds_the_worst_case_bound(
            id in 0u16..0x800, data in proptest::collection::vec(any::<u8>(), 0..=8)
        ) {
            let frame = RawFrame::from_parts(id, &data).unwrap();
            let bits = frame_bits(&frame);
            prop_assert!(bits >= 47 + 8 * data.len() as u32);
            prop_assert_eq!(nominal_frame_bits(data.len()), 47 + 8 * data.len() as u32);
            prop_assert!(bits <= worst_case_frame_bits(data.len()));
        }

        #[test]
        fn crc15_agrees_with_the_crc_crate(data in proptest::collection::vec(any::<u8>(), 0..16)) {
            let mut bits = [false; 128];
            for (i, byte) in data.iter().enumerate() {
                for b in 0..8 {
                    bits[8 * i + b] = byte >> (7 - b) & 1 != 0;
                }
            }
            let reference = crc::Crc::<u16>::new(&crc::CRC_15_CAN).checksum(&data);
            prop_assert_eq!(crc15(&bits[..8 * data.len()]), reference);
        }
    }

    #[test]
    fn the_five_link_schedule_stays_under_sixty_percent() {
        let report = LoadReport::of(Topology::HipsAndKnees);
        // Independent sum over the frames of one 100 ms hyperperiod, from the cycle description.
        let hyperperiod_bits = 100 * worst_case_frame_bits(8)   // COMMAND at 1 kHz
            + 4 * 100 * worst_case_frame_bits(4)                 // four drives at 1 kHz
            + 50 * worst_case_frame_bits(6)                      // boom at 500 Hz
            + 7 * worst_case_frame_bits(4)                       // seven heartbeats at 10 Hz
            + worst_case_frame_bits(2)                           // one e-stop repeat
            + 10 * worst_case_frame_bits(8)                      // segments at 100 Hz
            + worst_case_frame_bits(5); // one status
        let reference = hyperperiod_bits as f32 / 100_000.0;
        assert!(
            (report.total() - reference).abs() < 1e-5,
            "{} vs {reference}",
            report.total()
        );
        assert!(report.total() <= LOAD_BUDGET, "load {}", report.total());
        assert!(report.without_transfer() < report.total());
    }

    #[test]
    fn the_three_link_robot_needs_less() {
        let five = LoadReport::of(Topology::HipsAndKnees).total();
        let three = LoadReport::of(Topology::HipsOnly);
        // Two drives fewer: two feedback frames per cycle and two heartbeats.
        let saved = 2.0 * worst_case_frame_bits(4) as f32 / 1_000.0
            + 2.0 * worst_case_frame_bits(4) as f32 / 100_000.0;
        assert!((five - three.total() - saved).abs() < 1e-5);
        assert_eq!(schedule(Topology::HipsOnly).count(), 16 - 4);
    }

    #[test]
    fn every_feedback_frame_arrives_before_the_next_tick() {
        let bits = cycle_response_bits(Topology::HipsAndKnees);
        // Blocking 135 + e-stop 75 + COMMAND 135 + 4 × 95 + boom 115.
        assert_eq!(bits, 135 + 75 + 135 + 4 * 95 + 115);
        let us = bits as u64 * 1_000_000 / BIT_RATE_BPS as u64;
        assert!(us < CYCLE_PERIOD_US as u64);
    }

    #[test]
    fn the_meter_counts_a_measured_cycle() {
        let mut meter = LoadMeter::new();
        let command = Message::Command(CommandRepr::TORQUE_OFF).emit();
        for _ in 0..1_000 {
            meter.record(&command);
        }
        // One second of torque-off COMMANDs: their exact length each second.
        let exact = frame_bits(&command) as f32 / BIT_RATE_BPS as f32 * 1_000.0;
        assert!((meter.load(1_000_000) - exact).abs() < 1e-6);
        assert!((meter.worst_case_load(1_000_000) - 0.135).abs() < 1e-6);
        assert_eq!(meter.frames(), 1_000);
    }
}
