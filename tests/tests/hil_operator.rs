//! The operator's tools as a user runs them, processes on one vcan bus beside `footfall-sim
//! can-node --lockstep` and a running `footfall-controller`: `send-policy` replaces the policy
//! from the next trial, `estop` takes torque off at the next tick (docs/protocol.md, the fault
//! table: "the tick that polls it"), and `monitor` decodes every frame of the walk. One test,
//! in that order, so that one bus carries one walk at a time.
//!
//! The binaries are the ones built beside this test (`.ci/vm/hil.sh` builds them). References:
//! the controller's report.json (the trial the policy was loaded at, the θ_act of each trial's
//! sections, the latched e-stop), the frames on the bus as the rig's own monitor saw them.

mod runner_rig;

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use footfall_hal::embedded_can::nb::Can;
use footfall_hal::protocol::RawFrame;
use footfall_hal::protocol::ids::{EMERGENCY_STOP, Role};
use footfall_hal::socketcan::SocketBus;
use runner_rig::vcan::{Monitor, Vcan, program};
use runner_rig::*;

fn interrupt(child: &Child) {
    kill(Pid::from_raw(child.id() as i32), Signal::SIGINT).expect("SIGINT");
}

fn node(iface: &str) -> Child {
    Command::new(program("footfall-sim"))
        .args([
            "can-node",
            "--iface",
            iface,
            "--robot",
            "five-link",
            "--lockstep",
        ])
        .stdout(Stdio::null())
        .spawn()
        .expect("start footfall-sim can-node")
}

// The controller with the constant policy in `policy`, the rig's gains, up to `trials` trials
// of 4 steps.
fn controller(iface: &str, policy: &Path, dir: &Path, trials: u32) -> Child {
    Command::new(program("footfall-controller"))
        .args(["--iface", iface, "--policy"])
        .arg(policy)
        .args(["--servo-gain-scale", &GAIN_SCALE.to_string()])
        .args(["--lockstep", "--feedback-timeout-ms", "2000"])
        .args([
            "--trials",
            &trials.to_string(),
            "--steps-per-trial",
            "4",
            "--no-log",
        ])
        .arg("--out")
        .arg(dir)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("controller.stderr")).unwrap())
        .spawn()
        .expect("start footfall-controller")
}

fn report(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("report.json")).expect("report.json");
    serde_json::from_str(&text).expect("report.json parses")
}

// Waits for `child` to exit by itself; `what` names it if it does not within `limit`.
fn wait(child: &mut Child, limit: Duration, what: &str) -> std::process::ExitStatus {
    let started = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if started.elapsed() > limit {
            let _ = child.kill();
            panic!("{what} did not exit within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

// A socket of the test's own on the bus, read as the walk goes.
struct Watch(SocketBus);

impl Watch {
    fn open(iface: &str) -> Watch {
        Watch(SocketBus::open_with_filters(iface, Role::Monitor.filters()).unwrap())
    }

    // Drops what has queued up: what is read next came after now.
    fn drain(&mut self) {
        while Can::receive(&mut self.0).is_ok() {}
    }

    // Reads frames until `done` says so, the controller still running, within `limit`.
    fn until(
        &mut self,
        controller: &mut Child,
        limit: Duration,
        what: &str,
        mut done: impl FnMut(&RawFrame) -> bool,
    ) {
        let started = Instant::now();
        loop {
            assert!(
                controller.try_wait().unwrap().is_none(),
                "the controller ended before {what}"
            );
            assert!(started.elapsed() < limit, "no {what} within {limit:?}");
            match Can::receive(&mut self.0) {
                Ok(f) => {
                    if done(&RawFrame::from_can(&f).unwrap()) {
                        return;
                    }
                }
                Err(_) => std::thread::sleep(Duration::from_micros(200)),
            }
        }
    }
}

#[test]
fn send_policy_then_estop_on_a_walking_controller_and_monitor_decodes_every_frame() {
    let vcan = Vcan::new("ffoper");
    let dir = temp_dir("hil-operator");
    let (a, b) = (dir.join("a.fflp"), dir.join("b.fflp"));
    std::fs::write(&a, policy_blob(THETA_A_RAD)).unwrap();
    std::fs::write(&b, policy_blob(THETA_B_RAD)).unwrap();
    let mut rig = Monitor::start(vcan.name());
    let mut watch = Watch::open(vcan.name());
    // The monitor first, its socket bound (and its signal handlers in place) before any frame.
    let monitor_err = dir.join("monitor.stderr");
    let mut monitor = Command::new(program("footfall-controller"))
        .args(["monitor", "--iface", vcan.name(), "--candump"])
        .arg(dir.join("frames.log"))
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&monitor_err).unwrap())
        .spawn()
        .expect("start footfall-controller monitor");
    while !std::fs::read_to_string(&monitor_err)
        .unwrap_or_default()
        .contains("watching")
    {
        assert!(monitor.try_wait().unwrap().is_none(), "the monitor exited");
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut node = node(vcan.name());
    let mut controller = controller(vcan.name(), &a, &dir, 1_000);
    // Its loop running (it answers a transfer from there on): its first COMMAND on the bus. On
    // a loaded machine the start, waiting for the node, can take longer than send-policy waits
    // for an answer.
    watch.until(
        &mut controller,
        Duration::from_secs(600),
        "the controller's first COMMAND",
        |f| command_of(f).is_some(),
    );

    // send-policy, while the controller walks its first policy.
    let sent = Command::new(program("footfall-controller"))
        .args(["send-policy"])
        .arg(&b)
        .args(["--iface", vcan.name()])
        .output()
        .expect("footfall-controller send-policy");
    let said = String::from_utf8_lossy(&sent.stderr);
    assert!(sent.status.success() && said.contains("taken"), "{said}");
    // Two trial starts after it (torque off, then torques): the one it is loaded at, walked
    // whole, and the next.
    watch.drain();
    let (mut off, mut starts) = (false, 0);
    watch.until(
        &mut controller,
        Duration::from_secs(600),
        "two trials",
        |f| {
            if let Some(c) = command_of(f) {
                if c.is_torque_off() {
                    off = true;
                } else if off {
                    off = false;
                    starts += 1;
                }
            }
            starts == 2
        },
    );

    // estop, held 300 ms from its first frame on the bus.
    let mut estop = Command::new(program("footfall-controller"))
        .args(["estop", "--iface", vcan.name()])
        .stderr(Stdio::null())
        .spawn()
        .expect("footfall-controller estop");
    watch.until(
        &mut controller,
        Duration::from_secs(60),
        "an e-stop frame",
        |f| f.raw_id() == EMERGENCY_STOP,
    );
    std::thread::sleep(Duration::from_millis(300));
    interrupt(&estop);
    assert!(wait(&mut estop, Duration::from_secs(30), "estop").success());
    drop(watch);
    std::thread::sleep(Duration::from_millis(300));
    interrupt(&controller);
    let status = wait(
        &mut controller,
        Duration::from_secs(120),
        "footfall-controller",
    );
    let stderr = std::fs::read_to_string(dir.join("controller.stderr")).unwrap_or_default();
    assert!(status.success(), "footfall-controller: {status}\n{stderr}");
    rig.sync();
    interrupt(&node);
    node.wait().unwrap();
    interrupt(&monitor);
    let monitor_status = wait(&mut monitor, Duration::from_secs(60), "monitor");
    let frames = rig.finish();
    assert!(monitor_status.success());

    // The policy sent was taken whole and walked from the trial it was loaded at; the trials
    // before walked the first one.
    let report = report(&dir);
    let blob = &report["blobs"][0];
    assert!(blob["refused"].is_null(), "{blob}");
    let loaded = blob["loaded_at_trial"].as_u64().expect("loaded at a trial") as u32;
    assert!(
        loaded >= 2,
        "loaded at trial {loaded}: the first walked the start policy"
    );
    let mut walked_sent = false;
    for section in report["sections"].as_array().unwrap() {
        let trial = section["trial"].as_u64().unwrap() as u32;
        let theta = section["theta_act_rad"].as_f64().unwrap() as f32;
        let want = if trial >= loaded {
            THETA_B_RAD
        } else {
            THETA_A_RAD
        };
        walked_sent |= trial == loaded;
        assert!(
            (theta - want).abs() <= POLICY_TOLERANCE_RAD,
            "trial {trial}: θ_act {theta}, the policy in force says {want}"
        );
    }
    assert!(walked_sent, "no section in trial {loaded}");

    // The e-stop latched; on the bus, torques before its first frame, at most the one COMMAND
    // already on its way after it, then torque off only.
    assert_eq!(report["emergency_stop"], true, "{report}");
    let first = frames
        .iter()
        .position(|f| f.raw_id() == EMERGENCY_STOP)
        .expect("an e-stop frame on the bus");
    assert!(
        frames[..first]
            .iter()
            .filter_map(command_of)
            .any(|c| !c.is_torque_off()),
        "the robot was walking before the stop"
    );
    let after: Vec<_> = frames[first..].iter().filter_map(command_of).collect();
    let torques_after = after.iter().take_while(|c| !c.is_torque_off()).count();
    assert!(
        torques_after <= 1,
        "{torques_after} torque COMMANDs after the e-stop"
    );
    assert!(after.iter().skip(torques_after).all(|c| c.is_torque_off()));
    assert!(after.len() > 10, "the controller went on with torque off");

    // The monitor saw every frame the rig saw (or says the kernel dropped it), each decoded.
    let said = std::fs::read_to_string(&monitor_err).unwrap();
    let line = said
        .lines()
        .find(|l| l.contains(" frames, "))
        .unwrap_or_else(|| panic!("no summary from the monitor:\n{said}"));
    let numbers: Vec<u64> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter_map(|w| w.parse().ok())
        .collect();
    let [seen, unknown, lost] = numbers[..] else {
        panic!("{line}")
    };
    assert_eq!(unknown, 0, "{line}");
    assert_eq!(seen + lost, frames.len() as u64, "{line}");
    let candump = std::fs::read_to_string(dir.join("frames.log")).unwrap();
    assert_eq!(candump.lines().count() as u64, seen);
    let _ = std::fs::remove_dir_all(&dir);
}
