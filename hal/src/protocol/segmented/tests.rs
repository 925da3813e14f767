//! Tests of segmented transfers.

use super::super::Message;
use super::*;
use proptest::prelude::*;

fn blob(len: usize) -> [u8; 64] {
    let mut b = [0u8; 64];
    for (i, x) in b.iter_mut().enumerate().take(len) {
        *x = (i as u8).wrapping_mul(37).wrapping_add(11);
    }
    b
}

fn segments(frames: impl Iterator<Item = RawFrame>) -> impl Iterator<Item = SegmentRepr> {
    frames.map(|f| match Message::parse(&f) {
        Ok(Message::BlobSegment(s)) => s,
        other => panic!("not a segment: {other:?}"),
    })
}

#[test]
fn crc32c_matches_the_check_value() {
    // The catalogue's check value of CRC-32/ISCSI over "123456789".
    assert_eq!(BLOB_CRC.checksum(b"123456789"), 0xE306_9283);
}

#[test]
fn start_fixture() {
    // LearnedState (1), 19 000 B = 0x004A38, CRC 0xDEADBEEF.
    let bytes = [0x01, 0x38, 0x4A, 0x00, 0xEF, 0xBE, 0xAD, 0xDE];
    let repr = SegmentRepr::Start {
        kind: BlobKind::LearnedState,
        len: 19_000,
        crc: 0xDEAD_BEEF,
    };
    let frame = RawFrame::from_parts(0x780, &bytes).unwrap();
    assert_eq!(Message::parse(&frame), Ok(Message::BlobSegment(repr)));
    assert_eq!(repr.to_frame(), frame);
}

#[test]
fn data_and_abort_fixtures() {
    let frame = RawFrame::from_parts(0x780, &[0x45, 0xAA, 0xBB]).unwrap();
    let repr = SegmentRepr::Data(DataSegment::new(5, &[0xAA, 0xBB]).unwrap());
    assert_eq!(Message::parse(&frame), Ok(Message::BlobSegment(repr)));
    assert_eq!(repr.to_frame(), frame);
    let abort = RawFrame::from_parts(0x780, &[0x80]).unwrap();
    assert_eq!(
        Message::parse(&abort),
        Ok(Message::BlobSegment(SegmentRepr::Abort))
    );
    assert_eq!(Sender::abort_frame(), abort);
}

#[test]
fn malformed_segments_are_refused() {
    let parse = |b: &[u8]| Message::parse(&RawFrame::from_parts(0x780, b).unwrap());
    assert!(parse(&[0xC0]).is_err(), "type 3 does not exist");
    assert!(parse(&[0x01, 0, 0, 0, 0, 0, 0, 0]).is_err(), "zero length");
    assert!(parse(&[0x03, 1, 0, 0, 0, 0, 0, 0]).is_err(), "kind 3");
    assert!(parse(&[0x01, 1, 0, 0, 0, 0, 0]).is_err(), "short start");
    assert!(parse(&[0x40]).is_err(), "data without payload");
    assert!(parse(&[0x81]).is_err(), "abort with reserved bits");
    assert!(parse(&[0x80, 0]).is_err(), "long abort");
    assert!(parse(&[]).is_err(), "empty");
}

#[test]
fn status_fixture() {
    // CrcMismatch (3), LearnedState, 19 000 B received.
    let bytes = [3, 1, 0x38, 0x4A, 0x00];
    let repr = TransferStatusRepr {
        status: TransferStatus::Failed(TransferError::CrcMismatch),
        kind: Some(BlobKind::LearnedState),
        received: 19_000,
    };
    let frame = RawFrame::from_parts(0x781, &bytes).unwrap();
    assert_eq!(Message::parse(&frame), Ok(Message::BlobStatus(repr)));
    assert_eq!(Message::BlobStatus(repr).emit(), frame);
    assert!(Message::parse(&RawFrame::from_parts(0x781, &[9, 0, 0, 0, 0]).unwrap()).is_err());
}

#[test]
fn a_blob_goes_through_and_comes_out_equal() {
    let data = blob(50);
    let data = &data[..50];
    let sender = Sender::new(BlobKind::Parameters, data).unwrap();
    assert_eq!(sender.frames_total(), 1 + 8);
    let mut r = Reassembler::new([0u8; 64]);
    let mut last = None;
    for s in segments(sender) {
        last = Some(r.receive(&s));
    }
    assert_eq!(
        last,
        Some(Ok(Progress::Complete {
            kind: BlobKind::Parameters,
            len: 50
        }))
    );
    assert_eq!(r.blob(), Some((BlobKind::Parameters, data)));
    // A new START waits until the blob is taken.
    let mut again = Sender::new(BlobKind::Parameters, data).unwrap();
    let start = segments(core::iter::once(again.next().unwrap()))
        .next()
        .unwrap();
    assert_eq!(r.receive(&start), Err(TransferError::Busy));
    r.release();
    assert!(r.receive(&start).is_ok());
}

#[test]
fn a_lost_segment_ends_the_transfer_with_a_sequence_error() {
    let data = blob(30);
    let mut r = Reassembler::new([0u8; 64]);
    let all: [SegmentRepr; 6] = {
        let mut it = segments(Sender::new(BlobKind::LearnedState, &data[..30]).unwrap());
        core::array::from_fn(|_| it.next().unwrap())
    };
    assert_eq!(all.len(), 1 + 30usize.div_ceil(7));
    r.receive(&all[0]).unwrap();
    r.receive(&all[1]).unwrap();
    // all[2] lost.
    let outcome = r.receive(&all[3]);
    assert_eq!(outcome, Err(TransferError::SequenceError));
    let status = r.status_for(&outcome).unwrap();
    assert_eq!(
        status.status,
        TransferStatus::Failed(TransferError::SequenceError)
    );
    assert_eq!(r.received(), 0);
    assert_eq!(r.receive(&all[4]), Err(TransferError::NotStarted));
}

#[test]
fn a_corrupted_byte_is_caught_by_the_crc() {
    let data = blob(20);
    let mut r = Reassembler::new([0u8; 64]);
    let mut sender = Sender::new(BlobKind::LearnedState, &data[..20]).unwrap();
    let mut outcome = Ok(Progress::Ignored);
    let mut i = 0;
    while let Some(mut seg) = sender.next_segment() {
        if let (1, SegmentRepr::Data(d)) = (i, seg) {
            let mut bytes = [0u8; 7];
            bytes.copy_from_slice(d.payload());
            bytes[3] ^= 0x10;
            seg = SegmentRepr::Data(DataSegment::new(d.sequence(), &bytes).unwrap());
        }
        outcome = r.receive(&seg);
        i += 1;
    }
    assert_eq!(outcome, Err(TransferError::CrcMismatch));
    assert!(r.blob().is_none());
}

#[test]
fn too_large_a_blob_is_refused_at_start() {
    let data = blob(64);
    let mut r = Reassembler::new([0u8; 16]);
    let start = Sender::new(BlobKind::LearnedState, &data)
        .unwrap()
        .next_segment()
        .unwrap();
    assert_eq!(r.receive(&start), Err(TransferError::TooLarge));
    assert!(Sender::new(BlobKind::LearnedState, &[]).is_none());
}

#[test]
fn sequence_numbers_wrap_at_64() {
    // 70 segments: numbers 0..=63 then 0..=5.
    const LEN: usize = 70 * 7;
    let mut data = [0u8; LEN];
    for (i, b) in data.iter_mut().enumerate() {
        *b = i as u8;
    }
    let mut r = Reassembler::new([0u8; LEN]);
    let mut seqs = [0u8; 70];
    let mut n = 0;
    for s in segments(Sender::new(BlobKind::LearnedState, &data).unwrap()) {
        if let SegmentRepr::Data(d) = s {
            seqs[n] = d.sequence();
            n += 1;
        }
        r.receive(&s).unwrap();
    }
    assert_eq!((seqs[63], seqs[64], seqs[69]), (63, 0, 5));
    assert_eq!(r.blob().unwrap().1, &data[..]);
}

proptest! {
    #[test]
    fn any_blob_round_trips(data in proptest::collection::vec(any::<u8>(), 1..300)) {
        let mut r = Reassembler::new([0u8; 300]);
        for s in segments(Sender::new(BlobKind::LearnedState, &data).unwrap()) {
            r.receive(&s).unwrap();
        }
        prop_assert_eq!(r.blob(), Some((BlobKind::LearnedState, &data[..])));
    }

    #[test]
    fn arbitrary_segments_never_panic_and_keep_invariants(
        frames in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..=8), 0..60)
    ) {
        let mut r = Reassembler::new([0u8; 40]);
        let mut announced = None;
        for bytes in frames {
            let frame = RawFrame::from_parts(0x780, &bytes).unwrap();
            if let Ok(Message::BlobSegment(s)) = Message::parse(&frame) {
                let outcome = r.receive(&s);
                if let (Ok(Progress::Started { .. }), SegmentRepr::Start { crc, .. }) = (outcome, s) {
                    announced = Some(crc);
                }
                if let Ok(Progress::Complete { len, .. }) = outcome {
                    // Whatever the bytes, a completed blob has the announced CRC and length.
                    let (_, b) = r.blob().unwrap();
                    prop_assert_eq!(b.len(), len as usize);
                    prop_assert_eq!(Some(BLOB_CRC.checksum(b)), announced);
                }
                prop_assert_eq!(r.status_for(&outcome).is_some(),
                    !matches!(outcome, Ok(Progress::Receiving { .. } | Progress::Ignored)));
            }
            prop_assert!(r.received() as usize <= r.capacity());
        }
    }
}
