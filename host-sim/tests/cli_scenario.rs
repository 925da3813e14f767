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

#[test]
fn a_field_of_another_kind_is_named_with_the_kinds_fields() {
    let text = GOOD.replace(
        "omega_rad_s = 10.0",
        "omega_rad_s = 10.0\npolicy = \"p.bin\"",
    );
    assert_refused(
        &text,
        &[
            "`controller.policy`",
            "\"sinusoid\"",
            "amplitude_rad",
            "adaptation",
        ],
    );
    let text = GOOD.replace("slope_deg = 1.0", "slope_deg = 1.0\nhip_z_m = 0.6");
    assert_refused(&text, &["`mode.hip_z_m`", "\"ground\"", "slope_deg"]);
}

const STAND_FILE: &str = r#"
description = "a robot from a file"
robot = { file = "robots/leg.toml" }
duration_s = 0.05
[mode]
kind = "stand"
hip_x_m = 0.0
hip_z_m = 0.8
[initial]
q = { hip_l = 0.2, hip_r = 0.0 }
qd = { hip_l = 0.0, hip_r = 0.0 }
[controller]
kind = "zero"
"#;

#[test]
fn a_robot_file_is_found_next_to_the_scenario_and_checked_against_the_state() {
    use footfall_sim::model::RobotModel;
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("robots")).unwrap();
    let mut long_legs = RobotModel::three_link();
    long_legs.legs.thigh.length_m = 0.5;
    std::fs::write(
        dir.path().join("robots/leg.toml"),
        long_legs.to_toml_string(),
    )
    .unwrap();
    let path = dir.path().join("s.toml");
    std::fs::write(&path, STAND_FILE).unwrap();
    let s = Scenario::from_path(&path).unwrap();
    assert_eq!(s.robot_model().unwrap(), long_legs);
    let reference = std::path::PathBuf::from(s.robot_reference());
    assert!(reference.is_absolute() && reference.ends_with("robots/leg.toml"));
    assert_eq!(s.run(|_| Ok(())).unwrap().ticks, 50);

    // A knee for a robot file without knees is found once the file is read.
    std::fs::write(
        &path,
        STAND_FILE.replace("hip_r = 0.0 }\nqd", "hip_r = 0.0, knee_r = 0.1 }\nqd"),
    )
    .unwrap();
    let err = Scenario::from_path(&path)
        .unwrap()
        .robot_model()
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("initial.q.knee_r") && err.contains("no knees"),
        "{err}"
    );

    // A missing robot file names the field and the path.
    std::fs::remove_file(dir.path().join("robots/leg.toml")).unwrap();
    std::fs::write(&path, STAND_FILE).unwrap();
    let err = Scenario::from_path(&path)
        .unwrap()
        .robot_model()
        .unwrap_err()
        .to_string();
    assert!(err.contains("`robot`") && err.contains("leg.toml"), "{err}");
}

mod full_controller {
    use super::*;
    use footfall_firmware::controller::ControllerConfig;
    use footfall_firmware::learner::{LearnerConfig, Models};
    use footfall_firmware::oscillator::OscillatorState;
    use footfall_firmware::params::{self, Contents, Snapshot};

    const FULL: &str = r#"
description = "full controller"
robot = "five-link"
duration_s = 0.6
[mode]
kind = "ground"
slope_deg = 0.0
[initial]
double_support = { inter_leg_angle_rad = 0.34907, forward_velocity_m_s = 0.3 }
[controller]
kind = "full"
profile = "as-printed"
"#;

    /// A freshly configured (untrained) policy blob of `config` with the `as-printed` profile's
    /// learner, the oscillator at `omega_rad_s`.
    fn blob(config: &ControllerConfig, omega_rad_s: f32) -> Vec<u8> {
        let learner = LearnerConfig::default();
        let models = Models::new_boxed(&learner).unwrap();
        let mut out = vec![0; params::max_encoded_len(Contents::POLICY)];
        let len = params::encode(
            &Snapshot {
                models: &models,
                contents: Contents::POLICY,
                oscillator: OscillatorState {
                    phase_rad: 0.0,
                    omega_hat_rad_s: omega_rad_s,
                    phi_bar_rad: [std::f32::consts::PI, 0.0],
                },
                trials: 0,
                fingerprint: params::fingerprint(config, &learner),
            },
            &mut out,
        )
        .unwrap();
        out.truncate(len);
        out
    }

    fn run(dir: &Path, extra: &str) -> Result<Vec<u64>, String> {
        let path = dir.join("full.toml");
        std::fs::write(&path, format!("{FULL}{extra}")).unwrap();
        let s = Scenario::from_path(&path).map_err(|e| e.to_string())?;
        let mut bits = Vec::new();
        s.run(|row| {
            bits.extend(row.q.iter().map(|v| v.to_bits()));
            Ok(())
        })
        .map_err(|e| e.to_string())?;
        Ok(bits)
    }

    #[test]
    fn an_untrained_policy_file_runs_as_the_fixed_knee_target_and_restores_the_oscillator() {
        let dir = tempfile::tempdir().unwrap();
        // What the scenario's `profile = "as-printed"` runs on the 5-link robot.
        let five = footfall_firmware::profile::Profile::as_printed().controller;
        std::fs::write(dir.path().join("fresh.bin"), blob(&five, 8.0)).unwrap();
        std::fs::write(dir.path().join("fast.bin"), blob(&five, 9.0)).unwrap();
        let fixed = run(dir.path(), "theta_act_rad = 0.0\n").unwrap();
        let fresh = run(dir.path(), "policy = \"fresh.bin\"\n").unwrap();
        let fast = run(dir.path(), "policy = \"fast.bin\"\n").unwrap();
        assert_eq!(
            fixed, fresh,
            "an untrained policy places the knee at 0, as θ_act = 0 does"
        );
        assert_ne!(
            fixed, fast,
            "the blob's ω̂ = 9 rad/s replaces the configured 8 rad/s"
        );
    }

    #[test]
    fn a_policy_of_another_robot_or_a_missing_file_names_the_policy_field() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("three.bin"),
            blob(&ControllerConfig::three_link(), 10.0),
        )
        .unwrap();
        let err = run(dir.path(), "policy = \"three.bin\"\n").unwrap_err();
        assert!(
            err.contains("controller.policy") && err.contains("three.bin"),
            "{err}"
        );
        let err = run(dir.path(), "policy = \"none.bin\"\n").unwrap_err();
        assert!(
            err.contains("controller.policy") && err.contains("none.bin"),
            "{err}"
        );
    }

    #[test]
    fn a_policy_for_the_three_link_robot_is_refused() {
        let text = GOOD
            .replace("kind = \"sinusoid\"", "kind = \"full\"\npolicy = \"p.bin\"")
            .replace("amplitude_rad = 0.1745\nk_nm_per_rad = 5.0\nb_nm_s_per_rad = 0.1\nomega_rad_s = 10.0\n", "");
        assert_refused(&text, &["`controller.policy`", "three-link"]);
    }

    /// What `footfall-sim learn` writes runs in a scenario with the default profile, and a blob
    /// of another profile is refused with the profile it was learned with named.
    #[test]
    fn a_blob_of_learn_runs_under_the_default_profile_and_another_profile_is_named() {
        use footfall_sim::experiments::learn::{LearnConfig, learn_seed};
        let dir = tempfile::tempdir().unwrap();
        let config = LearnConfig::section_iv_a();
        let learned = learn_seed(&config, 1, 1, |_| {}).unwrap();
        let blob = learned.encode(&config, Contents::POLICY).unwrap();
        std::fs::write(dir.path().join("learned.bin"), &blob).unwrap();
        let scenario = |extra: &str| {
            FULL.replace("profile = \"as-printed\"\n", extra) + "policy = \"learned.bin\"\n"
        };
        let write_run = |text: String| {
            let path = dir.path().join("learned.toml");
            std::fs::write(&path, text).unwrap();
            Scenario::from_path(&path)
                .map_err(|e| e.to_string())?
                .run(|_| Ok(()))
                .map_err(|e| e.to_string())
        };
        // No profile: learning, the profile learn wrote the blob with.
        write_run(scenario("")).unwrap();
        write_run(scenario("profile = \"learning\"\n")).unwrap();
        // The paper's gains: refused, saying which profile and scale to give.
        let err = write_run(scenario("profile = \"as-printed\"\n")).unwrap_err();
        assert!(
            err.contains("learned with profile `learning` at servo gain scale 5.25")
                && err.contains("runs profile `as-printed`")
                && err.contains("the servo gains differ"),
            "{err}"
        );
        // The same scale by hand is the same configuration only with the same learner.
        let err = write_run(scenario(
            "profile = \"as-printed\"\nservo_gain_scale = 5.25\n",
        ))
        .unwrap_err();
        assert!(
            err.contains("exploration") && !err.contains("servo gains"),
            "{err}"
        );
        let err = write_run(scenario("profile = \"paper\"\n")).unwrap_err();
        assert!(
            err.contains("controller.profile") && err.contains("as-printed"),
            "{err}"
        );
    }
}
