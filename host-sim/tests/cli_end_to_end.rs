//! The `footfall-sim` binary end to end: simulate a shipped scenario, render its trace, and the
//! one-line errors with a non-zero exit code.

use std::path::{Path, PathBuf};

use assert_cmd::Command;

fn scenario(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(name)
}

fn sim() -> Command {
    Command::cargo_bin("footfall-sim").unwrap()
}

fn stderr_of(output: &std::process::Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

#[test]
fn simulate_then_render_a_shipped_scenario() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("walk.csv");
    let svg = dir.path().join("walk.svg");
    sim()
        .args(["simulate"])
        .arg(scenario("three-link-walk-slope.toml"))
        .arg("--out")
        .arg(&csv)
        .args(["--duration", "1s"])
        .assert()
        .success();
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some(
            "t,x,z,hip_l,hip_r,x_dot,z_dot,hip_l_dot,hip_r_dot,tau_hip_l,tau_hip_r,contact_l,contact_r"
        )
    );
    assert_eq!(lines.count(), 1000, "one row per 1 ms tick");
    let meta = std::fs::read_to_string(dir.path().join("walk.csv.meta.toml")).unwrap();
    assert!(
        meta.contains("robot = \"three-link\"") && meta.contains("slope_deg = 1.0"),
        "{meta}"
    );

    let output = sim()
        .arg("render")
        .arg(&csv)
        .arg("--out")
        .arg(&svg)
        .args(["--every", "100ms"])
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", stderr_of(&output));
    let drawn = std::fs::read_to_string(&svg).unwrap();
    // Rows 0.000 … 0.999 s: figures at 0.0, 0.1, … 0.9 s, two legs each, and the ground.
    assert_eq!(
        drawn.matches("<polyline").count() - count_black_lines(&drawn),
        20
    );
    assert!(stderr_of(&output).contains("10 figures"));
}

// The ground line, the trunks and the scale bar are black; the legs are coloured.
fn count_black_lines(svg: &str) -> usize {
    svg.split("<polyline")
        .skip(1)
        .filter(|e| e.contains("stroke=\"#000000\""))
        .count()
}

#[test]
fn a_bad_scenario_fails_with_one_line_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    let text = std::fs::read_to_string(scenario("stand-swing.toml"))
        .unwrap()
        .replace("kind = \"zero\"", "kind = \"walk\"");
    std::fs::write(&bad, text).unwrap();
    let output = sim()
        .arg("simulate")
        .arg(&bad)
        .arg("--out")
        .arg(dir.path().join("out.csv"))
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(1));
    let err = stderr_of(&output);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("footfall-sim: error: "), "{err}");
    assert!(
        err.contains("controller.kind") && err.contains("`sinusoid`"),
        "{err}"
    );
}

#[test]
fn missing_files_and_bad_traces_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let output = sim()
        .args(["simulate", "no-such-scenario.toml", "--out"])
        .arg(dir.path().join("x.csv"))
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(1));
    assert!(stderr_of(&output).contains("no-such-scenario.toml"));

    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "t,x,z,hip_l,hip_r\n0,0,0,0,0\n").unwrap();
    let output = sim()
        .arg("render")
        .arg(&bad)
        .arg("--out")
        .arg(dir.path().join("bad.svg"))
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(1));
    let err = stderr_of(&output);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("missing column `x_dot`"), "{err}");
    assert!(!Path::new(&dir.path().join("bad.svg")).exists());
}

#[test]
fn a_bad_duration_override_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let output = sim()
        .arg("simulate")
        .arg(scenario("stand-swing.toml"))
        .arg("--out")
        .arg(dir.path().join("x.csv"))
        .args(["--duration", "0s"])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(1));
    let err = stderr_of(&output);
    assert!(
        err.contains("--duration") && err.contains("duration_s"),
        "{err}"
    );
}

#[test]
fn the_help_documents_the_trace_columns_and_units() {
    let output = sim().args(["simulate", "--help"]).output().unwrap();
    let help = String::from_utf8_lossy(&output.stdout);
    for needle in ["tau_hip_l", "contact_l", "rad/s", "N·m", ".meta.toml"] {
        assert!(help.contains(needle), "`{needle}` not in help:\n{help}");
    }
}
