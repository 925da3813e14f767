//! `footfall-controller monitor` (`footfall_controller::monitor`) decodes every frame of a walk
//! through the DBCs of the robot's description: Footfall's own robot, four ODrive axes, four
//! MIT actuators of the AK80-9 model, over the in-memory bus against the simulator's nodes.
//!
//! References: the drives' own codecs (`footfall_hal::drives::mit`) for the values the DBC
//! decoding gives, and the bus's own log for the frames there were.

mod runner_rig;

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use footfall_controller::monitor::{Monitor, decoder_for};
use footfall_controller::runner::{Limits, Placement, Runner, RunnerConfig};
use footfall_firmware::profile::Profile;
use footfall_hal::drives::description::{Drive, RobotBus};
use footfall_hal::drives::file::RobotBusDescription;
use footfall_hal::drives::mit::MitReply;
use footfall_hal::drives::routed::Routed;
use footfall_hal::protocol::RawFrame;
use footfall_hal::protocol::ids::Role;
use footfall_hal::types::{Joint, Topology};
use footfall_sim::can_node::MemoryBus;

use runner_rig::*;

fn description(file: &str) -> RobotBus {
    let path = format!("{}/../docs/robot-bus/{file}", env!("CARGO_MANIFEST_DIR"));
    RobotBusDescription::read(std::path::Path::new(&path))
        .unwrap_or_else(|e| panic!("{file}: {e}"))
        .robot
}

// A walk of 6 steps on `robot`'s buses; every frame on each bus.
fn walk(robot: RobotBus) -> Vec<Vec<RawFrame>> {
    let buses: Vec<MemoryBus> = (0..robot.buses).map(|_| MemoryBus::new()).collect();
    let node = NodeThread::spawn(
        drives_node(
            Routed::new(buses.iter().map(MemoryBus::port), robot, Role::Node).unwrap(),
            robot,
        ),
        |_| {},
    );
    let can = Routed::new(buses.iter().map(MemoryBus::port), robot, Role::Controller).unwrap();
    let mut config = RunnerConfig::of_profile(Profile::learning());
    config.pacing = footfall_controller::runner::Pacing::Lockstep {
        feedback_timeout: Duration::from_secs(5),
    };
    config.limits = Limits::trials(1);
    config.controller.gait.steps_per_trial = Some(6);
    let mut placement = Placement::policy_only(&config.learner).unwrap();
    placement
        .load(
            include_bytes!("../../firmware/boards/nucleo-f446re/policy/default.fflp"),
            config.fingerprint(),
        )
        .unwrap();
    let mut runner = Runner::with_robot_bus(can, config, placement, robot);
    runner.run(&AtomicBool::new(false), |_, _| {}).unwrap();
    node.finish();
    buses
        .iter()
        .map(|b| {
            b.take_log()
                .iter()
                .map(|f| RawFrame::from_can(f).unwrap())
                .collect()
        })
        .collect()
}

fn monitored(robot: RobotBus, what: &str) -> (Monitor, Vec<RawFrame>) {
    let frames: Vec<RawFrame> = walk(robot).into_iter().flatten().collect();
    assert!(frames.len() > 5_000, "{what}: {} frames", frames.len());
    let mut monitor = Monitor::new(decoder_for(&robot, &[]).unwrap());
    for (i, f) in frames.iter().enumerate() {
        let line = monitor.observe(i as u64, f);
        assert!(
            line.is_some(),
            "{what}: 0x{:03X} ({} bytes) is in no DBC",
            f.raw_id(),
            f.len()
        );
    }
    let stats = monitor.stats();
    assert_eq!(stats.frames, frames.len() as u64, "{what}");
    assert!(stats.unknown.is_empty(), "{what}: {:?}", stats.unknown);
    // Every signal a frame has room for is read: only a frame shorter than its DBC message
    // leaves any unread, and then only those past its end.
    for f in &frames {
        let d = monitor.decoder().decode(f.raw_id(), f.data()).unwrap();
        if f.len() as u64 >= d.dbc_len {
            assert!(
                d.signals.iter().all(|s| s.value.is_some()),
                "{what}: {}",
                d.line()
            );
        }
    }
    let table = monitor.table(frames.len() as u64, 1_000_000);
    assert!(table.contains("bus:"), "{table}");
    (monitor, frames)
}

#[test]
fn every_frame_of_a_walk_of_footfalls_robot_decodes() {
    let (monitor, frames) = monitored(RobotBus::builtin(Topology::HipsAndKnees), "builtin");
    let command = frames.iter().find(|f| f.raw_id() == 0x010).unwrap();
    let d = monitor.decoder().decode(0x010, command.data()).unwrap();
    assert_eq!(d.name, "Command");
}

#[test]
fn every_frame_of_a_walk_on_odrive_axes_decodes_under_its_joints_name() {
    let robot = description("odrive.toml");
    let (monitor, frames) = monitored(robot, "odrive.toml");
    for (joint, d) in robot.present() {
        let Drive::ODrive { node_id } = d.drive else {
            panic!("odrive.toml: {joint:?}")
        };
        let torque_id = u16::from(node_id) << 5 | 0x0E;
        let f = frames.iter().find(|f| f.raw_id() == torque_id).unwrap();
        let decoded = monitor.decoder().decode(torque_id, f.data()).unwrap();
        assert!(
            decoded.name.ends_with("Set_Input_Torque"),
            "{}",
            decoded.name
        );
        assert!(decoded.name.starts_with(name(joint)), "{}", decoded.name);
        // Torque in N·m at the drive, a float the controller sent.
        let nm = f32::from_le_bytes(f.data()[..4].try_into().unwrap());
        assert_eq!(decoded.signals[0].value, Some(f64::from(nm)));
    }
}

#[test]
fn a_mit_reply_decodes_at_its_models_ranges_as_the_codec_reads_it() {
    let robot = description("mit.toml");
    let (monitor, frames) = monitored(robot, "mit.toml");
    for (joint, d) in robot.present() {
        let Drive::Mit {
            reply_id,
            drive_id,
            ranges,
        } = d.drive
        else {
            panic!("mit.toml: {joint:?}")
        };
        let replies: Vec<&RawFrame> = frames
            .iter()
            .filter(|f| f.raw_id() == reply_id && f.data()[0] == drive_id as u8)
            .collect();
        assert!(
            replies.len() > 1_000,
            "{joint:?}: {} replies",
            replies.len()
        );
        // One step of each field at the model's ranges (16 bits of position, 12 of the rest).
        let step = [
            2.0 * f64::from(ranges.position_rad) / 65_535.0,
            2.0 * f64::from(ranges.velocity_rad_s) / 4_095.0,
            2.0 * f64::from(ranges.torque_nm) / 4_095.0,
        ];
        for f in replies.iter().step_by(97) {
            let codec = MitReply::parse(f.data(), &ranges).unwrap();
            let decoded = monitor.decoder().decode(reply_id, f.data()).unwrap();
            let value = |name: &str| {
                decoded
                    .signals
                    .iter()
                    .find(|s| s.name == name)
                    .and_then(|s| s.value)
                    .unwrap()
            };
            for (i, (signal, codec)) in [
                ("Position", codec.position_rad),
                ("Velocity", codec.velocity_rad_s),
                ("Torque", codec.torque_nm),
            ]
            .into_iter()
            .enumerate()
            {
                let got = value(signal);
                assert!(
                    (got - f64::from(codec)).abs() <= step[i],
                    "{joint:?} {signal}: DBC {got}, codec {codec}"
                );
            }
        }
    }
}

fn name(joint: Joint) -> &'static str {
    footfall_sim::trace::joint_name(joint)
}

// A writer the test reads back.
#[derive(Clone, Default)]
struct Shared(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

impl std::io::Write for Shared {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn the_monitor_watching_a_live_walk_writes_every_frame_in_candumps_format() {
    use footfall_controller::monitor::{Sinks, Until, WatchOptions, watch};
    let bus = MemoryBus::new();
    let mut watched = vec![("mem0".to_string(), bus.port())];
    let node = NodeThread::spawn(node(bus.port()), |_| {});
    let mut config = runner_config(Limits::trials(1), Duration::from_secs(5));
    config.controller.gait.steps_per_trial = Some(4);
    let port = bus.port();
    // The watch also ends when the walk does, however few frames it had.
    let walked = std::sync::Arc::new(AtomicBool::new(false));
    let done = std::sync::Arc::clone(&walked);
    let runner = std::thread::spawn(move || {
        let mut runner = Runner::new(port, config, placement(&config, THETA_A_RAD));
        let report = runner.run(&AtomicBool::new(false), |_, _| {}).unwrap();
        done.store(true, std::sync::atomic::Ordering::Relaxed);
        report
    });
    let candump = Shared::default();
    let mut sinks = Sinks {
        candump: Some(Box::new(candump.clone())),
        ..Sinks::default()
    };
    let robot = RobotBus::builtin(Topology::HipsAndKnees);
    let mut monitor = Monitor::new(decoder_for(&robot, &[]).unwrap());
    let mut tables = 0;
    watch(
        &mut watched,
        &mut monitor,
        &mut sinks,
        WatchOptions {
            bitrate: 1_000_000,
            every: Duration::from_millis(50),
            until: Until::Frames(3_000),
        },
        &walked,
        |_| tables += 1,
    )
    .unwrap();
    runner.join().unwrap();
    node.finish();
    assert!(
        monitor.stats().frames >= 3_000,
        "a walk of 4 steps has more frames"
    );
    assert!(tables >= 1);
    assert!(monitor.stats().unknown.is_empty());
    let text = String::from_utf8(candump.0.lock().unwrap().clone()).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len() as u64, monitor.stats().frames);
    // The first frames of the bus's own log, as candump writes them: `(s.us) iface ID#DATA`.
    let log: Vec<RawFrame> = bus
        .take_log()
        .iter()
        .map(|f| RawFrame::from_can(f).unwrap())
        .collect();
    for (line, frame) in lines.iter().zip(&log) {
        let (_, rest) = line.split_once(") mem0 ").unwrap();
        let (id, data) = rest.split_once('#').unwrap();
        assert_eq!(
            u16::from_str_radix(id, 16).unwrap(),
            frame.raw_id(),
            "{line}"
        );
        let bytes: Vec<u8> = (0..data.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&data[i..i + 2], 16).unwrap())
            .collect();
        assert_eq!(bytes, frame.data(), "{line}");
    }
}
