//! The two programs on the drives people own, as processes on vcan:
//! `footfall-sim can-node --bus FILE --lockstep` plays the ODrive axes or MIT actuators (and the
//! boom board) of a robot bus description, `footfall-controller --bus FILE` walks the policy
//! `footfall-sim learn` wrote (the board's default), 50 steps, for each file of
//! `docs/robot-bus/` with its interfaces renamed to this test's vcans; one of them on two buses.
//!
//! The frame log of every bus decodes with the DBC of each frame's protocol (`hal/footfall.dbc`,
//! `hal/odrive-cansimple.dbc`, `hal/mit.dbc`): every frame's identifier is a message of one of
//! them, with that message's length. The reference for the walk: the same policy walks 50 steps
//! on these descriptions in process (`tests/drives_walk.rs`).

mod runner_rig;

use std::path::Path;
use std::process::{Command, Stdio};

use can_dbc::{Dbc, MessageId as DbcId};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use runner_rig::vcan::{Monitor, Vcan, program, wait_for_controller};
use runner_rig::*;

fn dbcs() -> Vec<(&'static str, Dbc)> {
    let hal = Path::new(env!("CARGO_MANIFEST_DIR")).join("../hal");
    ["footfall.dbc", "odrive-cansimple.dbc", "mit.dbc"]
        .into_iter()
        .map(|name| {
            let text = std::fs::read_to_string(hal.join(name)).expect(name);
            let dbc = Dbc::try_from(text.as_str()).unwrap_or_else(|e| panic!("{name}: {e:?}"));
            (name, dbc)
        })
        .collect()
}

// The DBC (by name) whose message has this frame's identifier, with the frame's length.
fn decoding_dbc<'a>(dbcs: &'a [(&'static str, Dbc)], id: u16, len: usize) -> Option<&'a str> {
    dbcs.iter().find_map(|(name, dbc)| {
        dbc.messages
            .iter()
            .find(|m| m.id == DbcId::Standard(id))
            // mit.dbc's replies are the 8-byte form; a drive that sends no status sends the
            // first 6, whose signals decode alone.
            .filter(|m| m.size == len as u64 || (*name == "mit.dbc" && m.size == 8 && len == 6))
            .map(|_| *name)
    })
}

fn walk(file: &str, vcans: &[&str]) {
    let vcans: Vec<Vcan> = vcans.iter().map(|name| Vcan::new(name)).collect();
    let dir = temp_dir(&format!("hil-drives-{file}"));
    let policy = write_board_default_policy(&dir);
    // The description with its interfaces (can0, can1) renamed to this test's vcans.
    let source = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../docs/robot-bus")
        .join(file);
    let mut text = std::fs::read_to_string(&source).expect("the description");
    for (i, v) in vcans.iter().enumerate() {
        text = text.replace(&format!("\"can{i}\""), &format!("\"{}\"", v.name()));
    }
    let bus = dir.join(file);
    std::fs::write(&bus, text).unwrap();
    let mut monitors: Vec<Monitor> = vcans.iter().map(|v| Monitor::start(v.name())).collect();
    let mut node = Command::new(program("footfall-sim"))
        .args(["can-node", "--lockstep", "--bus"])
        .arg(&bus)
        .stdout(Stdio::null())
        .spawn()
        .expect("start footfall-sim can-node");
    let mut controller = Command::new(program("footfall-controller"))
        .arg("--bus")
        .arg(&bus)
        .arg("--policy")
        .arg(&policy)
        .args([
            "--lockstep",
            "--feedback-timeout-ms",
            "2000",
            "--trials",
            "1",
            "--out",
        ])
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("controller.stderr")).unwrap())
        .spawn()
        .expect("start footfall-controller");
    let controller_status = wait_for_controller(&mut controller, &mut node, file);
    let stderr = std::fs::read_to_string(dir.join("controller.stderr")).unwrap_or_default();
    for m in &mut monitors {
        m.sync();
    }
    kill(Pid::from_raw(node.id() as i32), Signal::SIGTERM).expect("SIGTERM to can-node");
    let node_status = node.wait().expect("can-node exits");
    assert!(
        controller_status.success(),
        "{file}: footfall-controller: {controller_status}\n{stderr}"
    );
    assert!(node_status.success(), "{file}: can-node: {node_status}");

    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    let trial = &report["trials"][0];
    assert_eq!(trial["outcome"], "Success", "{file}: {trial}");
    assert_eq!(trial["steps"], 50, "{file}: {trial}");
    assert_eq!(report["feedback_timeouts"], 0, "{file}");

    let dbcs = dbcs();
    for (i, m) in monitors.into_iter().enumerate() {
        let log = m.finish();
        let mut per_dbc = std::collections::BTreeMap::<&str, usize>::new();
        for frame in &log {
            let dbc = decoding_dbc(&dbcs, frame.raw_id(), frame.len())
                .unwrap_or_else(|| panic!("{file}, bus {i}: {frame:?} is a message of no DBC"));
            *per_dbc.entry(dbc).or_default() += 1;
        }
        println!("{file}, bus {i}: {} frames: {per_dbc:?}", log.len());
        let drives = if file.starts_with("mit") {
            "mit.dbc"
        } else {
            "odrive-cansimple.dbc"
        };
        // 50 steps at ~0.4 s, two frames per drive per ms: tens of thousands.
        assert!(
            per_dbc.get(drives).copied().unwrap_or(0) > 10_000,
            "{file}, bus {i}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_programs_walk_50_steps_on_odrive_axes_over_vcan() {
    walk("odrive.toml", &["ffodrive0"]);
}

#[test]
fn the_programs_walk_50_steps_on_mit_actuators_over_vcan() {
    walk("mit.toml", &["ffmit0"]);
}

#[test]
fn the_programs_walk_50_steps_on_odrive_axes_over_two_vcans_one_per_leg() {
    walk("odrive-two-buses.toml", &["ffleg0", "ffleg1"]);
}
