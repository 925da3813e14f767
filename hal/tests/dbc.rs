//! `footfall.dbc` against the codec.
//!
//! The DBC file is parsed with the maintained `can-dbc` crate, and every signal is read and
//! written by a small generic DBC signal decoder written here from the DBC rules (Intel byte
//! order: the start bit is the least significant bit, counted from bit 0 of byte 0; physical =
//! raw · factor + offset). Frames the codec emits must decode to the same values through the
//! DBC, and frames built from the DBC must parse to the same values through the codec, so a
//! moved, resized or rescaled signal on either side fails here.

use std::sync::LazyLock;

use can_dbc::{ByteOrder, Dbc, MessageId as DbcId, MultiplexIndicator, Signal, ValueType};
use footfall_hal::protocol::ids::{MessageId, Node};
use footfall_hal::protocol::messages::TORQUE_OFF_RAW;
use footfall_hal::protocol::schedule::{self, Traffic};
use footfall_hal::protocol::segmented::{BlobKind, DataSegment, TransferStatus};
use footfall_hal::protocol::signals::{Angle, HipX, HipZ, Torque, Velocity};
use footfall_hal::protocol::{
    BoomFeedbackRepr, ClearRepr, CommandRepr, DriveFeedbackRepr, ErrorCode, HeartbeatRepr,
    JointCommand, Message, NodeState, RawFrame, SegmentRepr, TransferStatusRepr,
};
use footfall_hal::types::{Joint, Topology};
use proptest::prelude::*;

const DBC_TEXT: &str = include_str!("../footfall.dbc");

/// The parsed file, once for all cases.
fn dbc() -> &'static Dbc {
    static DBC: LazyLock<Dbc> =
        LazyLock::new(|| Dbc::try_from(DBC_TEXT).expect("footfall.dbc parses"));
    &DBC
}

fn dbc_message(dbc: &Dbc, id: MessageId) -> &can_dbc::Message {
    dbc.messages
        .iter()
        .find(|m| m.id == DbcId::Standard(id.raw()))
        .unwrap_or_else(|| panic!("{} (0x{:03X}) missing from the DBC", id.name(), id.raw()))
}

fn signal<'a>(dbc: &'a Dbc, id: MessageId, name: &str) -> &'a Signal {
    dbc.signal_by_name(DbcId::Standard(id.raw()), name)
        .unwrap_or_else(|| panic!("{}.{name} missing from the DBC", id.name()))
}

fn mask(size: u64) -> u64 {
    if size >= 64 {
        u64::MAX
    } else {
        (1 << size) - 1
    }
}

/// The raw value of a little-endian signal, sign-extended if signed.
fn raw_value(s: &Signal, data: &[u8]) -> i128 {
    assert_eq!(s.byte_order, ByteOrder::LittleEndian, "{}", s.name);
    let mut word = [0u8; 8];
    word[..data.len()].copy_from_slice(data);
    let bits = (u64::from_le_bytes(word) >> s.start_bit) & mask(s.size);
    match s.value_type {
        ValueType::Unsigned => i128::from(bits),
        ValueType::Signed => {
            let sign = 1u64 << (s.size - 1);
            i128::from(bits as i64) - if bits & sign != 0 { 1i128 << s.size } else { 0 }
        }
    }
}

/// The physical value of a signal.
fn decode(s: &Signal, data: &[u8]) -> f64 {
    raw_value(s, data) as f64 * s.factor + s.offset
}

/// Writes a signal's raw value into `data`.
fn put_raw(s: &Signal, data: &mut [u8], raw: i128) {
    let mut word = [0u8; 8];
    word[..data.len()].copy_from_slice(data);
    let mut w = u64::from_le_bytes(word);
    let m = mask(s.size) << s.start_bit;
    w = (w & !m) | (((raw as u64) << s.start_bit) & m);
    let n = data.len();
    data.copy_from_slice(&w.to_le_bytes()[..n]);
}

/// Writes a signal's physical value into `data`, rounded to the nearest raw step.
fn encode(s: &Signal, data: &mut [u8], physical: f64) {
    put_raw(s, data, ((physical - s.offset) / s.factor).round() as i128);
}

fn numeric(v: &can_dbc::NumericValue) -> f64 {
    match *v {
        can_dbc::NumericValue::Uint(u) => u as f64,
        can_dbc::NumericValue::Int(i) => i as f64,
        can_dbc::NumericValue::Double(d) => d,
    }
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

#[test]
fn the_dbc_has_exactly_the_codec_messages_with_their_lengths_and_senders() {
    let dbc = dbc();
    assert_eq!(dbc.messages.len(), MessageId::ALL.len());
    for id in MessageId::ALL {
        let m = dbc_message(dbc, id);
        assert_eq!(m.name, id.name());
        assert_eq!(m.size, u64::from(id.len_range().1), "{}", id.name());
        assert_eq!(
            m.transmitter.as_deref(),
            id.sender().map(Node::name),
            "{}",
            id.name()
        );
    }
    let nodes: Vec<&str> = dbc.nodes.iter().map(|n| n.0.as_str()).collect();
    let expected: Vec<&str> = Node::ALL.iter().map(|n| n.name()).collect();
    assert_eq!(nodes, expected);
}

#[test]
fn signals_fit_their_frames_and_do_not_overlap() {
    let dbc = dbc();
    for m in &dbc.messages {
        let group = |s: &Signal| match s.multiplexer_indicator {
            MultiplexIndicator::MultiplexedSignal(k) => Some(k),
            _ => None,
        };
        for s in &m.signals {
            assert!(s.start_bit + s.size <= 8 * m.size, "{}.{}", m.name, s.name);
            assert_eq!(
                s.byte_order,
                ByteOrder::LittleEndian,
                "{}.{}",
                m.name,
                s.name
            );
            for t in &m.signals {
                // Signals of different multiplex groups share bits by design.
                let shared = group(s).is_none() || group(t).is_none() || group(s) == group(t);
                if s.name < t.name && shared {
                    let apart =
                        s.start_bit + s.size <= t.start_bit || t.start_bit + t.size <= s.start_bit;
                    assert!(apart, "{}: {} and {} overlap", m.name, s.name, t.name);
                }
            }
        }
    }
}

#[test]
fn scaled_signals_have_the_codec_step_width_and_range() {
    let dbc = dbc();
    // (message, signal, factor, bits, signed, min, max) from the codec's own constants.
    let mut cases: Vec<(MessageId, String, f64, u64, bool, f64, f64)> = Vec::new();
    for joint in Joint::ALL {
        let name = format!("Torque{joint:?}");
        cases.push((
            MessageId::Command,
            name,
            1.0 / f64::from(Torque::PER_UNIT),
            16,
            true,
            f64::from(Torque::MIN.nm()),
            f64::from(Torque::MAX.nm()),
        ));
        let fb = MessageId::DriveFeedback(joint);
        cases.push((
            fb,
            "Angle".into(),
            1.0 / f64::from(Angle::PER_UNIT),
            16,
            true,
            f64::from(Angle::MIN.rad()),
            f64::from(Angle::MAX.rad()),
        ));
        cases.push((
            fb,
            "Velocity".into(),
            1.0 / f64::from(Velocity::PER_UNIT),
            14,
            true,
            f64::from(Velocity::MIN.rad_s()),
            f64::from(Velocity::MAX.rad_s()),
        ));
    }
    cases.push((
        MessageId::BoomFeedback,
        "HipX".into(),
        1.0 / f64::from(HipX::PER_UNIT),
        32,
        true,
        f64::from(HipX::MIN_RAW) / f64::from(HipX::PER_UNIT),
        f64::from(HipX::MAX_RAW) / f64::from(HipX::PER_UNIT),
    ));
    cases.push((
        MessageId::BoomFeedback,
        "HipZ".into(),
        1.0 / f64::from(HipZ::PER_UNIT),
        16,
        true,
        f64::from(HipZ::MIN.m()),
        f64::from(HipZ::MAX.m()),
    ));
    for (id, name, factor, bits, signed, min, max) in cases {
        let s = signal(dbc, id, &name);
        let what = format!("{}.{name}", id.name());
        // The codec's constants are f32: compare to f32 precision.
        let near = |a: f64, b: f64| (a - b).abs() <= 1e-6 * a.abs().max(b.abs()).max(1.0);
        assert!(
            near(s.factor, factor),
            "{what} factor {} vs {factor}",
            s.factor
        );
        assert!(close(s.offset, 0.0), "{what} offset");
        assert_eq!(s.size, bits, "{what} size");
        assert_eq!(s.value_type == ValueType::Signed, signed, "{what} sign");
        assert!(
            near(numeric(&s.min), min),
            "{what} min {:?} vs {min}",
            s.min
        );
        assert!(
            near(numeric(&s.max), max),
            "{what} max {:?} vs {max}",
            s.max
        );
    }
}

#[test]
fn value_tables_match_the_codec_enumerations() {
    let dbc = dbc();
    let table = |id: MessageId, name: &str| -> Vec<(i64, String)> {
        dbc.value_descriptions_for_signal(DbcId::Standard(id.raw()), name)
            .unwrap_or_else(|| panic!("no VAL_ for {}.{name}", id.name()))
            .iter()
            .map(|v| (v.id, v.description.clone()))
            .collect()
    };
    let codes: Vec<(i64, String)> = ErrorCode::ALL
        .iter()
        .map(|c| (i64::from(c.code()), c.name().to_string()))
        .collect();
    for node in Node::ALL {
        let hb = MessageId::Heartbeat(node);
        assert_eq!(table(hb, "ErrorCode"), codes);
        let states: Vec<i64> = table(hb, "State").iter().map(|v| v.0).collect();
        for (code, name) in table(hb, "State") {
            let state = NodeState::from_code(code as u8).unwrap();
            assert_eq!(format!("{state:?}"), name);
        }
        assert_eq!(
            states.len(),
            (0..=255u8)
                .filter(|&c| NodeState::from_code(c).is_some())
                .count()
        );
    }
    assert_eq!(
        table(MessageId::EmergencyStop, "Reason"),
        codes[1..].to_vec()
    );
    let sources: Vec<(i64, String)> = Node::ALL
        .iter()
        .map(|n| (i64::from(n.id()), n.name().to_owned()))
        .collect();
    assert_eq!(table(MessageId::EmergencyStop, "Source"), sources);
    assert_eq!(table(MessageId::Clear, "Source"), sources);
    for flag in ["ClearEmergencyStop", "ClearFaults"] {
        assert_eq!(
            table(MessageId::Clear, flag),
            [(0, "Keep".to_owned()), (1, "Clear".to_owned())]
        );
    }
    for joint in Joint::ALL {
        assert_eq!(
            table(MessageId::Command, &format!("Torque{joint:?}")),
            [(i64::from(TORQUE_OFF_RAW), "Off".to_owned())]
        );
    }
    for (code, name) in table(MessageId::BlobStatus, "Status") {
        let status = TransferStatus::from_code(code as u8).unwrap();
        let codec_name = match status {
            TransferStatus::Failed(e) => format!("{e:?}"),
            other => format!("{other:?}"),
        };
        assert_eq!(codec_name, name);
    }
    for (code, name) in table(MessageId::BlobSegment, "BlobKind") {
        assert_eq!(
            format!("{:?}", BlobKind::from_code(code as u8).unwrap()),
            name
        );
    }
}

#[test]
fn cycle_times_match_the_schedule() {
    let dbc = dbc();
    for m in schedule::schedule(Topology::HipsAndKnees) {
        let attr = dbc.message_attribute(DbcId::Standard(m.id.raw()), "GenMsgCycleTime");
        let periodic = m.traffic == Traffic::Control || matches!(m.id, MessageId::Heartbeat(_));
        match (periodic, attr) {
            (true, Some(can_dbc::AttributeValue::Uint(ms))) => {
                assert_eq!(*ms * 1_000, u64::from(m.period_us), "{}", m.id.name());
            }
            (false, None) => {}
            other => panic!("{}: {other:?}", m.id.name()),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Values through both: codec emit → DBC decode, and DBC encode → codec parse.

fn torque_command() -> impl Strategy<Value = JointCommand> {
    prop_oneof![
        Just(JointCommand::Off),
        (-32_767i16..=32_767).prop_map(|r| JointCommand::Torque(Torque::from_raw(r).unwrap())),
    ]
}

fn drive_feedback() -> impl Strategy<Value = DriveFeedbackRepr> {
    (
        -31_416i16..=31_416,
        -8_192i16..=8_191,
        any::<bool>(),
        any::<bool>(),
    )
        .prop_map(|(a, v, foot_switch, fault)| DriveFeedbackRepr {
            angle: Angle::from_raw(a).unwrap(),
            velocity: Velocity::from_raw(v).unwrap(),
            foot_switch,
            fault,
        })
}

fn joint() -> impl Strategy<Value = Joint> {
    prop::sample::select(Joint::ALL.to_vec())
}

fn node() -> impl Strategy<Value = Node> {
    prop::sample::select(Node::ALL.to_vec())
}

fn error_code() -> impl Strategy<Value = ErrorCode> {
    prop::sample::select(ErrorCode::ALL.to_vec())
}

fn state() -> impl Strategy<Value = NodeState> {
    prop::sample::select(vec![
        NodeState::Boot,
        NodeState::Ready,
        NodeState::Operational,
        NodeState::Fault,
        NodeState::EmergencyStop,
    ])
}

proptest! {
    #[test]
    fn commands_agree(slots in prop::array::uniform4(torque_command())) {
        let dbc = dbc();
        let repr = CommandRepr { joints: slots };
        let frame = Message::Command(repr).emit();
        let mut built = [0u8; 8];
        for joint in Joint::ALL {
            let s = signal(dbc, MessageId::Command, &format!("Torque{joint:?}"));
            match repr.joint(joint) {
                JointCommand::Off => {
                    prop_assert_eq!(raw_value(s, frame.data()), i128::from(TORQUE_OFF_RAW));
                    put_raw(s, &mut built, i128::from(TORQUE_OFF_RAW));
                }
                JointCommand::Torque(t) => {
                    prop_assert!(close(decode(s, frame.data()), f64::from(t.raw()) / 1_000.0));
                    encode(s, &mut built, f64::from(t.raw()) / 1_000.0);
                }
            }
        }
        let parsed = Message::parse(&RawFrame::from_parts(0x010, &built).unwrap());
        prop_assert_eq!(parsed, Ok(Message::Command(repr)));
    }

    #[test]
    fn drive_feedback_agrees(joint in joint(), feedback in drive_feedback()) {
        let dbc = dbc();
        let id = MessageId::DriveFeedback(joint);
        let frame = Message::DriveFeedback { joint, feedback }.emit();
        prop_assert_eq!(frame.raw_id(), id.raw());
        let s = |n| signal(dbc, id, n);
        let d = frame.data();
        prop_assert!(close(decode(s("Angle"), d), f64::from(feedback.angle.raw()) * 1e-4));
        prop_assert!(close(decode(s("Velocity"), d), f64::from(feedback.velocity.raw()) * 1e-2));
        prop_assert_eq!(raw_value(s("FootSwitch"), d) == 1, feedback.foot_switch);
        prop_assert_eq!(raw_value(s("DriveFault"), d) == 1, feedback.fault);
        let mut built = [0u8; 4];
        encode(s("Angle"), &mut built, f64::from(feedback.angle.raw()) * 1e-4);
        encode(s("Velocity"), &mut built, f64::from(feedback.velocity.raw()) * 1e-2);
        put_raw(s("FootSwitch"), &mut built, i128::from(feedback.foot_switch));
        put_raw(s("DriveFault"), &mut built, i128::from(feedback.fault));
        let parsed = Message::parse(&RawFrame::from_parts(id.raw(), &built).unwrap());
        prop_assert_eq!(parsed, Ok(Message::DriveFeedback { joint, feedback }));
    }

    #[test]
    fn boom_feedback_agrees(x in any::<i32>(), z in any::<i16>()) {
        let dbc = dbc();
        let repr = BoomFeedbackRepr { x: HipX::from_raw(x).unwrap(), z: HipZ::from_raw(z).unwrap(), foot_switches: None };
        let frame = Message::BoomFeedback(repr).emit();
        let s = |n| signal(dbc, MessageId::BoomFeedback, n);
        prop_assert_eq!(raw_value(s("HipX"), frame.data()), i128::from(x));
        prop_assert!(close(decode(s("HipZ"), frame.data()), f64::from(z) * 1e-4));
        let mut built = [0u8; 6];
        encode(s("HipX"), &mut built, f64::from(x) * 1e-5);
        encode(s("HipZ"), &mut built, f64::from(z) * 1e-4);
        let parsed = Message::parse(&RawFrame::from_parts(0x028, &built).unwrap());
        prop_assert_eq!(parsed, Ok(Message::BoomFeedback(repr)));
    }

    #[test]
    fn heartbeats_and_emergency_stops_agree(
        node in node(), state in state(), code in error_code(), sequence in any::<u8>(),
        rx_lost in any::<u8>(), source in node(), reason in error_code()
    ) {
        let dbc = dbc();
        let id = MessageId::Heartbeat(node);
        let heartbeat = HeartbeatRepr { state, code, sequence, rx_lost };
        let frame = Message::Heartbeat { node, heartbeat }.emit();
        let s = |n| signal(dbc, id, n);
        prop_assert_eq!(raw_value(s("State"), frame.data()), i128::from(state.code()));
        prop_assert_eq!(raw_value(s("ErrorCode"), frame.data()), i128::from(code.code()));
        prop_assert_eq!(raw_value(s("Sequence"), frame.data()), i128::from(sequence));
        prop_assert_eq!(raw_value(s("RxLost"), frame.data()), i128::from(rx_lost));

        prop_assume!(reason != ErrorCode::None);
        let mut built = [0u8; 2];
        put_raw(signal(dbc, MessageId::EmergencyStop, "Source"), &mut built, i128::from(source.id()));
        put_raw(signal(dbc, MessageId::EmergencyStop, "Reason"), &mut built, i128::from(reason.code()));
        let parsed = Message::parse(&RawFrame::from_parts(0x000, &built).unwrap());
        let Ok(Message::EmergencyStop(stop)) = parsed else {
            return Err(TestCaseError::fail(format!("{parsed:?}")));
        };
        prop_assert_eq!((stop.source, stop.reason), (Some(source), reason));
    }

    #[test]
    fn clears_agree(source in node(), emergency_stop in any::<bool>(), faults in any::<bool>()) {
        prop_assume!(emergency_stop || faults);
        let dbc = dbc();
        let id = MessageId::Clear;
        let s = |n| signal(dbc, id, n);
        let repr = ClearRepr { source, emergency_stop, faults };
        let frame = Message::Clear(repr).emit();
        prop_assert_eq!(frame.raw_id(), id.raw());
        prop_assert_eq!(raw_value(s("Source"), frame.data()), i128::from(source.id()));
        prop_assert_eq!(raw_value(s("ClearEmergencyStop"), frame.data()), i128::from(emergency_stop));
        prop_assert_eq!(raw_value(s("ClearFaults"), frame.data()), i128::from(faults));
        let mut built = [0u8; 2];
        put_raw(s("Source"), &mut built, i128::from(source.id()));
        put_raw(s("ClearEmergencyStop"), &mut built, i128::from(emergency_stop));
        put_raw(s("ClearFaults"), &mut built, i128::from(faults));
        let parsed = Message::parse(&RawFrame::from_parts(id.raw(), &built).unwrap());
        prop_assert_eq!(parsed, Ok(Message::Clear(repr)));
    }

    #[test]
    fn segments_agree_through_the_multiplexor(
        kind in prop::sample::select(vec![BlobKind::LearnedState, BlobKind::Parameters]),
        len in 1u32..=0xFF_FFFF, crc in any::<u32>(),
        sequence in 0u8..64, payload in prop::collection::vec(any::<u8>(), 1..=7)
    ) {
        let dbc = dbc();
        let id = MessageId::BlobSegment;
        let s = |n| signal(dbc, id, n);
        let start = SegmentRepr::Start { kind, len, crc }.to_frame();
        prop_assert_eq!(raw_value(s("SegmentType"), start.data()), 0);
        prop_assert_eq!(raw_value(s("BlobKind"), start.data()), i128::from(kind.code()));
        prop_assert_eq!(raw_value(s("TotalLength"), start.data()), i128::from(len));
        prop_assert_eq!(raw_value(s("Crc32c"), start.data()), i128::from(crc));
        let data = SegmentRepr::Data(DataSegment::new(sequence, &payload).unwrap()).to_frame();
        prop_assert_eq!(raw_value(s("SegmentType"), data.data()), 1);
        prop_assert_eq!(raw_value(s("Sequence"), data.data()), i128::from(sequence));
        let mut expected_payload = [0u8; 8];
        expected_payload[..payload.len()].copy_from_slice(&payload);
        prop_assert_eq!(
            raw_value(s("Payload"), data.data()),
            i128::from(u64::from_le_bytes(expected_payload))
        );
        let abort = SegmentRepr::Abort.to_frame();
        prop_assert_eq!(raw_value(s("SegmentType"), abort.data()), 2);
        prop_assert_eq!(abort.len(), 1);
    }

    #[test]
    fn blob_status_agrees(code in 0u8..=8, kind in 0u8..=2, received in 0u32..=0xFF_FFFF) {
        let dbc = dbc();
        let id = MessageId::BlobStatus;
        let s = |n| signal(dbc, id, n);
        let mut built = [0u8; 5];
        put_raw(s("Status"), &mut built, i128::from(code));
        put_raw(s("BlobKind"), &mut built, i128::from(kind));
        put_raw(s("Received"), &mut built, i128::from(received));
        let parsed = Message::parse(&RawFrame::from_parts(id.raw(), &built).unwrap());
        let expected = TransferStatusRepr {
            status: TransferStatus::from_code(code).unwrap(),
            kind: BlobKind::from_code(kind),
            received,
        };
        prop_assert_eq!(parsed, Ok(Message::BlobStatus(expected)));
    }
}
