//! Scenario files: bad ones are refused with a message that names the field and what is allowed.

use std::path::Path;

use footfall_sim::scenario::{ControllerSpec, Scenario, ScenarioError};

const GOOD: &str = r#"
robot = "three-link"
duration_s = 2.0

[mode]
kind = "ground"
slope_deg = 1.0
foot_clearance = "compass-gait"

[initial]
q = { x = 0.0, z = 0.4, hip_l = 0.17, hip_r = -0.17 }
qd = { x = 0.2, z = 0.0, hip_l = 0.5, hip_r = 0.5 }

[controller]
kind = "sinusoid"
amplitude_rad = 0.1745
k_nm_per_rad = 5.0
b_nm_s_per_rad = 0.1
omega_rad_s = 10.0
"#;

fn parse(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::from_toml_str(text, "bad.toml", Path::new("."))
}

/// Parses `text`, expects an error, and checks that its message holds every one of `needles`.
fn assert_refused(text: &str, needles: &[&str]) -> String {
    let message = match parse(text) {
        Ok(s) => panic!("accepted: {s:?}"),
        Err(e) => e.to_string(),
    };
    println!("{message}");
    assert!(!message.contains('\n'), "one line: {message}");
    for needle in needles {
        assert!(message.contains(needle), "`{needle}` not in: {message}");
    }
    message
}

#[test]
fn the_reference_scenario_parses() {
    let s = parse(GOOD).unwrap();
    assert!(matches!(
        s.controller,
        ControllerSpec::Sinusoid {
            adaptation: None,
            ..
        }
    ));
}

#[test]
fn an_unknown_robot_lists_the_built_in_names() {
    let text = GOOD.replace("\"three-link\"", "\"six-link\"");
    assert_refused(
        &text,
        &[
            "bad.toml:2",
            "`robot`",
            "six-link",
            "three-link",
            "five-link",
        ],
    );
}

#[test]
fn an_unknown_controller_kind_lists_the_kinds() {
    let text = GOOD.replace("kind = \"sinusoid\"", "kind = \"walk\"");
    assert_refused(
        &text,
        &[
            "controller",
            "walk",
            "`zero`",
            "`pd`",
            "`sinusoid`",
            "`full`",
        ],
    );
}

#[test]
fn a_knee_for_the_three_link_robot_is_refused() {
    let text = GOOD.replace("hip_r = -0.17 }", "hip_r = -0.17, knee_l = 0.1 }");
    assert_refused(
        &text,
        &["initial.q.knee_l", "no knees", "x, z, hip_l, hip_r"],
    );
}

#[test]
fn a_negative_duration_is_refused_with_the_range() {
    let text = GOOD.replace("duration_s = 2.0", "duration_s = -1.0");
    assert_refused(&text, &["`duration_s`", "-1", "(0, 3600]"]);
}

#[test]
fn an_unknown_key_is_named_with_its_line() {
    let text = GOOD.replace("duration_s = 2.0", "duration_s = 2.0\nspeed = 3");
    assert_refused(&text, &["bad.toml:4", "speed", "duration_s"]);
    let text = GOOD.replace("omega_rad_s = 10.0", "omega_rad_s = 10.0\ngain = 1");
    assert_refused(&text, &["gain", "amplitude_rad"]);
}

#[test]
fn an_unknown_mode_and_a_missing_slope_are_named() {
    let text = GOOD.replace("kind = \"ground\"", "kind = \"air\"");
    assert_refused(&text, &["mode", "air", "`ground`", "`stand`"]);
    let text = GOOD.replace("slope_deg = 1.0\n", "");
    assert_refused(&text, &["slope_deg"]);
}

#[test]
fn a_wrong_type_and_an_out_of_range_gain_are_named() {
    let text = GOOD.replace("k_nm_per_rad = 5.0", "k_nm_per_rad = \"five\"");
    assert_refused(&text, &["controller.k_nm_per_rad"]);
    let text = GOOD.replace("k_nm_per_rad = 5.0", "k_nm_per_rad = -5.0");
    assert_refused(&text, &["`controller.k_nm_per_rad`", ">= 0"]);
}

#[test]
fn a_sinusoid_for_the_five_link_robot_is_refused() {
    let text = GOOD
        .replace("\"three-link\"", "\"five-link\"")
        .replace(
            "hip_l = 0.17, hip_r = -0.17 }",
            "hip_l = 0.17, knee_l = 0.0, hip_r = -0.17, knee_r = 0.0 }",
        )
        .replace(
            "hip_l = 0.5, hip_r = 0.5 }",
            "hip_l = 0.5, knee_l = 0.0, hip_r = 0.5, knee_r = 0.0 }",
        );
    assert_refused(&text, &["`controller.kind`", "\"pd\""]);
}

#[test]
fn a_missing_coordinate_is_named() {
    let text = GOOD.replace("qd = { x = 0.2, ", "qd = { ");
    assert_refused(&text, &["`initial.qd.x`", "missing"]);
}
