//! Stability of the learned walking cycle (Section IV-C): `footfall-sim stability POLICY.bin`.
//!
//! The learned Poincaré map f̂(x, u) takes the state x = (d, ḋ) at one section (φ = π/2 or 3π/2)
//! to the next, half a cycle later; closed by the learned policy u = A(x) it is a map of x alone.
//! A walking cycle is a fixed point x* = f̂(x*, A(x*)), stable when both eigenvalues of
//!
//! - eq. (21): J = ∂f/∂x + ∂f/∂u · ∂u(x)/∂x
//!
//! have modulus below one. The firmware's [`footfall_firmware::stability`] evaluates J from the
//! approximators' analytic Jacobians and finds x* by damped Newton; this module decides *where*
//! to look (near the states the robot walked through) and reports what it found:
//!
//! - [`estimate_near`]: |λ| for one trial of a learning run (Fig. 13) — at the fixed point if
//!   Newton finds one near the trial's section states, else at their mean;
//! - [`walking_fixed_point`]: the fixed point of a saved policy, searched from the states the
//!   learned value function rates best;
//! - [`run`]: the subcommand.
//!
//! Both take the action clamped to the action range, as the controller executes it
//! ([`closed_loop_jacobian_with_limits`]): where the policy saturates, ∂u/∂x = 0.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use footfall_firmware::controller::ControllerConfig;
use footfall_firmware::learner::{LearnerConfig, Models};
use footfall_firmware::params::{Contents, Loaded, Target};
use footfall_firmware::profile::{Profile, ProfileName, UnknownProfile};
use footfall_firmware::rfwr::Rfwr;
use footfall_firmware::stability::{
    ActionLimits, FixedPointConfig, FixedPointReport, Jacobian, closed_loop_jacobian_with_limits,
    search_fixed_point,
};
use nalgebra::{SVector, Vector2};

/// The estimates' records: [`super::records`]' own, named here too.
pub use super::records::{EvaluatedAt, StabilityEstimate, five_link_controller};

impl StabilityEstimate {
    // `None` for a non-finite J or one taken where the models are mostly untrained.
    fn from_jacobian(at: EvaluatedAt, j: &Jacobian, models: &Models) -> Option<Self> {
        let eigen = j.eigenvalues();
        let map_support = trained_share(
            &models.map,
            &nalgebra::Vector3::new(j.state[0], j.state[1], j.action_rad),
        );
        let policy_support = trained_share(&models.policy, &j.state);
        let estimate = StabilityEstimate {
            at,
            state: [j.state[0], j.state[1]],
            action_rad: j.action_rad,
            moduli: j.moduli(),
            eigenvalues: eigen.map(|l| [l.re, l.im]),
            map_support,
        };
        // A non-finite J says nothing about stability (and JSON has no NaN).
        let finite = estimate.moduli.iter().all(|m| m.is_finite())
            && estimate.eigenvalues.iter().flatten().all(|v| v.is_finite());
        let supported = map_support >= MIN_SUPPORT && policy_support >= MIN_SUPPORT;
        (finite && supported).then_some(estimate)
    }
}

/// The least share of activation from trained fields at which an approximator's output counts:
/// below half, the untrained fields' zeros dominate f̂ and J (an untrained map has the spurious
/// fixed point x = 0 with J = 0, "stable").
pub const MIN_SUPPORT: f32 = 0.5;

/// The share of the activation at `x` that comes from trained fields (0 where none is active).
pub fn trained_share<const N: usize, const NA: usize, const M: usize, const K: usize>(
    rfwr: &Rfwr<N, NA, M, K>,
    x: &SVector<f32, N>,
) -> f32 {
    let (mut all, mut trained) = (0.0f32, 0.0f32);
    rfwr.for_each_active(x, |k, a| {
        all += a;
        if rfwr.fields().get(k).is_some_and(|f| f.trained) {
            trained += a;
        }
    });
    if all > 0.0 { trained / all } else { 0.0 }
}

/// The action range of `learner` as the controller clamps it.
pub fn action_limits(learner: &LearnerConfig) -> ActionLimits {
    let (min_rad, max_rad) = learner.action_range_rad();
    ActionLimits { min_rad, max_rad }
}

// How far from the visited states a fixed point may lie and still describe the gait, in grid
// steps per axis: beyond ~2 fields (one field = one Gaussian std) the map is extrapolated from
// few samples.
const NEAR_GRID_STEPS: f32 = 2.0;

/// The most section states of a trial that [`estimate_near`] starts Newton's method from after
/// their mean.
pub const NEAR_STARTS: usize = 16;

/// Eq. (21) for a trial whose section states were `states`: at the fixed point Newton finds
/// from their mean or, failing that, from one of up to [`NEAR_STARTS`] of the states
/// themselves, if it converges inside their bounding box grown by two grid steps per axis
/// where the models are trained; otherwise at the mean itself. `None` when there are no states
/// or the models are mostly untrained at the point (less than half the activation from trained
/// fields), where J says nothing.
pub fn estimate_near(
    models: &Models,
    learner: &LearnerConfig,
    states: &[[f32; 2]],
) -> Option<StabilityEstimate> {
    if states.is_empty() {
        return None;
    }
    let n = states.len() as f32;
    let mean = states
        .iter()
        .fold(Vector2::zeros(), |acc: Vector2<f32>, s| {
            acc + Vector2::new(s[0], s[1])
        })
        / n;
    let grid = learner.state_grid;
    let margin = [
        NEAR_GRID_STEPS * grid.axes[0].spacing(),
        NEAR_GRID_STEPS * grid.axes[1].spacing(),
    ];
    let near = |x: &Vector2<f32>| {
        (0..2).all(|i| {
            let lo = states.iter().map(|s| s[i]).fold(f32::INFINITY, f32::min) - margin[i];
            let hi = states
                .iter()
                .map(|s| s[i])
                .fold(f32::NEG_INFINITY, f32::max)
                + margin[i];
            x[i] >= lo && x[i] <= hi
        })
    };
    let limits = action_limits(learner);
    let config = FixedPointConfig {
        action_limits: Some(limits),
        ..FixedPointConfig::default()
    };
    // From the mean first, then from the trial's own states (evenly picked, at most
    // NEAR_STARTS): a walk that wanders or starts far from its cycle has a mean off it.
    let step = states.len().div_ceil(NEAR_STARTS).max(1);
    let starts = core::iter::once(mean).chain(
        states
            .iter()
            .step_by(step)
            .map(|s| Vector2::new(s[0], s[1])),
    );
    let fixed = starts
        .filter_map(|start| search_fixed_point(&models.map, &models.policy, &start, &config))
        .find(|r| r.converged && near(&r.state))
        .and_then(|r| {
            closed_loop_jacobian_with_limits(&models.map, &models.policy, &r.state, &limits)
        })
        .and_then(|j| StabilityEstimate::from_jacobian(EvaluatedAt::FixedPoint, &j, models));
    fixed.or_else(|| {
        closed_loop_jacobian_with_limits(&models.map, &models.policy, &mean, &limits).and_then(
            |j| StabilityEstimate::from_jacobian(EvaluatedAt::MeanSectionState, &j, models),
        )
    })
}

/// A fixed point of the learned closed-loop map and eq. (21) there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixedPointAnalysis {
    /// Where Newton's method started.
    pub start: Vector2<f32>,
    /// What it found.
    pub report: FixedPointReport,
    /// J and its parts at the fixed point.
    pub jacobian: Jacobian,
    /// V̂(x*): how the learned value rates the cycle.
    pub value: f32,
    /// [`trained_share`] of the map at (x*, u*).
    pub map_support: f32,
}

impl FixedPointAnalysis {
    fn new(
        models: &Models,
        start: Vector2<f32>,
        report: FixedPointReport,
        jacobian: Jacobian,
    ) -> Self {
        let z = nalgebra::Vector3::new(report.state[0], report.state[1], jacobian.action_rad);
        FixedPointAnalysis {
            start,
            report,
            jacobian,
            value: models.value.predict(&report.state)[0],
            map_support: trained_share(&models.map, &z),
        }
    }
}

// Newton starts: the best-valued trained fields of V̂. Eight covers the ridge of a learned
// value function (Fig. 11) without costing more than a few milliseconds.
const STARTS: usize = 8;

/// The fixed point of the learned map under the learned policy that the robot walks on:
/// Newton's method from the centres of the eight trained value fields with the highest V̂,
/// keeping the converged fixed point of highest V̂(x*) where the map and the policy are mostly
/// trained. `None` if there is none (the map has no cycle where the value says walking goes on,
/// e.g. an untrained policy).
pub fn walking_fixed_point(models: &Models, learner: &LearnerConfig) -> Option<FixedPointAnalysis> {
    let value = &models.value;
    let mut ranked: Vec<(f32, Vector2<f32>)> = (0..value.fields().len())
        .filter(|&k| value.fields()[k].trained)
        .filter_map(|k| value.centre(k))
        .map(|c| (value.predict(&c)[0], c))
        .filter(|(v, _)| v.is_finite())
        .collect();
    ranked.sort_by(|a, b| b.0.total_cmp(&a.0));
    let limits = action_limits(learner);
    let config = FixedPointConfig {
        action_limits: Some(limits),
        ..FixedPointConfig::default()
    };
    let mut best: Option<FixedPointAnalysis> = None;
    for (_, start) in ranked.into_iter().take(STARTS) {
        let Some(report) = search_fixed_point(&models.map, &models.policy, &start, &config)
            .filter(|r| r.converged)
        else {
            continue;
        };
        let Some(jacobian) =
            closed_loop_jacobian_with_limits(&models.map, &models.policy, &report.state, &limits)
        else {
            continue;
        };
        let found = FixedPointAnalysis::new(models, start, report, jacobian);
        let supported = found.map_support >= MIN_SUPPORT
            && trained_share(&models.policy, &report.state) >= MIN_SUPPORT;
        if supported && best.as_ref().is_none_or(|b| found.value > b.value) {
            best = Some(found);
        }
    }
    best
}

pub use crate::model::load_robot;

/// Reads a parameter blob and loads every model in it into fresh models for `controller` and
/// `learner`. A missing, truncated, corrupt or foreign file is a one-line error naming it.
pub fn load_models(
    path: &Path,
    controller: &ControllerConfig,
    learner: &LearnerConfig,
) -> Result<(Box<Models>, Loaded)> {
    let blob =
        std::fs::read(path).with_context(|| format!("cannot read policy {}", path.display()))?;
    let mut models = Models::new_boxed(learner)
        .map_err(|e| anyhow::anyhow!("learner grids: {e:?}"))
        .context("configuring the models")?;
    let loaded = Profile::of(*controller, *learner)
        .decode(&blob, Target::Models(&mut models))
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("policy {}", path.display()))?;
    Ok((models, loaded))
}

/// `footfall-sim stability`: the fixed point of a learned policy's Poincaré map and eq. (21).
#[derive(Debug, clap::Args)]
pub struct StabilityArgs {
    /// The parameter blob written by `learn` (learner-SEED.bin, the learner's whole state; it must hold the map).
    pub policy: PathBuf,
    /// The robot it was learned on: "five-link" or a robot file.
    #[arg(long, default_value = "five-link")]
    pub robot: String,
    /// Start Newton's method here instead of at the best-valued states: "D,DDOT" in m and m/s.
    #[arg(long, value_parser = parse_state, allow_negative_numbers = true)]
    pub from: Option<[f32; 2]>,
    /// The profile it was learned with: `learning` (learn's default) or `as-printed`
    /// (`learn --as-printed`); part of the blob's fingerprint.
    #[arg(long, default_value = "learning")]
    pub profile: String,
    /// The servo gain scale it was learned with, if not the profile's (`learn
    /// --servo-gain-scale`; part of the blob's fingerprint).
    #[arg(long, value_name = "SCALE")]
    pub servo_gain_scale: Option<f32>,
}

fn parse_state(text: &str) -> Result<[f32; 2], String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let bad = || format!("`{text}` is not a state: give d and ḋ as \"0.05,-0.5\" (m, m/s)");
    let [d, d_dot] = parts.as_slice() else {
        return Err(bad());
    };
    let d: f32 = d.parse().map_err(|_| bad())?;
    let d_dot: f32 = d_dot.parse().map_err(|_| bad())?;
    if d.is_finite() && d_dot.is_finite() {
        Ok([d, d_dot])
    } else {
        Err(bad())
    }
}

fn contents_name(contents: Contents) -> &'static str {
    if contents.has_map() {
        "policy, value function and Poincaré map"
    } else if contents.has_value() {
        "policy and value function"
    } else {
        "policy"
    }
}

/// Runs `footfall-sim stability`.
pub fn run(args: &StabilityArgs) -> Result<()> {
    super::files::warn_if_old_learner_name(&args.policy);
    let model = load_robot(&args.robot)?;
    let profile = ProfileName::parse(&args.profile)
        .ok_or_else(|| anyhow::anyhow!("--profile {}: {UnknownProfile}", args.profile))?;
    let mut config =
        super::records::LearnConfig::of_profile(Profile::named(profile)).on(model, 0.0)?;
    if let Some(scale) = args.servo_gain_scale {
        config = config.with_servo_gain_scale(scale)?;
    }
    let learner = config.learner;
    let (models, loaded) = load_models(&args.policy, &config.controller, &learner)?;
    println!(
        "{}: {} after {} trials",
        args.policy.display(),
        contents_name(loaded.contents),
        loaded.trials
    );
    let limits = action_limits(&learner);
    let analysis = match args.from {
        Some([d, d_dot]) => {
            let start = Vector2::new(d, d_dot);
            let config = FixedPointConfig {
                action_limits: Some(limits),
                ..FixedPointConfig::default()
            };
            let report = search_fixed_point(&models.map, &models.policy, &start, &config)
                .with_context(|| {
                    format!("the learned models cannot be evaluated at d = {d} m, ḋ = {d_dot} m/s (no trained field there)")
                })?;
            if !report.converged {
                anyhow::bail!(
                    "no fixed point from d = {d} m, ḋ = {d_dot} m/s: Newton stopped at ({:.4}, {:.4}) with residual {:.2e} after {} steps",
                    report.state[0],
                    report.state[1],
                    report.residual,
                    report.iterations
                );
            }
            let jacobian = closed_loop_jacobian_with_limits(
                &models.map,
                &models.policy,
                &report.state,
                &limits,
            )
            .context("the learned models cannot be evaluated at the fixed point")?;
            FixedPointAnalysis::new(&models, start, report, jacobian)
        }
        None => walking_fixed_point(&models, &learner).context(
            "no fixed point of the learned map under the learned policy near the best-valued states (is the policy learned?); try --from D,DDOT",
        )?,
    };
    print!("{}", describe(&analysis));
    Ok(())
}

/// The report `stability` prints.
pub fn describe(a: &FixedPointAnalysis) -> String {
    let j = &a.jacobian;
    let x = a.report.state;
    let mut out = String::new();
    let mut line = |s: String| {
        out.push_str(&s);
        out.push('\n');
    };
    line(format!(
        "fixed point x* = (d {:+.4} m, ḋ {:+.4} m/s): residual {:.1e} after {} Newton steps from ({:+.4}, {:+.4}); V̂(x*) = {:.3}",
        x[0], x[1], a.report.residual, a.report.iterations, a.start[0], a.start[1], a.value
    ));
    line(format!(
        "u* = clamp(A(x*)) = {:+.4} rad; {:.0} % of the map's activation at (x*, u*) from trained fields{}",
        j.action_rad,
        100.0 * a.map_support,
        if a.map_support < MIN_SUPPORT {
            " (mostly untrained: J there says little)"
        } else {
            ""
        }
    ));
    line(format!(
        "∂f/∂x = [[{:+.4}, {:+.4}], [{:+.4}, {:+.4}]]   ∂f/∂u = [{:+.4}, {:+.4}]   ∂u/∂x = [{:+.4}, {:+.4}]",
        j.df_dx[(0, 0)],
        j.df_dx[(0, 1)],
        j.df_dx[(1, 0)],
        j.df_dx[(1, 1)],
        j.df_du[0],
        j.df_du[1],
        j.du_dx[(0, 0)],
        j.du_dx[(0, 1)]
    ));
    line(format!(
        "J = ∂f/∂x + ∂f/∂u·∂u/∂x (eq. 21) = [[{:+.4}, {:+.4}], [{:+.4}, {:+.4}]]",
        j.j[(0, 0)],
        j.j[(0, 1)],
        j.j[(1, 0)],
        j.j[(1, 1)]
    ));
    for (i, l) in j.eigenvalues().iter().enumerate() {
        line(format!(
            "λ{} = {:+.4} {} {:.4}i   |λ{}| = {:.4}",
            i + 1,
            l.re,
            if l.im < 0.0 { '-' } else { '+' },
            l.im.abs(),
            i + 1,
            l.modulus()
        ));
    }
    line(if j.is_stable() {
        "stable: |λ_i(J)| < 1 for both eigenvalues".to_string()
    } else {
        "not stable: an eigenvalue has |λ| ≥ 1".to_string()
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_parse_as_two_numbers() {
        assert_eq!(parse_state("0.05,-0.5"), Ok([0.05, -0.5]));
        assert_eq!(parse_state(" 0.05 , -0.5 "), Ok([0.05, -0.5]));
        assert!(parse_state("0.05").is_err());
        assert!(parse_state("a,b").is_err());
        assert!(parse_state("NaN,0").is_err());
    }
}
