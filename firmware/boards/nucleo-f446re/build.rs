//! Embeds the policy: the file named by `FOOTFALL_POLICY` (an FFLP blob, e.g. `footfall-sim
//! learn`'s output), else `policy/default.fflp`. Only the framing is checked here; the board
//! checks CRC, version and fingerprint at boot and refuses to walk with a bad blob.
//!
//! And the robot's bus: the file named by `FOOTFALL_ROBOT_BUS` (a `robot-bus.toml`, checked here
//! as the Linux runner checks it), else Footfall's own robot. Bus 0 of the file is CAN1, bus 1
//! CAN2; the interface names are the Linux runner's and are not used. A description with ODrive
//! or MIT drives sets `cfg(footfall_drives)` (the bus client keeps their state), one with two
//! buses `cfg(footfall_two_buses)` (CAN2 and its interrupts).
use std::path::PathBuf;

use footfall_hal::drives::file::{RobotBusDescription, rust_literal};
use footfall_hal::types::Topology;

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

    println!("cargo::rustc-check-cfg=cfg(footfall_drives)");
    println!("cargo::rustc-check-cfg=cfg(footfall_two_buses)");
    println!("cargo:rerun-if-env-changed=FOOTFALL_ROBOT_BUS");
    let code = match std::env::var_os("FOOTFALL_ROBOT_BUS").map(PathBuf::from) {
        None => "None".to_string(),
        Some(path) => {
            println!("cargo:rerun-if-changed={}", path.display());
            let d = RobotBusDescription::read(&path)
                .unwrap_or_else(|e| panic!("FOOTFALL_ROBOT_BUS {}: {e}", path.display()));
            if d.robot.topology != Topology::HipsAndKnees {
                panic!(
                    "FOOTFALL_ROBOT_BUS {}: the board runs the five-link robot",
                    path.display()
                );
            }
            if d.robot.boom_bus != 0 {
                panic!(
                    "FOOTFALL_ROBOT_BUS {}: the board's boom bus is CAN1: set [boom] bus = 0 and \
                     put the second leg's drives on bus 1 (CAN2)",
                    path.display()
                );
            }
            if !d.robot.all_footfall() {
                println!("cargo:rustc-cfg=footfall_drives");
            }
            if d.robot.buses == 2 {
                println!("cargo:rustc-cfg=footfall_two_buses");
            }
            format!("Some({})", rust_literal(&d.robot))
        }
    };
    std::fs::write(
        out.join("robot_bus.rs"),
        format!(
            "/// The robot's bus as `FOOTFALL_ROBOT_BUS` described it at build time (None: \
             Footfall's own robot).\npub const ROBOT_BUS: Option<::footfall_hal::drives::description::RobotBus> = {code};\n"
        ),
    )
    .expect("OUT_DIR is writable");
}
