//! Embeds the policy: the file named by `FOOTFALL_POLICY` (an FFLP blob, e.g. `footfall-sim
//! learn`'s output), else `policy/default.fflp`. Only the framing is checked here; the board
//! checks CRC, version and fingerprint at boot and refuses to walk with a bad blob.
use std::path::PathBuf;

// The board's blob storage (src/main.rs, BLOB_CAPACITY): a larger blob could not be replaced
// over the bus by one of its own size either.
const BLOB_CAPACITY: usize = 20 * 1024;

fn main() {
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::copy("memory.x", out.join("memory.x")).expect("memory.x is in the crate");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-env-changed=FOOTFALL_POLICY");

    let policy = std::env::var_os("FOOTFALL_POLICY")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("policy/default.fflp"));
    println!("cargo:rerun-if-changed={}", policy.display());
    let blob = std::fs::read(&policy)
        .unwrap_or_else(|e| panic!("FOOTFALL_POLICY {}: {e}", policy.display()));
    if blob.get(..4) != Some(b"FFLP".as_slice()) {
        panic!("{}: not an FFLP policy blob", policy.display());
    }
    if blob.len() > BLOB_CAPACITY {
        panic!(
            "{}: {} bytes, more than the board's {BLOB_CAPACITY}: save it with the policy only",
            policy.display(),
            blob.len()
        );
    }
    std::fs::write(out.join("policy.fflp"), &blob).expect("OUT_DIR is writable");
}
