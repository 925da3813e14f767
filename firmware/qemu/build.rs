//! Puts memory.x where the linker finds it, and rebuilds when it or the fixtures change.
use std::path::PathBuf;

fn main() {
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::copy("memory.x", out.join("memory.x")).expect("memory.x is in the crate");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=fixtures/sensor_log.ffsl");
    println!("cargo:rerun-if-changed=../boards/nucleo-f446re/policy/default.fflp");
}
