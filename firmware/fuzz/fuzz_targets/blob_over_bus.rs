//! A policy blob over the bus, end to end: the sender's frames, corrupted, dropped or repeated
//! where the input says, through the reassembler into the blob loader, as the runner and the
//! board take a blob from the bus. It never panics; a blob the reassembler reports complete is
//! the sender's exactly (its CRC-32C held); the loader takes it only if it is the original, and
//! the running policy is changed by nothing else.
//!
//! Input: pairs of bytes, each an edit of the frame sequence of a valid policy blob: frame
//! index (mod the frame count), then the edit (drop, repeat, or XOR a data byte).
#![no_main]

use std::sync::OnceLock;

use footfall_firmware::learner::Policy;
use footfall_firmware::params::{self, Target};
use footfall_firmware::profile::Profile;
use footfall_hal::protocol::segmented::{BlobKind, Progress, Reassembler, Sender};
use footfall_hal::protocol::{Message, RawFrame};
use libfuzzer_sys::fuzz_target;

const CAPACITY: usize = 20 * 1024;

// The board's policy (the `learning` profile's, learned by `footfall-sim learn`).
const BLOB: &[u8] = include_bytes!("../../boards/nucleo-f446re/policy/default.fflp");

// That policy, loaded once: what a successful load must give.
fn reference() -> &'static Policy {
    static POLICY: OnceLock<Box<Policy>> = OnceLock::new();
    POLICY.get_or_init(|| {
        let profile = Profile::learning();
        let mut policy = Box::new(Policy::new(profile.learner.state_grid).unwrap());
        params::decode(BLOB, profile.fingerprint(), Target::Policy(&mut policy)).unwrap();
        policy
    })
}

fuzz_target!(|input: &[u8]| {
    let blob = BLOB;
    let profile = Profile::learning();
    let frames: Vec<RawFrame> = Sender::new(BlobKind::LearnedState, blob).unwrap().collect();
    let mut sequence: Vec<Option<RawFrame>> = frames.iter().copied().map(Some).collect();
    for edit in input.chunks_exact(2) {
        let at = usize::from(edit[0]) * 257 % sequence.len();
        match edit[1] {
            0 => sequence[at] = None,
            1 => {
                let repeat = sequence[at];
                sequence.insert(at, repeat);
            }
            x => {
                if let Some(frame) = &mut sequence[at] {
                    let mut data = [0u8; 8];
                    let n = frame.data().len();
                    data[..n].copy_from_slice(frame.data());
                    if n > 0 {
                        data[usize::from(x) % n] ^= x;
                    }
                    *frame = RawFrame::from_parts(frame.id().as_raw(), &data[..n]).unwrap();
                }
            }
        }
    }
    let mut reassembler = Reassembler::new(vec![0u8; CAPACITY].into_boxed_slice());
    let mut policy = Box::new(Policy::new(profile.learner.state_grid).unwrap());
    let before = policy.fields().to_vec();
    let mut loaded = false;
    for frame in sequence.into_iter().flatten() {
        let Ok(Message::BlobSegment(segment)) = Message::parse(&frame) else {
            continue;
        };
        if let Ok(Progress::Complete { .. }) = reassembler.receive(&segment) {
            let (kind, got) = reassembler.blob().expect("complete means a blob");
            assert_eq!(kind, BlobKind::LearnedState);
            assert_eq!(got, blob, "a complete blob is the sender's");
            params::decode(got, profile.fingerprint(), Target::Policy(&mut policy)).unwrap();
            loaded = true;
            reassembler.release();
        }
    }
    // The policy is the blob's if it came whole, else untouched.
    if loaded {
        assert!(policy.fields() == reference().fields());
    } else {
        assert!(policy.fields() == before.as_slice());
    }
});
