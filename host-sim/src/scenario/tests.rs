//! Tests of scenario files.

use std::path::Path;

use super::*;

const STAND: &str = r#"
robot = "five-link"
duration_s = 1.0
[mode]
kind = "stand"
hip_x_m = 0.0
hip_z_m = 0.6
[initial]
q = { hip_l = 0.3, knee_l = 0.0, hip_r = 0.0, knee_r = 0.0 }
qd = { hip_l = 0.0, knee_l = 0.0, hip_r = 0.0, knee_r = 0.0 }
[controller]
kind = "zero"
"#;

fn parse(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::from_toml_str(text, "test.toml", Path::new("."))
}

#[test]
fn a_stand_scenario_parses_with_default_sensors() {
    let s = parse(STAND).unwrap();
    assert_eq!(s.controller, ControllerSpec::Zero);
    assert_eq!(s.sensors.config(), SensorConfig::default());
    let model = s.robot_model().unwrap();
    let state = s.initial_state(&model).unwrap();
    assert!(
        (state.q[1] - 0.6).abs() < 1e-15,
        "the hip is where the mode holds it"
    );
    assert!((state.q[2] - 0.3).abs() < 1e-15);
}

#[test]
fn the_field_at_an_error_is_found_through_tables_and_inline_tables() {
    let text = "a = 1\n[controller]\nkind = \"walk\"\n[initial]\nq = { x = 1, hip_l = \"no\" }\n";
    let at = |needle: &str| field_at(text, text.find(needle).unwrap());
    assert_eq!(at("\"walk\"").as_deref(), Some("controller.kind"));
    assert_eq!(at("\"no\"").as_deref(), Some("initial.q.hip_l"));
    assert_eq!(at("1\n").as_deref(), Some("a"));
}

#[test]
fn a_missing_joint_is_named() {
    let text = STAND.replace(", knee_r = 0.0 }\nqd", " }\nqd");
    let err = parse(&text).unwrap_err().to_string();
    assert!(
        err.contains("initial.q.knee_r") && err.contains("missing"),
        "{err}"
    );
}

#[test]
fn the_hip_may_not_be_given_in_stand_mode() {
    let text = STAND.replace("q = { hip_l", "q = { x = 0.1, hip_l");
    let err = parse(&text).unwrap_err().to_string();
    assert!(
        err.contains("initial.q.x") && err.contains("stand mode"),
        "{err}"
    );
}
