//! The robot bus description on arbitrary text: it never panics, a description it accepts
//! validates again, and every joint's unit map inverts (a joint state through the motor's
//! units and back is the same, to f32 rounding), and arbitrary frames fed to the controller's
//! side of its drives never panic.
#![no_main]

use footfall_hal::drives::client::Drives;
use footfall_hal::drives::file::RobotBusDescription;
use footfall_hal::types::{Instant, JointState};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|input: &[u8]| {
    let Ok(text) = std::str::from_utf8(input) else {
        return;
    };
    let Ok(d) = RobotBusDescription::from_toml_str(text) else {
        return;
    };
    d.robot.validate().expect("an accepted description is valid");
    assert_eq!(d.buses.len(), usize::from(d.robot.buses));
    for (_, j) in d.robot.present() {
        let s = JointState {
            angle_rad: 0.5,
            velocity_rad_s: -2.0,
        };
        let (p, v) = j.motor_state(s);
        let back = j.joint_state(p, v);
        let tol = 1e-3 * (1.0 + j.zero_offset_rad.abs());
        assert!((back.angle_rad - s.angle_rad).abs() <= tol, "{j:?}: {back:?}");
        assert!((back.velocity_rad_s - s.velocity_rad_s).abs() <= 1e-3, "{j:?}: {back:?}");
    }
    // The text's bytes as frames to the drives: never a panic.
    let mut drives = Drives::new(d.robot);
    for chunk in input.chunks(10) {
        if let Some((id, data)) = chunk.split_first_chunk::<2>() {
            let raw = u16::from_le_bytes(*id);
            // The top bit names the bus.
            let (bus, id) = ((raw >> 15) as u8, raw & 0x7FF);
            let _ = drives.receive(bus, id, &data[..data.len().min(8)], Instant::from_ticks(1));
        }
    }
});
