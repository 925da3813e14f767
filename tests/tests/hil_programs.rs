//! The two programs a user starts, as processes on one vcan bus: `footfall-sim can-node
//! --lockstep` and `footfall-controller` with the policy `footfall-sim learn` wrote (the board's
//! default, `policy-1.fflp` of the default run) and nothing else on its command line: the
//! `learning` profile it was learned with, the bus's sensing.
//!
//! The binaries are the ones built beside this test (`target/<profile>/`): `.ci/vm/hil.sh`
//! builds them with the vcan features. References: the same policy walks 50 steps in process
//! (tests/tests/learning.rs) and over the in-memory bus (runner_memory.rs); the monitor saw
//! every COMMAND the controller's report counts.

mod runner_rig;

use std::process::{Command, Stdio};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use runner_rig::vcan::{Monitor, Vcan, program, wait_for_controller};
use runner_rig::*;

#[test]
fn the_two_programs_walk_the_policy_learn_wrote_50_steps_on_vcan() {
    let vcan = Vcan::new("ffprocs");
    let dir = temp_dir("hil-programs");
    let policy = write_board_default_policy(&dir);
    let mut monitor = Monitor::start(vcan.name());
    let mut node = Command::new(program("footfall-sim"))
        .args(["can-node", "--iface", vcan.name(), "--robot", "five-link"])
        .arg("--lockstep")
        .stdout(Stdio::null())
        .spawn()
        .expect("start footfall-sim can-node");
    let mut controller = Command::new(program("footfall-controller"))
        .args(["--iface", vcan.name(), "--policy"])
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
        // A file, not a pipe: a pipe nobody reads could stall the controller.
        .stderr(std::fs::File::create(dir.join("controller.stderr")).unwrap())
        .spawn()
        .expect("start footfall-controller");
    let controller_status = wait_for_controller(&mut controller, &mut node, "hil programs");
    let stderr = std::fs::read_to_string(dir.join("controller.stderr")).unwrap_or_default();
    // Ctrl-C for the node, as a user stops it, once it has been handed every frame.
    monitor.sync();
    kill(Pid::from_raw(node.id() as i32), Signal::SIGTERM).expect("SIGTERM to can-node");
    let node_status = node.wait().expect("can-node exits");
    let log = monitor.finish();
    assert!(
        controller_status.success(),
        "footfall-controller: {controller_status}\n{stderr}"
    );
    assert!(node_status.success(), "can-node: {node_status}");

    let text = std::fs::read_to_string(dir.join("report.json")).expect("report.json");
    let report: serde_json::Value = serde_json::from_str(&text).expect("report.json parses");
    let trial = &report["trials"][0];
    println!(
        "hil programs: {} after {} steps, {} frames on the bus",
        trial["outcome"],
        trial["steps"],
        log.len()
    );
    assert_eq!(trial["outcome"], "Success", "{trial}");
    assert_eq!(trial["steps"], 50, "{trial}");
    assert_eq!(report["feedback_timeouts"], 0);
    let sent = report["torque_commands"].as_u64().unwrap()
        + report["torque_off_commands"].as_u64().unwrap();
    let on_bus = log.iter().filter(|f| command_of(f).is_some()).count() as u64;
    assert_eq!(
        on_bus, sent,
        "every COMMAND the controller counted is on the bus"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
