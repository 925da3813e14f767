//! Eq. (21) and the fixed point of the learned map, against a map whose answer is known.
//!
//! The models are taught a linear plant f(x, u) = A x + b u + c and a linear policy
//! u = k·x + k₀ around x* = (0.05 m, −0.5 m/s). RFWR's local linear models fit a linear target
//! exactly, so the learned closed loop has the fixed point x* and the Jacobian J = A + b kᵀ,
//! whose eigenvalues follow in closed form (computed here in f64, independently of the
//! firmware's 2 × 2 solver).

use std::path::PathBuf;

use assert_cmd::Command;
use footfall_firmware::learner::{LearnerConfig, Models};
use footfall_firmware::oscillator::OscillatorState;
use footfall_firmware::params::{self, Contents, Snapshot};
use footfall_sim::experiments::learn::LearnConfig;
use footfall_sim::experiments::stability::{EvaluatedAt, estimate_near, walking_fixed_point};
use nalgebra::{Vector1, Vector2, Vector3};

const X_STAR: [f64; 2] = [0.05, -0.5];
const U_STAR: f64 = 0.1;
const A: [[f64; 2]; 2] = [[0.5, 0.05], [-0.6, 0.2]];
const B: [f64; 2] = [0.05, -0.4];
const K: [f64; 2] = [0.8, 0.1];

fn plant(x: [f64; 2], u: f64) -> [f64; 2] {
    // c puts the fixed point at (x*, u*).
    let c = [0, 1].map(|i| X_STAR[i] - A[i][0] * X_STAR[0] - A[i][1] * X_STAR[1] - B[i] * U_STAR);
    [0, 1].map(|i| A[i][0] * x[0] + A[i][1] * x[1] + B[i] * u + c[i])
}

fn policy(x: [f64; 2]) -> f64 {
    U_STAR + K[0] * (x[0] - X_STAR[0]) + K[1] * (x[1] - X_STAR[1])
}

// J = A + b kᵀ and its eigenvalue moduli, larger first.
fn reference() -> ([[f64; 2]; 2], [f64; 2]) {
    let j = [0, 1].map(|r| [0, 1].map(|c| A[r][c] + B[r] * K[c]));
    let (tr, det) = (j[0][0] + j[1][1], j[0][0] * j[1][1] - j[0][1] * j[1][0]);
    let disc = tr * tr / 4.0 - det;
    let moduli = if disc >= 0.0 {
        let (l1, l2) = (tr / 2.0 + disc.sqrt(), tr / 2.0 - disc.sqrt());
        [l1.abs().max(l2.abs()), l1.abs().min(l2.abs())]
    } else {
        [det.sqrt(); 2]
    };
    (j, moduli)
}

fn linear_models(learner: &LearnerConfig) -> Box<Models> {
    let mut m = Models::new_boxed(learner).unwrap();
    let steps = |n: i32, half: f64, centre: f64| {
        (-n..=n).map(move |i| centre + half * f64::from(i) / f64::from(n))
    };
    // Four grid steps either side of (x*, u*) in every axis: the fields around x* are all taught.
    for _ in 0..2 {
        for d in steps(8, 0.085, X_STAR[0]) {
            for dd in steps(8, 0.42, X_STAR[1]) {
                for u in steps(5, 0.3, U_STAR) {
                    let f = plant([d, dd], u);
                    m.map.update(
                        &Vector3::new(d as f32, dd as f32, u as f32),
                        &Vector2::new(f[0] as f32, f[1] as f32),
                    );
                }
                let x = Vector2::new(d as f32, dd as f32);
                m.policy.update(&x, &Vector1::new(policy([d, dd]) as f32));
                // V peaks at x*: Newton starts there.
                let v = -((d - X_STAR[0]) / 0.1).powi(2) - ((dd - X_STAR[1]) / 0.5).powi(2);
                m.value.update(&x, &Vector1::new(v as f32));
            }
        }
    }
    m
}

#[test]
fn the_fixed_point_and_eq_21_match_the_taught_linear_closed_loop() {
    let learner = LearnerConfig::default();
    let models = linear_models(&learner);
    let found = walking_fixed_point(&models, &learner).expect("a fixed point near x*");
    let x = found.report.state;
    // RLS from P₀ = p·I is a ridge fit: 1e-3 m and 5e-3 m/s of bias at most.
    assert!((f64::from(x[0]) - X_STAR[0]).abs() < 1e-3, "x* = {x:?}");
    assert!((f64::from(x[1]) - X_STAR[1]).abs() < 5e-3, "x* = {x:?}");
    let (j, moduli) = reference();
    for (r, row) in j.iter().enumerate() {
        for (c, taught) in row.iter().enumerate() {
            let got = f64::from(found.jacobian.j[(r, c)]);
            assert!(
                (got - taught).abs() < 0.02,
                "J[{r}][{c}] = {got}, taught {taught}"
            );
        }
    }
    let got = found.jacobian.moduli();
    for i in 0..2 {
        assert!(
            (f64::from(got[i]) - moduli[i]).abs() < 0.02,
            "|λ{}| = {}, reference {}",
            i + 1,
            got[i],
            moduli[i]
        );
    }
    assert!(found.jacobian.is_stable());
    assert!(found.map_support > 0.99, "support {}", found.map_support);
}

#[test]
fn a_trials_estimate_is_taken_at_the_fixed_point_near_its_states() {
    let learner = LearnerConfig::default();
    let models = linear_models(&learner);
    // Section states scattered around x*, their mean off it: Newton goes to x*.
    let states = [[0.07, -0.45], [0.04, -0.6], [0.06, -0.5]];
    let e = estimate_near(&models, &learner, &states).unwrap();
    assert_eq!(e.at, EvaluatedAt::FixedPoint);
    assert!((f64::from(e.state[0]) - X_STAR[0]).abs() < 1e-3, "{e:?}");
    let (_, moduli) = reference();
    assert!((f64::from(e.moduli[0]) - moduli[0]).abs() < 0.02, "{e:?}");
    // Far from every state the fixed point is not "near": J at their mean instead.
    let far = [[-0.02, -0.3], [-0.01, -0.28]];
    let e = estimate_near(&models, &learner, &far).unwrap();
    assert_eq!(e.at, EvaluatedAt::MeanSectionState);
    assert!((e.state[0] + 0.015).abs() < 1e-6 && (e.state[1] + 0.29).abs() < 1e-6);
}

#[test]
fn untrained_models_give_no_estimate_rather_than_a_zero_jacobian() {
    // An untrained map predicts 0 everywhere: x = 0 is a "fixed point" with J = 0.
    let learner = LearnerConfig::default();
    let models = Models::new_boxed(&learner).unwrap();
    assert!(estimate_near(&models, &learner, &[[0.01, -0.02]]).is_none());
    assert!(walking_fixed_point(&models, &learner).is_none());
}

fn blob_of(models: &Models, contents: Contents) -> Vec<u8> {
    let config = LearnConfig::section_iv_a();
    let mut blob = vec![0u8; params::max_encoded_len(contents)];
    let len = params::encode(
        &Snapshot {
            models,
            contents,
            oscillator: OscillatorState {
                phase_rad: 0.0,
                omega_hat_rad_s: 8.0,
                phi_bar_rad: [std::f32::consts::PI, 0.0],
            },
            trials: 150,
            fingerprint: config.fingerprint(),
        },
        &mut blob,
    )
    .unwrap();
    blob.truncate(len);
    blob
}

fn sim() -> Command {
    Command::cargo_bin("footfall-sim").unwrap()
}

fn write(dir: &tempfile::TempDir, name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

// The number after `key` in `text`.
fn number_after(text: &str, key: &str) -> f64 {
    let rest = &text[text
        .find(key)
        .unwrap_or_else(|| panic!("`{key}` in {text}"))
        + key.len()..];
    let token: String = rest
        .trim_start()
        .chars()
        .take_while(|c| c.is_ascii_digit() || "+-.e".contains(*c))
        .collect();
    token
        .parse()
        .unwrap_or_else(|_| panic!("a number after `{key}` in {text}"))
}

#[test]
fn the_stability_command_prints_the_fixed_point_j_and_its_eigenvalues() {
    let learner = LearnerConfig::default();
    let dir = tempfile::tempdir().unwrap();
    let path = write(
        &dir,
        "policy.bin",
        &blob_of(&linear_models(&learner), Contents::ALL),
    );
    let out = sim().arg("stability").arg(&path).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("after 150 trials"), "{stdout}");
    assert!(
        (number_after(&stdout, "x* = (d") - X_STAR[0]).abs() < 1e-3,
        "{stdout}"
    );
    assert!(
        (number_after(&stdout, "m, ḋ") - X_STAR[1]).abs() < 5e-3,
        "{stdout}"
    );
    let (_, moduli) = reference();
    assert!(
        (number_after(&stdout, "|λ1| =") - moduli[0]).abs() < 0.02,
        "{stdout}"
    );
    assert!(
        (number_after(&stdout, "|λ2| =") - moduli[1]).abs() < 0.02,
        "{stdout}"
    );
    assert!(stdout.contains("stable: |λ_i(J)| < 1"), "{stdout}");

    // From a given start too.
    let out = sim()
        .arg("stability")
        .arg(&path)
        .args(["--from", "0.06,-0.45"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        (number_after(&stdout, "x* = (d") - X_STAR[0]).abs() < 1e-3,
        "{stdout}"
    );
}

#[test]
fn a_bad_policy_file_is_one_line_naming_it_and_what_is_wrong() {
    let learner = LearnerConfig::default();
    let dir = tempfile::tempdir().unwrap();
    let good = blob_of(&linear_models(&learner), Contents::ALL);
    let mut corrupt = good.clone();
    corrupt[100] ^= 1;
    let untrained = blob_of(&Models::new_boxed(&learner).unwrap(), Contents::ALL);
    let cases: Vec<(PathBuf, &str)> = vec![
        (dir.path().join("absent.bin"), "cannot read policy"),
        (write(&dir, "text.bin", b"not a policy at all"), "bad magic"),
        (
            write(&dir, "short.bin", &good[..good.len() / 3]),
            "truncated",
        ),
        (write(&dir, "corrupt.bin", &corrupt), "corrupted"),
        (
            write(
                &dir,
                "policy-only.bin",
                &blob_of(&linear_models(&learner), Contents::POLICY),
            ),
            "does not contain",
        ),
        (write(&dir, "untrained.bin", &untrained), "no fixed point"),
    ];
    for (path, why) in cases {
        let out = sim().arg("stability").arg(&path).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{}", path.display());
        assert_eq!(stderr.lines().count(), 1, "one line: {stderr}");
        assert!(stderr.starts_with("footfall-sim: error:"), "{stderr}");
        assert!(
            stderr.contains(why),
            "{}: `{why}` in {stderr}",
            path.display()
        );
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        assert!(
            why == "no fixed point" || stderr.contains(&name),
            "names the file: {stderr}"
        );
    }
    // A robot without knees has no foot placement to analyse.
    let path = dir.path().join("corrupt.bin");
    let out = sim()
        .arg("stability")
        .arg(&path)
        .args(["--robot", "three-link"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("no knees"));
}

#[test]
fn a_learner_state_by_its_old_name_is_read_with_a_warning() {
    let learner = LearnerConfig::default();
    let blob = blob_of(&linear_models(&learner), Contents::ALL);
    let dir = tempfile::tempdir().unwrap();
    let new = write(&dir, "learner-1.bin", &blob);
    let old = write(&dir, "policy-1.bin", &blob);
    let by_new = sim().arg("stability").arg(&new).output().unwrap();
    let by_old = sim().arg("stability").arg(&old).output().unwrap();
    assert!(
        by_old.status.success(),
        "{}",
        String::from_utf8_lossy(&by_old.stderr)
    );
    let stderr = String::from_utf8_lossy(&by_old.stderr);
    assert!(
        stderr.contains("old name of the learner's state") && stderr.contains("learner-<seed>.bin"),
        "{stderr}"
    );
    assert!(!String::from_utf8_lossy(&by_new.stderr).contains("old name"));
    // The same analysis, whatever the file's name.
    let stdout = |o: &std::process::Output| {
        String::from_utf8_lossy(&o.stdout).replace(&*old.to_string_lossy(), &new.to_string_lossy())
    };
    assert_eq!(stdout(&by_old), stdout(&by_new));
}
