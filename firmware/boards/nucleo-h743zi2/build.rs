//! The robot's bus: the file named by `FOOTFALL_ROBOT_BUS` (a `robot-bus.toml`, checked here
//! as the Linux runner checks it), else Footfall's own robot. The board drives one bus, FDCAN1:
//! a description with two buses is refused. A description with ODrive or MIT drives sets
//! `cfg(footfall_drives)` (the bus client keeps their state).
use std::path::PathBuf;

use footfall_hal::drives::file::{RobotBusDescription, rust_literal};
use footfall_hal::types::Topology;

fn main() {
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::copy("memory.x", out.join("memory.x")).expect("memory.x is in the crate");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");

    println!("cargo::rustc-check-cfg=cfg(footfall_drives)");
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
            if d.robot.buses != 1 {
                panic!(
                    "FOOTFALL_ROBOT_BUS {}: this board drives one bus (FDCAN1); put every drive \
                     and the boom on bus 0",
                    path.display()
                );
            }
            if !d.robot.all_footfall() {
                println!("cargo:rustc-cfg=footfall_drives");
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
