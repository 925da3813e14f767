//! The flight recorder (`footfall_controller::recorder`): the runner's every tick in an MCAP
//! log, over the in-memory bus against the simulator's nodes in lockstep.
//!
//! References: the runner's own report (its cycle count, its sections, its trials) for what
//! the log must hold; the MCAP reader of the `mcap` crate (Foxglove's) for the file.

mod runner_rig;

use std::time::Duration;

use footfall_controller::recorder::{Limits, Recorder};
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
    std::fs::remove_dir_all(&dir).unwrap();
}
