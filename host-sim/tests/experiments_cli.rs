//! `footfall-sim learn` and `footfall-sim timing` end to end: the files they write, resuming,
//! determinism of summary.json, and one-line errors for bad input.

use std::path::Path;

use assert_cmd::Command;
use footfall_firmware::params::{self, Contents, Target};
use footfall_sim::experiments::learn::{LearnConfig, Summary, TrialSummary};
use footfall_sim::experiments::timing::{TimingSummary, Walker};

fn sim() -> Command {
    Command::cargo_bin("footfall-sim").unwrap()
}

fn learn(out: &Path, extra: &[&str]) -> std::process::Output {
    sim()
        .arg("learn")
        .args(["--seeds", "2", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

fn summary(dir: &Path) -> Summary {
    serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap()
}

// summary.json without its wall times.
fn deterministic_part(dir: &Path) -> serde_json::Value {
    let mut json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
    json.as_object_mut().unwrap().remove("wall_time");
    json
}

fn files(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn learn_writes_the_summary_policies_and_figures_and_resumes_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let resumed = dir.path().join("resumed");
    let out = learn(&resumed, &["--trials", "3", "--threads", "2"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let first = summary(&resumed);
    assert_eq!(first.seeds.len(), 2);
    assert_eq!(first.seeds[0].trials.len(), 3);

    // Resume to 5 trials: the first 3 are kept, not re-run.
    let out = learn(&resumed, &["--trials", "5", "--threads", "2"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("acquired:"), "a summary table: {stdout}");
    let second = summary(&resumed);
    assert_eq!(second.seeds[1].trials.len(), 5);
    // ...but for the policy checks: every tenth trial and a run's last (and, if that falls, the
    // ones before it), which a run that goes on drops and does again at its own end.
    let unchecked = |trials: &[TrialSummary]| -> Vec<TrialSummary> {
        trials
            .iter()
            .map(|t| TrialSummary {
                policy: None,
                ..t.clone()
            })
            .collect()
    };
    assert!(first.seeds[1].trials[2].policy.is_some());
    assert_eq!(
        unchecked(&second.seeds[1].trials[..3]),
        unchecked(&first.seeds[1].trials)
    );
    assert!(second.seeds[1].trials[4].policy.is_some());

    // A straight 5-trial run gives the same summary.json apart from the wall times.
    let straight = dir.path().join("straight");
    let out = learn(&straight, &["--trials", "5", "--threads", "1"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(deterministic_part(&resumed), deterministic_part(&straight));
    // Byte-identical too, once the wall times are equal: same keys in the same order.
    let mut a = summary(&resumed);
    let mut b = summary(&straight);
    a.wall_time = b.wall_time.clone();
    b.wall_time = a.wall_time.clone();
    assert_eq!(
        serde_json::to_string_pretty(&a).unwrap(),
        serde_json::to_string_pretty(&b).unwrap()
    );

    // The blobs hold every model after 5 trials and load for the paper's configuration.
    for seed in [1, 2] {
        let blob = std::fs::read(straight.join(format!("learner-{seed}.bin"))).unwrap();
        let loaded = params::decode(
            &blob,
            LearnConfig::section_iv_a().fingerprint(),
            Target::None,
        )
        .unwrap();
        assert_eq!((loaded.trials, loaded.contents), (5, Contents::ALL));
        assert_eq!(
            blob,
            std::fs::read(resumed.join(format!("learner-{seed}.bin"))).unwrap()
        );
    }
    let names = files(&straight);
    for want in [
        "summary.json",
        "trials-1.json",
        "fig10-reward.svg",
        "fig10-reward.png",
        "fig10-policy-steps.svg",
        "fig13-eigenvalues.png",
        "fig11-value-seed2.png",
        "fig9-joints-seed1.svg",
        "fig8-before-seed1.png",
        "fig8-after-seed2.svg",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} in {names:?}");
    }
    // Fewer than 31 trials: no "after 30 trials" figure; nothing temporary left.
    assert!(
        !names
            .iter()
            .any(|n| n.contains("after30") || n.contains(".tmp")),
        "{names:?}"
    );
    for name in names.iter().filter(|n| n.ends_with(".png")) {
        let bytes = std::fs::read(straight.join(name)).unwrap();
        assert!(bytes.starts_with(b"\x89PNG"), "{name} is a PNG");
    }
}

#[test]
fn learn_refuses_bad_options_in_one_line_and_keeps_what_is_there() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("run");
    let ok = learn(&out_dir, &["--trials", "2", "--no-plots"]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let before = std::fs::read(out_dir.join("learner-1.bin")).unwrap();
    let robot_file = dir.path().join("broken.toml");
    std::fs::write(&robot_file, "name = 3").unwrap();
    let robot = robot_file.to_string_lossy().into_owned();
    // (arguments, what the error says, whether clap reports it: its own multi-line format).
    for (args, why, by_clap) in [
        (vec!["--trials", "0"], "--trials", true),
        (vec!["--seeds", "0"], "--seeds", true),
        (vec!["--threads", "0"], "--threads", true),
        (vec!["--slope", "abc"], "--slope", true),
        (vec!["--slope", "45"], "slope", false),
        (vec!["--robot", "three-link"], "no knees", false),
        (
            vec!["--robot", "nowhere.toml"],
            "neither a built-in robot",
            false,
        ),
        (vec!["--robot", robot.as_str()], "robot file", false),
        // More trials on disk than asked for.
        (
            vec!["--trials", "1", "--no-plots"],
            "more than --trials 1",
            false,
        ),
        // Another slope than the checkpoints were learned on.
        (
            vec!["--trials", "3", "--slope", "1", "--no-plots"],
            "other settings",
            false,
        ),
    ] {
        let out = learn(&out_dir, &args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(stderr.contains(why), "{args:?}: `{why}` in {stderr}");
        if !by_clap {
            assert_eq!(stderr.lines().count(), 1, "{args:?}: one line: {stderr}");
            assert!(
                stderr.starts_with("footfall-sim: error:"),
                "{args:?}: {stderr}"
            );
        }
        // A checkpoint that cannot be resumed is not one "a new run goes on from".
        if why == "other settings" {
            assert!(!stderr.contains("goes on from them"), "{stderr}");
            assert!(stderr.contains("use another --out"), "{stderr}");
        }
    }
    assert_eq!(
        std::fs::read(out_dir.join("learner-1.bin")).unwrap(),
        before
    );
}

#[test]
fn timing_runs_the_six_walks_of_figs_3_4_and_12_and_two_more() {
    let dir = tempfile::tempdir().unwrap();
    let policy_dir = dir.path().join("learn");
    let ok = learn(&policy_dir, &["--trials", "2", "--no-plots"]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let out_dir = dir.path().join("timing");
    let out = sim()
        .arg("timing")
        .arg("--policy")
        .arg(policy_dir.join("learner-1.bin"))
        .args(["--duration", "3", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: TimingSummary =
        serde_json::from_slice(&std::fs::read(out_dir.join("timing.json")).unwrap()).unwrap();
    assert_eq!(summary.cases.len(), 8);
    for case in &summary.cases {
        assert!(case.duration_s <= 3.0 + 1e-9, "{case:?}");
        // Walked to the end or fell before it, never both; a walk is 50 steps of 5 cm or more.
        let stood = case.outcome == "walked"
            || case.outcome == "marched on the spot"
            || case.outcome.starts_with("stalled");
        assert_eq!(case.fell_at_s.is_some(), !stood, "{case:?}");
        assert_eq!(
            case.walked,
            case.fell_at_s.is_none()
                && case.steps >= 50
                && case.distance_m >= 0.05 * f64::from(case.steps),
            "{case:?}"
        );
        assert_eq!(
            case.agrees_with_paper,
            case.paper_walks.map(|walks| case.walked == walks)
        );
        if let Some(t) = case.mean_step_period_s {
            assert!(t > 0.05 && t < 3.0, "{case:?}");
        }
        // Without adaptation ω̂ stays at its initial value.
        if !case.adaptive {
            let omega = if case.name.starts_with("3-link") {
                10.0
            } else {
                8.0
            };
            assert!((case.final_omega_rad_s - omega).abs() < 1e-6, "{case:?}");
        }
    }
    let names = files(&out_dir);
    for want in [
        "fig3-fixed-1deg.png",
        "fig3-fixed-4deg.svg",
        "fig4-adaptive-4deg.png",
        "fig12-adaptive-1deg.png",
        "fig12-fixed-4deg.svg",
        "fig5-omega.png",
        "fig5-omega.svg",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} in {names:?}");
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        stdout.lines().count(),
        10,
        "a header, eight rows and the agreement: {stdout}"
    );
    // The agreement line counts what timing.json says of each case.
    let agree = |walker: Walker| {
        let of: Vec<_> = summary
            .cases
            .iter()
            .filter(|c| c.walker == walker && c.agrees_with_paper.is_some())
            .collect();
        let yes = of
            .iter()
            .filter(|c| c.agrees_with_paper == Some(true))
            .count();
        (yes, of.len())
    };
    let ((three, three_of), (five, five_of)) =
        (agree(Walker::ThreeLink), agree(Walker::LearnedFiveLink));
    assert_eq!((three_of, five_of), (4, 2));
    let last = stdout.lines().last().unwrap();
    assert!(
        last.starts_with(&format!(
            "as the paper: {three} of II-B's {three_of} (3-link, k = 5.00, b = 0.100, the default ground), {five} of IV-B's {five_of}"
        )),
        "{last}"
    );

    // A missing or corrupt policy: one line, naming it.
    let mut corrupt = std::fs::read(policy_dir.join("learner-1.bin")).unwrap();
    let mid = corrupt.len() / 2;
    corrupt[mid] ^= 0x10;
    std::fs::write(dir.path().join("corrupt.bin"), &corrupt).unwrap();
    for (name, why) in [
        ("absent.bin", "cannot read policy"),
        ("corrupt.bin", "corrupted"),
    ] {
        let path = dir.path().join(name);
        let out = sim()
            .arg("timing")
            .arg("--policy")
            .arg(&path)
            .arg("--out")
            .arg(&out_dir)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
        assert!(stderr.contains(why) && stderr.contains(name), "{stderr}");
    }
    let out = sim().args(["timing", "--duration", "-1"]).output().unwrap();
    assert!(!out.status.success());
}

#[test]
fn a_killed_learn_leaves_whole_files_and_resumes_to_the_same_summary() {
    let dir = tempfile::tempdir().unwrap();
    let killed = dir.path().join("killed");
    let mut child = std::process::Command::new(assert_cmd::cargo::cargo_bin("footfall-sim"))
        .args([
            "learn",
            "--seeds",
            "1",
            "--trials",
            "40",
            "--no-plots",
            "--out",
        ])
        .arg(&killed)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Kill it once the first checkpoint is there (or let it finish, if it is that fast).
    let started = std::time::Instant::now();
    while !killed.join("learner-1.bin").exists() && started.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    // A few more trials, so that the kill lands in the middle of the run.
    std::thread::sleep(std::time::Duration::from_millis(30));
    let _ = child.kill();
    child.wait().unwrap();
    // What is there is whole: the blob decodes, the records parse, nothing temporary counts.
    let blob = std::fs::read(killed.join("learner-1.bin")).unwrap();
    let loaded = params::decode(
        &blob,
        LearnConfig::section_iv_a().fingerprint(),
        Target::None,
    )
    .unwrap();
    let records: serde_json::Value =
        serde_json::from_slice(&std::fs::read(killed.join("trials-1.json")).unwrap()).unwrap();
    assert!(records["trials"].as_array().unwrap().len() >= loaded.trials as usize);

    let out = learn_one_seed(&killed, 40);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let straight = dir.path().join("straight");
    let out = learn_one_seed(&straight, 40);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(deterministic_part(&killed), deterministic_part(&straight));
    assert_eq!(
        std::fs::read(killed.join("learner-1.bin")).unwrap(),
        std::fs::read(straight.join("learner-1.bin")).unwrap()
    );
}

fn learn_one_seed(out: &Path, trials: u32) -> std::process::Output {
    sim()
        .args(["learn", "--seeds", "1", "--no-plots", "--trials"])
        .arg(trials.to_string())
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

#[test]
fn learn_scales_the_servo_gains_on_request_and_refuses_a_scale_that_is_not_positive() {
    let dir = tempfile::tempdir().unwrap();
    let out = learn(
        dir.path(),
        &["--trials", "2", "--no-plots", "--servo-gain-scale", "10"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Section III-A.2's k = 2.0 (stance knee 8.0) N·m/rad, times 10.
    let k = summary(dir.path()).settings.servo_k_nm_per_rad;
    for (got, paper) in k.iter().zip([2.0f32, 2.0, 8.0]) {
        assert!((got - 10.0 * paper).abs() < 1e-4, "k = {k:?}");
    }
    for bad in ["0", "-1", "nan"] {
        let out = learn(
            &dir.path().join(bad),
            &["--trials", "1", "--servo-gain-scale", bad],
        );
        assert!(
            !out.status.success(),
            "--servo-gain-scale {bad} was accepted"
        );
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains("--servo-gain-scale"), "{stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    }
}

// `robustness` walks the policies `learn` wrote on a grid of robots; its first cell (the
// sensing they learned with, the nominal robot, level) is `learn`'s own policy check, walk for
// walk, noise and all; the JSON, the heat map and the table are written; a directory without a
// summary is refused with the command that makes one.
#[test]
fn robustness_repeats_learns_policy_check_in_its_first_cell() {
    let dir = tempfile::tempdir().unwrap();
    let out = learn(
        dir.path(),
        &["--trials", "3", "--no-plots", "--sensing", "noisy"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ran = sim()
        .args(["robustness", "--short", "--from"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        ran.status.success(),
        "{}",
        String::from_utf8_lossy(&ran.stderr)
    );
    let table = String::from_utf8_lossy(&ran.stdout);
    assert!(table.contains("as learned"), "{table}");
    assert!(table.contains("worst cell: "), "{table}");
    let r: footfall_sim::experiments::robustness::Robustness =
        serde_json::from_slice(&std::fs::read(dir.path().join("robustness.json")).unwrap())
            .unwrap();
    let s = summary(dir.path());
    assert_eq!(r.cells.len(), 4 * 3 * 2);
    let first = &r.cells[0];
    assert!(first.variation.is_nominal());
    assert_eq!(first.walks.len(), s.seeds.len());
    for ((seed, check), learned) in first.walks.iter().zip(&s.seeds) {
        assert_eq!(*seed, learned.seed);
        assert_eq!(*check, learned.board_policy.check, "seed {seed}");
    }
    // The other rows read worse: the second row's encoder is coarser.
    assert_eq!(r.cell(1, 0, 0).variation.encoder_bits, Some(12));
    for picture in ["robustness.svg", "robustness.png"] {
        let bytes = std::fs::metadata(dir.path().join(picture)).unwrap().len();
        assert!(bytes > 1_000, "{picture}: {bytes} bytes");
    }

    let empty = tempfile::tempdir().unwrap();
    let refused = sim()
        .args(["robustness", "--from"])
        .arg(empty.path())
        .output()
        .unwrap();
    assert!(!refused.status.success());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains("footfall-sim learn --out"), "{err}");
}
