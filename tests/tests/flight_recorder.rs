//! The flight recorder (`footfall_controller::recorder`): the runner's every tick in an MCAP
//! log, over the in-memory bus against the simulator's nodes in lockstep.
//!
//! References: the runner's own report (its cycle count, its sections, its trials) for what
//! the log must hold; the MCAP reader of the `mcap` crate (Foxglove's) for the file.

mod runner_rig;

use std::time::Duration;

use footfall_controller::recorder::{Limits, Log, ReadError, Recorder};
use footfall_controller::runner::{Limits as RunLimits, Runner, TrialOutcome};
use footfall_sim::can_node::MemoryBus;

use runner_rig::*;

fn messages(bytes: &[u8], ignore_end: bool) -> (Vec<(String, serde_json::Value)>, bool) {
    let stream = if ignore_end {
        mcap::MessageStream::new_with_options(bytes, mcap::read::Options::IgnoreEndMagic.into())
    } else {
        mcap::MessageStream::new(bytes)
    };
    let mut out = Vec::new();
    let Ok(stream) = stream else {
        return (out, false);
    };
    let mut clean = true;
    for m in stream {
        match m {
            Ok(m) => out.push((
                m.channel.topic.clone(),
                serde_json::from_slice(&m.data).expect("a JSON message"),
            )),
            Err(_) => {
                clean = false;
                break;
            }
        }
    }
    (out, clean)
}

#[test]
fn a_lockstep_run_logs_every_tick_section_and_trial() {
    let dir = std::env::temp_dir().join(format!("footfall-log-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.mcap");
    let bus = MemoryBus::new();
    let node = NodeThread::spawn(node(bus.port()), |_| {});
    let mut config = runner_config(RunLimits::trials(2), Duration::from_secs(5));
    config.controller.gait.steps_per_trial = Some(6);
    let mut runner = Runner::new(bus.port(), config, placement(&config, THETA_A_RAD))
        .with_recorder(Recorder::start(&path, Limits::default()).unwrap());
    let report = runner
        .run(&std::sync::atomic::AtomicBool::new(false), |_, _| {})
        .unwrap();
    let summary = runner.finish_log().unwrap().unwrap();
    node.finish();
    assert_eq!(report.trials[0].outcome, TrialOutcome::Success);
    assert_eq!(summary.dropped, 0);
    assert_eq!(report.log_dropped, Some(0));

    let bytes = std::fs::read(&path).unwrap();
    let (all, clean) = messages(&bytes, false);
    assert!(clean, "the finished log reads to its end");
    let of = |topic: &str| all.iter().filter(|(t, _)| t == topic).collect::<Vec<_>>();
    // Every cycle the runner ran is a tick in the log (start-up and rests included).
    let ticks = of("/tick");
    assert_eq!(ticks.len() as u64, report.cycles);
    assert_eq!(summary.messages[0], report.cycles);
    let cycles: Vec<u64> = ticks
        .iter()
        .map(|(_, v)| v["cycle"].as_u64().unwrap())
        .collect();
    assert!(
        cycles.windows(2).all(|w| w[1] == w[0] + 1),
        "one tick per cycle, in order"
    );
    // Every section of the report, with its x and θ_act.
    let sections = of("/section");
    assert_eq!(sections.len() as u64, report.sections_total);
    for (logged, reported) in sections.iter().zip(&report.sections) {
        let x = logged.1["x"].as_array().unwrap();
        // JSON carries an f32 exactly (serde_json writes its shortest round-trip form).
        assert_eq!(
            (x[0].as_f64().unwrap() as f32).to_bits(),
            reported.x[0].to_bits()
        );
        assert_eq!(
            (logged.1["theta_act_rad"].as_f64().unwrap() as f32).to_bits(),
            reported.theta_act_rad.to_bits()
        );
    }
    // Both trials' starts and ends, the bus at 10 Hz, and the log's own end.
    let events = of("/event");
    let kinds = |k: &str| events.iter().filter(|(_, v)| v["kind"] == k).count();
    assert_eq!((kinds("trial_start"), kinds("trial_end")), (2, 2));
    assert_eq!(kinds("log_end"), 1);
    assert_eq!(of("/bus").len() as u64, report.cycles.div_ceil(100));
    // A walking tick has torques, an estimate and the gate's verdict.
    let walking = ticks
        .iter()
        .find(|(_, v)| !v["torque_nm"].is_null())
        .unwrap();
    assert_eq!(walking.1["gate"], "ok");
    assert!(walking.1["omega_hat_rad_s"].as_f64().unwrap() > 0.0);

    // A process killed mid-run leaves its file cut anywhere: what was flushed (whole chunks)
    // still reads, and no more than was written.
    let cut = &bytes[..bytes.len() * 2 / 3];
    let (read, clean) = messages(cut, true);
    assert!(!clean, "a cut file ends in an error, not silently");
    assert!(
        !read.is_empty() && read.len() < all.len(),
        "{} of {}",
        read.len(),
        all.len()
    );
    assert_eq!(
        read[..],
        all[..read.len()],
        "what reads is what was written"
    );

    // The crate's own reader gives the same: every cycle a tick, the robot named, the end there.
    let log = Log::read(&path).unwrap();
    assert_eq!(log.ticks.len() as u64, report.cycles);
    assert_eq!(log.ends_early, None);
    let run = log.run.as_ref().expect("a /run record");
    assert_eq!((run.robot.as_str(), run.period_us), ("five-link", 1_000));
    assert_eq!(log.sections.len() as u64, report.sections_total);
    std::fs::remove_dir_all(&dir).unwrap();
}

// A lockstep runner logging to `path` for `trials` trials of 6 steps; its report's cycles.
fn run_logged(path: &std::path::Path, limits: Limits, trials: u32) -> u64 {
    let bus = MemoryBus::new();
    let node = NodeThread::spawn(node(bus.port()), |_| {});
    let mut config = runner_config(RunLimits::trials(trials), Duration::from_secs(5));
    config.controller.gait.steps_per_trial = Some(6);
    let mut runner = Runner::new(bus.port(), config, placement(&config, THETA_A_RAD))
        .with_recorder(Recorder::start(path, limits).unwrap());
    let report = runner
        .run(&std::sync::atomic::AtomicBool::new(false), |_, _| {})
        .unwrap();
    runner.finish_log().unwrap().unwrap();
    node.finish();
    report.cycles
}

#[test]
fn a_log_past_its_size_limit_goes_on_in_the_next_file_and_none_is_lost() {
    let dir = temp_dir("log-rotation");
    let path = dir.join("run.mcap");
    // About 300 bytes a tick: some 700 ticks a file.
    let cycles = run_logged(&path, Limits { max_bytes: 200_000 }, 1);
    let mut files = vec![path.clone()];
    for i in 1.. {
        let next = dir.join(format!("run.{i}.mcap"));
        if !next.exists() {
            break;
        }
        files.push(next);
    }
    assert!(files.len() >= 3, "{} files", files.len());
    let mut ticks = Vec::new();
    for file in &files {
        let log = Log::read(file).unwrap();
        assert_eq!(log.ends_early, None, "{} is finished", file.display());
        assert!(log.run.is_some(), "{} says what it is of", file.display());
        ticks.extend(log.ticks.iter().map(|t| t.cycle));
    }
    // Every cycle once, in order, over the files.
    assert_eq!(ticks, (0..cycles).collect::<Vec<_>>());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_file_that_is_not_a_footfall_log_of_this_format_is_refused_by_name() {
    let dir = temp_dir("log-refusals");
    let text = dir.join("notes.mcap");
    std::fs::write(&text, "t,x,z\n0,0,0\n").unwrap();
    let err = Log::read(&text).unwrap_err();
    assert!(matches!(err, ReadError::NotMcap { .. }), "{err}");
    assert!(err.to_string().contains("not an MCAP log"), "{err}");

    // An MCAP file of another program, and one of another format version.
    let write = |path: &std::path::Path, topic: &str, version: Option<&str>| {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(path).unwrap(),
        ))
        .unwrap();
        let schema = w.add_schema("x", "jsonschema", b"{}").unwrap();
        let metadata = version
            .map(|v| [("footfall_log_format".to_string(), v.to_string())].into())
            .unwrap_or_default();
        let channel = w.add_channel(schema, topic, "json", &metadata).unwrap();
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 1,
            log_time: 0,
            publish_time: 0,
        };
        w.write_to_known_channel(&header, b"{}").unwrap();
        w.finish().unwrap();
    };
    let other = dir.join("other.mcap");
    write(&other, "/camera", None);
    let err = Log::read(&other).unwrap_err();
    assert!(
        matches!(err, ReadError::NotFootfall { .. }) && err.to_string().contains("/camera"),
        "{err}"
    );
    let newer = dir.join("newer.mcap");
    write(&newer, "/tick", Some("2"));
    let err = Log::read(&newer).unwrap_err();
    assert!(
        matches!(&err, ReadError::OtherFormat { found, .. } if found == "2"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

// The child of `a_process_killed_with_sigkill_leaves_a_readable_log`: logs until killed.
#[test]
#[ignore = "run by a_process_killed_with_sigkill_leaves_a_readable_log as its child"]
fn child_logs_until_killed() {
    let path = std::env::var_os("FOOTFALL_LOG_CHILD").expect("run by its parent test");
    run_logged(std::path::Path::new(&path), Limits::default(), 1_000_000);
}

#[test]
fn a_process_killed_with_sigkill_leaves_a_readable_log() {
    let dir = temp_dir("log-sigkill");
    let path = dir.join("run.mcap");
    let child = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_logs_until_killed",
            "--ignored",
            "--nocapture",
        ])
        .env("FOOTFALL_LOG_CHILD", &path)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Killed however this test ends.
    struct Killed(std::process::Child);
    impl Drop for Killed {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let mut child = Killed(child);
    // Until a few chunks are on disk (a chunk every 500 ms of log time), however slow the
    // machine: no deadline but the child's own end, which never comes.
    while std::fs::metadata(&path).map_or(0, |m| m.len()) < 150_000 {
        assert!(child.0.try_wait().unwrap().is_none(), "the child ended");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.0.kill().unwrap(); // SIGKILL
    child.0.wait().unwrap();
    let log = Log::read(&path).unwrap();
    let why = log
        .ends_early
        .as_deref()
        .expect("a killed log is cut short");
    assert!(why.contains("after"), "{why}");
    assert!(log.run.is_some());
    assert!(log.ticks.len() > 500, "{} ticks", log.ticks.len());
    // What reads is every cycle from the first, in order.
    assert!(
        log.ticks
            .iter()
            .enumerate()
            .all(|(i, t)| t.cycle == i as u64)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
