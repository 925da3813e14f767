//! The segmented-transfer reassembler on arbitrary frame sequences: it never panics, never holds
//! more than its storage, and a blob it reports complete has the length and CRC-32C its START
//! announced.
//!
//! Input: a sequence of frames, each a length byte (taken modulo 9) and that many data bytes;
//! every frame goes to `BLOB_SEGMENT`. A first byte with its top bit set turns the rest of the
//! input into the payload of a well-formed transfer whose frames are then corrupted at the
//! positions the input's tail chooses, so that the fuzzer also reaches the deep states.
#![no_main]

use footfall_hal::protocol::segmented::{BLOB_CRC, BlobKind, Progress, Reassembler, Sender};
use footfall_hal::protocol::{Message, RawFrame, SegmentRepr, ids};
use libfuzzer_sys::fuzz_target;

const CAPACITY: usize = 256;

struct Check {
    reassembler: Reassembler<[u8; CAPACITY]>,
    announced: Option<(u32, u32)>,
}

impl Check {
    fn feed(&mut self, data: &[u8]) {
        let Some(frame) = RawFrame::from_parts(ids::BLOB_SEGMENT, data) else {
            return;
        };
        let Ok(Message::BlobSegment(segment)) = Message::parse(&frame) else {
            return;
        };
        let outcome = self.reassembler.receive(&segment);
        match (outcome, segment) {
            (Ok(Progress::Started { .. }), SegmentRepr::Start { len, crc, .. }) => {
                self.announced = Some((len, crc));
            }
            (Ok(Progress::Complete { len, .. }), _) => {
                let (_, blob) = self.reassembler.blob().expect("complete means a blob");
                assert_eq!(Some((len, BLOB_CRC.checksum(blob))), self.announced);
                assert_eq!(blob.len(), len as usize);
                self.reassembler.release();
            }
            _ => {}
        }
        let _ = self.reassembler.status_for(&outcome);
        assert!(self.reassembler.received() as usize <= self.reassembler.capacity());
    }
}

fuzz_target!(|input: &[u8]| {
    let mut check = Check {
        reassembler: Reassembler::new([0u8; CAPACITY]),
        announced: None,
    };
    match input.split_first() {
        Some((&mode, rest)) if mode & 0x80 != 0 => {
            // A real transfer of the first half, corrupted where the second half says.
            let (payload, flips) = rest.split_at(rest.len() / 2);
            let Some(sender) = Sender::new(BlobKind::LearnedState, payload) else {
                return;
            };
            for (i, frame) in sender.enumerate() {
                let mut bytes = [0u8; 8];
                let len = frame.len();
                bytes[..len].copy_from_slice(frame.data());
                for pair in flips.chunks_exact(2) {
                    if usize::from(pair[0]) % 64 == i % 64 && len > 0 {
                        bytes[usize::from(pair[1]) % len] ^= pair[1] | 1;
                    }
                }
                check.feed(&bytes[..len]);
            }
        }
        _ => {
            let mut rest = input;
            while let Some((&len, tail)) = rest.split_first() {
                let n = (usize::from(len) % 9).min(tail.len());
                check.feed(&tail[..n]);
                rest = &tail[n..];
            }
        }
    }
});
