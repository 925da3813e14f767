//! Every truncation and every single-byte change of the board's policy blob is refused by the
//! loader a running controller uses, and leaves that controller's policy as it was.
//!
//! The blob is `firmware/boards/nucleo-f446re/policy/default.fflp` (19,633 bytes, the `learning`
//! profile), loaded as the runner loads a blob from the bus: `Placement::load` into the policy
//! the controller is running. After every refused load the policy is compared with the one it
//! held before, field for field.
//!
//! Truncations (19,633 loads) run with the tests. The single-byte changes (255 per byte:
//! 5,006,415 loads of ~20 KB, each checked by its CRC first) take minutes, so that test is
//! ignored in `cargo test` and run by `.ci/run fuzz`:
//! `cargo test -p footfall-tests --test blob_exhaustive -- --ignored` (3 minutes).
#![cfg(target_os = "linux")]

use footfall_controller::runner::Placement;
use footfall_firmware::controller::Controller;
use footfall_firmware::profile::Profile;

fn blob() -> Vec<u8> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../firmware/boards/nucleo-f446re/policy/default.fflp"
    );
    std::fs::read(path).unwrap()
}

/// A controller running the blob's policy, and its fingerprint.
fn running(blob: &[u8]) -> (Controller<Placement>, u32) {
    let profile = Profile::learning();
    let fingerprint = profile.fingerprint();
    let mut placement = Placement::policy_only(&profile.learner).unwrap();
    placement.load(blob, fingerprint).unwrap();
    (Controller::new(profile.controller, placement), fingerprint)
}

#[test]
fn every_truncation_of_the_policy_blob_is_refused_and_changes_nothing() {
    let blob = blob();
    let (mut controller, fingerprint) = running(&blob);
    let before = controller.placement().policy().fields().to_vec();
    for len in 0..blob.len() {
        let refused = controller.placement_mut().load(&blob[..len], fingerprint);
        assert!(refused.is_err(), "a blob cut to {len} bytes loaded");
        assert!(
            controller.placement().policy().fields() == before.as_slice(),
            "cut to {len}"
        );
    }
    // The whole blob still loads: the test would pass for a loader that refused everything.
    controller.placement_mut().load(&blob, fingerprint).unwrap();
    assert!(controller.placement().policy().fields() == before.as_slice());
}

#[test]
#[ignore = "5 million loads: minutes; run by .ci/run fuzz in release"]
fn every_single_byte_change_of_the_policy_blob_is_refused_and_changes_nothing() {
    let blob = blob();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let refused: usize = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|t| {
                let blob = &blob;
                scope.spawn(move || {
                    let (mut controller, fingerprint) = running(blob);
                    let before = controller.placement().policy().fields().to_vec();
                    let mut changed = blob.clone();
                    let mut refused = 0;
                    for pos in (t..blob.len()).step_by(threads) {
                        for flip in 1..=255u8 {
                            changed[pos] = blob[pos] ^ flip;
                            let result = controller.placement_mut().load(&changed, fingerprint);
                            assert!(result.is_err(), "byte {pos} ^ {flip:#04x} loaded");
                            assert!(
                                controller.placement().policy().fields() == before.as_slice(),
                                "byte {pos} ^ {flip:#04x} changed the policy"
                            );
                            refused += 1;
                        }
                        changed[pos] = blob[pos];
                    }
                    refused
                })
            })
            .collect();
        workers.into_iter().map(|w| w.join().unwrap()).sum()
    });
    assert_eq!(refused, blob.len() * 255);
    println!(
        "{refused} single-byte changes of {} bytes refused",
        blob.len()
    );
}
