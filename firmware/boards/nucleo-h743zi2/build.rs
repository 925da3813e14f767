//! The robot's bus: the file named by `FOOTFALL_ROBOT_BUS` (a `robot-bus.toml`, checked here
//! as the Linux runner checks it), else Footfall's own robot. The board drives one bus, FDCAN1:
//! a description with two buses is refused. A description with ODrive or MIT drives sets
//! `cfg(footfall_drives)` (the bus client keeps their state).
use std::fmt::Write as _;
use std::path::PathBuf;

use footfall_hal::drives::description::{Drive, FootSwitches, JointDrive, RobotBus};
use footfall_hal::drives::file::RobotBusDescription;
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
            format!("Some({})", robot_literal(&d.robot))
        }
    };
    std::fs::write(
        out.join("robot_bus.rs"),
        format!(
            "/// The robot's bus as `FOOTFALL_ROBOT_BUS` described it at build time (None: \
             Footfall's own robot).\npub const ROBOT_BUS: Option<RobotBus> = {code};\n"
        ),
    )
    .expect("OUT_DIR is writable");
}

// `r` as a Rust expression; every f32 by its bits, so the board has the very values.
fn robot_literal(r: &RobotBus) -> String {
    let f = |x: f32| format!("f32::from_bits({:#010x})", x.to_bits());
    let mut s = String::new();
    let topology = match r.topology {
        Topology::HipsAndKnees => "HipsAndKnees",
        Topology::HipsOnly => "HipsOnly",
    };
    let switches = match r.foot_switches {
        FootSwitches::Drives => "Drives",
        FootSwitches::Boom => "Boom",
    };
    let _ = write!(
        s,
        "RobotBus {{ topology: Topology::{topology}, buses: {}, boom_bus: {}, \
         foot_switches: FootSwitches::{switches}, joints: [",
        r.buses, r.boom_bus
    );
    for j in &r.joints {
        let JointDrive {
            drive,
            bus,
            sign,
            zero_offset_rad,
            gear_ratio,
            torque_constant_nm_per_a,
            torque_limit_nm,
            velocity_limit_rad_s,
            servo_in_drive,
        } = *j;
        let drive = match drive {
            Drive::Footfall => "Drive::Footfall".to_string(),
            Drive::ODrive { node_id } => format!("Drive::ODrive {{ node_id: {node_id} }}"),
            Drive::Mit {
                drive_id,
                reply_id,
                ranges,
            } => format!(
                "Drive::Mit {{ drive_id: {drive_id}, reply_id: {reply_id}, ranges: MitRanges {{ \
                 position_rad: {}, velocity_rad_s: {}, torque_nm: {}, kp_max_nm_per_rad: {}, \
                 kd_max_nm_s_per_rad: {} }} }}",
                f(ranges.position_rad),
                f(ranges.velocity_rad_s),
                f(ranges.torque_nm),
                f(ranges.kp_max_nm_per_rad),
                f(ranges.kd_max_nm_s_per_rad)
            ),
        };
        let kt = match torque_constant_nm_per_a {
            None => "None".to_string(),
            Some(kt) => format!("Some({})", f(kt)),
        };
        let _ = write!(
            s,
            "JointDrive {{ drive: {drive}, bus: {bus}, sign: {}, zero_offset_rad: {}, \
             gear_ratio: {}, torque_constant_nm_per_a: {kt}, torque_limit_nm: {}, \
             velocity_limit_rad_s: {}, servo_in_drive: {servo_in_drive} }}, ",
            f(sign),
            f(zero_offset_rad),
            f(gear_ratio),
            f(torque_limit_nm),
            f(velocity_limit_rad_s)
        );
    }
    s.push_str("] }");
    s
}
