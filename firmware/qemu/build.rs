//! Puts the machine's memory map where the linker finds it (memory.x for mps2-an386,
//! memory-an500.x with the `an500` feature), and rebuilds when it or the fixtures change.
use std::path::PathBuf;

fn main() {
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let memory = if std::env::var_os("CARGO_FEATURE_AN500").is_some() {
        "memory-an500.x"
    } else {
        "memory.x"
    };
    std::fs::copy(memory, out.join("memory.x")).expect("the memory map is in the crate");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=memory-an500.x");
    println!("cargo:rerun-if-changed=fixtures/sensor_log.ffsl");
    println!("cargo:rerun-if-changed=../boards/nucleo-f446re/policy/default.fflp");
}
