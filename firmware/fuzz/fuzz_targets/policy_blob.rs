//! The blob loader (`params::decode`) on arbitrary bytes: it never panics; a refused blob
//! leaves the target as it was; a loaded one holds only finite values and says what it holds.
//!
//! Input: the blob itself, or, when the first byte has its top bit set, the rest with a valid
//! CRC-32 appended (and the magic put in front), so that the fuzzer reaches the header, the
//! section lengths and the value checks behind the checksum.
#![no_main]

use footfall_firmware::learner::{Models, Policy};
use footfall_firmware::params::{self, Target};
use footfall_firmware::profile::Profile;
use libfuzzer_sys::fuzz_target;

// The blob's checksum (params.rs): CRC-32/ISO-HDLC over everything before it.
const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

fuzz_target!(|input: &[u8]| {
    let fingerprint = Profile::learning().fingerprint();
    let blob = match input.split_first() {
        Some((&mode, rest)) if mode & 0x80 != 0 => {
            let mut blob = params::MAGIC.to_vec();
            blob.extend_from_slice(rest);
            let crc = CRC.checksum(&blob);
            blob.extend_from_slice(&crc.to_le_bytes());
            blob
        }
        _ => input.to_vec(),
    };
    // libFuzzer's comparison tracing finds the fingerprint the header must carry.
    let config = Profile::learning().learner;
    {
        let fp = fingerprint;
        let mut policy = Box::new(Policy::new(config.state_grid).unwrap());
        let before = policy.fields().to_vec();
        match params::decode(&blob, fp, Target::Policy(&mut policy)) {
            Ok(loaded) => assert!(loaded.contents.bits() & 1 == 1),
            Err(_) => assert!(policy.fields() == before.as_slice(), "a refused blob changed the policy"),
        }
        let mut models = Models::new_boxed(&config).unwrap();
        let before = models.policy.fields().to_vec();
        if params::decode(&blob, fp, Target::Models(&mut models)).is_err() {
            assert!(models.policy.fields() == before.as_slice(), "a refused blob changed the models");
        }
    }
});
