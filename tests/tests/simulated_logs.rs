//! The simulator's flight-recorder log (`footfall-sim simulate --log`) and what reads it back
//! (`footfall-sim plot`, `render LOG.mcap`).
//!
//! Reference: the CSV trace the same run writes (the simulator's state at the start of every
//! tick, in f64), which the log's true state must equal at f32 precision, tick for tick.

mod programs;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use footfall_log::Log;
use footfall_sim::log_plot;
use footfall_sim::trace::Trace;

fn sim() -> Command {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    Command::new(
        DIR.get_or_init(programs::build_programs)
            .join("footfall-sim"),
    )
}

fn scenario() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../host-sim/scenarios/five-link-full.toml")
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("footfall-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn a_simulated_log_holds_every_tick_with_the_true_state_of_the_trace() {
    let d = dir("simlog");
    let (csv, mcap) = (d.join("walk.csv"), d.join("walk.mcap"));
    let out = sim()
        .args(["simulate", "--duration", "1.2s", "-o"])
        .arg(&csv)
        .arg(scenario())
        .arg("--log")
        .arg(&mcap)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let trace = Trace::read_path(&csv).unwrap();
    let log = Log::read(&mcap).unwrap();
    assert_eq!(log.ends_early, None);
    assert_eq!(log.ticks.len(), trace.rows.len());
    let run = log.run.as_ref().unwrap();
    assert!(run.writer.starts_with("footfall-sim"), "{}", run.writer);
    assert_eq!(run.robot, "five-link");
    for (tick, row) in log.ticks.iter().zip(&trace.rows) {
        let truth = tick.truth.expect("a simulated tick has the true state");
        assert_eq!(tick.t_us, (row.t_s * 1e6).round() as u64);
        let bits = |v: f64| (v as f32).to_bits();
        assert_eq!(
            truth.hip_m.map(f32::to_bits),
            [bits(row.q[0]), bits(row.q[1])]
        );
        // hip_l, knee_l, hip_r, knee_r are the trace's coordinates 2..6.
        for j in 0..4 {
            assert_eq!(
                truth.joints[j][0].to_bits(),
                bits(row.q[2 + j]),
                "t = {}",
                row.t_s
            );
            assert_eq!(
                truth.joints[j][1].to_bits(),
                bits(row.qd[2 + j]),
                "t = {}",
                row.t_s
            );
        }
        // The estimate is the controller's, near the truth (the scenario's sensors).
        let knee = (tick.estimate[1][0] - truth.joints[1][0]).abs();
        assert!(knee < 0.05, "estimate {knee} rad off at t = {}", row.t_s);
        assert!(tick.torque_nm.is_some() && tick.readings[3].is_some());
    }

    // `plot`'s series are the log's values; `render` from the log draws what the trace draws.
    let (panels, ends_early) = log_plot::extract(
        &mcap,
        &[vec![
            "truth.joints.knee_r.0".into(),
            "/tick.phase_rad".into(),
        ]],
        Some(0.2),
        Some(0.9),
    )
    .unwrap();
    assert_eq!(ends_early, None);
    // JSON carries the f32 in its shortest form: compared as f32, bit for bit.
    let knee: Vec<(u64, u32)> = panels[0][0]
        .points()
        .map(|(t, y)| ((t * 1e6).round() as u64, (y as f32).to_bits()))
        .collect();
    let expected: Vec<(u64, u32)> = trace
        .rows
        .iter()
        .map(|r| ((r.t_s * 1e6).round() as u64, (r.q[5] as f32).to_bits()))
        .filter(|(t, _)| (200_000..=900_000).contains(t))
        .collect();
    assert_eq!(
        knee.len(),
        701,
        "0.2 s to 0.9 s at 1 kHz, both ends included"
    );
    assert!(knee == expected, "the plotted knee is not the trace's");
    let from_log = log_plot::trace(&log).unwrap();
    assert_eq!(from_log.rows.len(), trace.rows.len());
    for (a, b) in from_log.rows.iter().zip(&trace.rows) {
        for (x, y) in a.q.iter().zip(&b.q) {
            assert!((x - y).abs() < 1e-6, "{x} against {y}");
        }
    }
    for (args, out) in [
        (
            vec![
                "plot",
                "-c",
                "torque_nm",
                "-c",
                "estimate.knee_r.0,truth.joints.knee_r.0",
            ],
            "p.svg",
        ),
        (vec!["render", "--to", "1.0"], "r.png"),
    ] {
        let mut c = sim();
        c.args(&args[..1])
            .arg(&mcap)
            .args(&args[1..])
            .arg("-o")
            .arg(d.join(out));
        let o = c.output().unwrap();
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(std::fs::metadata(d.join(out)).unwrap().len() > 1000);
    }

    // A log cut short still plots, with a warning; a channel it lacks is named with what it has.
    let cut = d.join("cut.mcap");
    let bytes = std::fs::read(&mcap).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let o = sim()
        .arg("plot")
        .arg(&cut)
        .args(["-c", "phase_rad", "-o"])
        .arg(d.join("cut.svg"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success() && stderr.contains("ends early"),
        "{stderr}"
    );
    let o = sim()
        .arg("plot")
        .arg(&mcap)
        .args(["-c", "torques", "-o"])
        .arg(d.join("x.svg"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && stderr.contains("torque_nm"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn learn_logs_the_trials_asked_for_with_what_its_summary_says_of_them() {
    let d = dir("learnlog");
    let out = sim()
        .args([
            "learn",
            "--seeds",
            "1",
            "--trials",
            "2",
            "--log-trials",
            "2",
        ])
        .args(["--no-plots", "--no-robustness", "--out"])
        .arg(&d)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        !d.join("trial-1-1.mcap").exists(),
        "trial 1 was not asked for"
    );
    let log = Log::read(&d.join("trial-1-2.mcap")).unwrap();
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("summary.json")).unwrap()).unwrap();
    let trial = &summary["seeds"][0]["trials"][1];
    assert_eq!(trial["trial"], 2, "{trial}");
    // A tick per ms of the trial (the tick that ends it is not stepped), and its sections.
    let ms = (trial["duration_s"].as_f64().unwrap() * 1000.0).round() as i64;
    assert!(
        (log.ticks.len() as i64 - ms).abs() <= 1,
        "{} ticks for {ms} ms",
        log.ticks.len()
    );
    assert_eq!(
        log.sections.len() as u64,
        trial["sections"].as_u64().unwrap()
    );
    assert!(log.sections.iter().all(|s| s.trial == 2));
    assert!(log.ticks.iter().all(|t| t.truth.is_some()));
    let kinds: Vec<&str> = log.events.iter().map(|e| e.kind.as_ref()).collect();
    assert_eq!(kinds.first(), Some(&"trial_start"));
    assert!(
        kinds.contains(&"trial_end") && kinds.contains(&"touchdown"),
        "{kinds:?}"
    );
    assert!(
        log.ticks.windows(2).all(|w| w[1].t_us == w[0].t_us + 1_000),
        "one tick a millisecond"
    );
    std::fs::remove_dir_all(&d).unwrap();
}
