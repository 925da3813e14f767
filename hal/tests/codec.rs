//! The codec on arbitrary input: every valid message survives emit → parse unchanged, and any
//! bytes either parse to a message whose encoding is those very bytes, or fail with an error —
//! never a panic. (The fuzz targets in `hal/fuzz` push the same properties much further.)

use footfall_hal::protocol::ids::{MessageId, Node};
use footfall_hal::protocol::segmented::{BlobKind, DataSegment, TransferStatus};
use footfall_hal::protocol::signals::{Angle, HipX, HipZ, Torque, Velocity};
use footfall_hal::protocol::{
    BoomFeedbackRepr, ClearRepr, CommandRepr, DriveFeedbackRepr, EmergencyStopRepr, Error,
    ErrorCode, FaultCode, HeartbeatRepr, JointCommand, Message, NodeState, RawFrame, SegmentRepr,
    TransferStatusRepr,
};
use footfall_hal::types::Joint;
use proptest::prelude::*;

fn joint() -> impl Strategy<Value = Joint> {
    prop::sample::select(Joint::ALL.to_vec())
}

fn node() -> impl Strategy<Value = Node> {
    prop::sample::select(Node::ALL.to_vec())
}

fn code() -> impl Strategy<Value = ErrorCode> {
    prop::sample::select(ErrorCode::ALL.to_vec())
}

fn kind() -> impl Strategy<Value = BlobKind> {
    prop::sample::select(vec![BlobKind::LearnedState, BlobKind::Parameters])
}

fn message() -> impl Strategy<Value = Message> {
    let command = prop::array::uniform4(prop_oneof![
        Just(JointCommand::Off),
        (-32_767i16..=32_767).prop_map(|r| JointCommand::Torque(Torque::from_raw(r).unwrap())),
    ])
    .prop_map(|joints| Message::Command(CommandRepr { joints }));
    let feedback = (
        joint(),
        -31_416i16..=31_416,
        -8_192i16..=8_191,
        any::<bool>(),
        any::<bool>(),
    )
        .prop_map(|(joint, a, v, foot_switch, fault)| Message::DriveFeedback {
            joint,
            feedback: DriveFeedbackRepr {
                angle: Angle::from_raw(a).unwrap(),
                velocity: Velocity::from_raw(v).unwrap(),
                foot_switch,
                fault,
            },
        });
    let switches = prop_oneof![Just(None), any::<[bool; 2]>().prop_map(Some)];
    let boom = (any::<i32>(), any::<i16>(), switches).prop_map(|(x, z, foot_switches)| {
        Message::BoomFeedback(BoomFeedbackRepr {
            x: HipX::from_raw(x).unwrap(),
            z: HipZ::from_raw(z).unwrap(),
            foot_switches,
        })
    });
    let heartbeat = (node(), 0u8..=4, code(), any::<u8>(), any::<u8>()).prop_map(
        |(node, s, code, sequence, rx_lost)| Message::Heartbeat {
            node,
            heartbeat: HeartbeatRepr {
                state: NodeState::from_code(s).unwrap(),
                code,
                sequence,
                rx_lost,
            },
        },
    );
    let stop = (
        node(),
        code().prop_filter("an e-stop has a reason", |c| *c != ErrorCode::None),
    )
        .prop_map(|(source, reason)| {
            Message::EmergencyStop(EmergencyStopRepr {
                source: Some(source),
                reason,
            })
        });
    let clear = (node(), any::<bool>(), any::<bool>())
        .prop_filter("a clear clears something", |(_, e, f)| *e || *f)
        .prop_map(|(source, emergency_stop, faults)| {
            Message::Clear(ClearRepr {
                source,
                emergency_stop,
                faults,
            })
        });
    let segment =
        prop_oneof![
            (kind(), 1u32..=0xFF_FFFF, any::<u32>())
                .prop_map(|(kind, len, crc)| SegmentRepr::Start { kind, len, crc }),
            (0u8..64, prop::collection::vec(any::<u8>(), 1..=7))
                .prop_map(|(s, p)| SegmentRepr::Data(DataSegment::new(s, &p).unwrap())),
            Just(SegmentRepr::Abort),
        ]
        .prop_map(Message::BlobSegment);
    let status =
        (0u8..=8, prop::option::of(kind()), 0u32..=0xFF_FFFF).prop_map(|(s, kind, received)| {
            Message::BlobStatus(TransferStatusRepr {
                status: TransferStatus::from_code(s).unwrap(),
                kind,
                received,
            })
        });
    prop_oneof![
        command, feedback, boom, heartbeat, stop, clear, segment, status
    ]
}

/// Identifiers: mostly the protocol's, sometimes any.
fn raw_id() -> impl Strategy<Value = u16> {
    prop_oneof![
        3 => prop::sample::select(MessageId::ALL.iter().map(|m| m.raw()).collect::<Vec<_>>()),
        1 => 0u16..0x800,
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2_000))]

    #[test]
    fn every_valid_message_round_trips(m in message()) {
        let frame = m.emit();
        prop_assert_eq!(frame.raw_id(), m.id().raw());
        prop_assert_eq!(frame.len(), m.buffer_len());
        let (min, max) = m.id().len_range();
        prop_assert!((min as usize..=max as usize).contains(&frame.len()));
        prop_assert_eq!(Message::parse(&frame), Ok(m));
    }

    #[test]
    fn arbitrary_bytes_parse_to_their_own_encoding_or_fail(
        id in raw_id(), data in prop::collection::vec(any::<u8>(), 0..=8)
    ) {
        let frame = RawFrame::from_parts(id, &data).unwrap();
        match Message::parse(&frame) {
            // The encoding is canonical: every bit of every message is a field.
            Ok(m) => prop_assert_eq!(m.emit(), frame),
            Err(Error::UnknownId(u)) => prop_assert!(MessageId::from_raw(u).is_none()),
            Err(Error::Length { min, max, actual, .. }) => {
                prop_assert!((actual as usize) < min as usize || actual > max);
                prop_assert_eq!(actual as usize, data.len());
            }
            Err(e) => prop_assert!(matches!(e, Error::OutOfRange { .. }), "{e}"),
        }
    }
}

#[test]
fn the_gate_faults_are_the_wire_codes_1_to_7() {
    // Every byte: a gate fault round-trips through its number, is the error code of the same
    // number and description, and the error codes 1-7 are exactly the gate faults.
    for byte in 0..=255u8 {
        let fault = FaultCode::from_code(byte);
        assert_eq!(fault.map(FaultCode::code), fault.map(|_| byte));
        assert_eq!(ErrorCode::from_code(byte).and_then(ErrorCode::fault), fault);
        assert_eq!(fault.is_some(), (1..=7).contains(&byte), "code {byte}");
        if let Some(fault) = fault {
            let wire = ErrorCode::from(fault);
            assert_eq!(wire.code(), byte);
            assert_eq!(wire.description(), fault.description());
            assert!(FaultCode::ALL.contains(&fault));
        }
    }
    assert_eq!(FaultCode::ALL.len(), 7);
    assert_eq!(ErrorCode::None.fault(), None);
    assert_eq!(ErrorCode::OverCurrent.fault(), None);
}
