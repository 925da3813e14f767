//! Every scenario shipped in host-sim/scenarios/ parses and runs (for a short time).

use std::path::PathBuf;

use footfall_sim::scenario::Scenario;

fn shipped() -> Vec<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    files
}

#[test]
fn the_required_scenarios_are_shipped() {
    let names: Vec<String> = shipped()
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    for required in [
        "stand-swing.toml",
        "three-link-walk-slope.toml",
        "five-link-pd-stand.toml",
        "five-link-full.toml",
    ] {
        assert!(
            names.iter().any(|n| n == required),
            "{required} missing from {names:?}"
        );
    }
}

#[test]
fn every_shipped_scenario_parses_and_runs() {
    const SHORT_S: f64 = 0.2;
    for path in shipped() {
        let mut scenario = Scenario::from_path(&path).unwrap_or_else(|e| panic!("{e}"));
        assert!(
            scenario.description.is_some(),
            "{}: say what it shows",
            path.display()
        );
        scenario.duration_s = SHORT_S;
        let dof = scenario.robot_model().unwrap().dof();
        let mut rows = 0;
        let mut last_t = -1.0;
        let summary = scenario
            .run(|row| {
                assert_eq!(row.q.len(), dof);
                assert!(row.q.iter().chain(&row.qd).all(|v| v.is_finite()));
                assert!(row.t_s > last_t);
                last_t = row.t_s;
                rows += 1;
                Ok(())
            })
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(summary.ticks, 200, "{}", path.display());
        assert_eq!(rows, 200);
        assert!((last_t - 0.199).abs() < 1e-9);
    }
}

#[test]
fn a_scenario_runs_bit_identically_twice() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios/five-link-full.toml");
    let mut scenario = Scenario::from_path(&path).unwrap();
    scenario.duration_s = 0.5;
    let record = |s: &Scenario| {
        let mut bits = Vec::new();
        s.run(|row| {
            bits.extend(
                row.q
                    .iter()
                    .chain(&row.qd)
                    .chain(&row.torque_nm)
                    .map(|v| v.to_bits()),
            );
            Ok(())
        })
        .unwrap();
        bits
    };
    assert_eq!(record(&scenario), record(&scenario));
}
