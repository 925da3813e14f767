//! `footfall-sim estimation`: how well the controller's state estimate follows the simulator's
//! true state, per way of reading the robot and per estimator.
//!
//! Each policy of a `learn` directory walks once per sensing variant and estimator, as
//! `learn`'s policy check walks it (from the initial step, no exploration, up to the trial's
//! step limit); at every tick the estimate the servo and the Poincaré section used is compared
//! with the true joint state of that tick. The table gives the RMS errors over the present
//! joints and the walking ticks, the age the estimator settled on, and the steps walked.

use std::path::PathBuf;

use anyhow::Context as _;
use footfall_firmware::estimator::{Estimation, EstimatorConfig};
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use super::files::write_atomic;
use super::policy::walk_policy_observed;
use super::records::{LearnConfig, LearnError};
use crate::envelope::Variation;

/// `footfall-sim estimation`.
#[derive(Debug, clap::Args)]
pub struct EstimationArgs {
    /// A directory `learn` wrote: its summary.json and policy-<seed>.fflp.
    #[arg(long, value_name = "DIR", default_value = "out/learn")]
    pub from: PathBuf,
    /// Walk the policies of the first N seeds only.
    #[arg(long, value_name = "N")]
    pub seeds: Option<usize>,
}

/// The sensing variants the estimate is measured under: the robustness grid's, and the drive's
/// velocity loop slower and faster than Footfall's 1000 rad/s.
pub fn sensing_variants() -> Vec<(String, Variation)> {
    let mut variants = super::robustness::sensing_variants();
    for bw in [500.0, 2000.0] {
        variants.push((
            format!("velocity loop {bw} rad/s"),
            Variation {
                pll_bandwidth_rad_s: Some(bw),
                ..Variation::NOMINAL
            },
        ));
    }
    variants
}

/// The estimators compared.
pub fn estimators() -> Vec<(String, EstimatorConfig)> {
    vec![
        (
            "extrapolated readings".into(),
            EstimatorConfig::extrapolate(),
        ),
        (
            "Kalman, age assumed".into(),
            EstimatorConfig {
                max_extra_periods: 0,
                ..EstimatorConfig::kalman()
            },
        ),
        ("Kalman, age estimated".into(), EstimatorConfig::kalman()),
    ]
}

/// One walk's errors.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Errors {
    /// RMS angle error, mrad.
    pub angle_mrad: f64,
    /// RMS velocity error, rad/s.
    pub velocity_rad_s: f64,
    /// The extra periods of age the estimator settled on.
    pub extra_periods: u8,
    /// Steps walked.
    pub steps: u32,
    /// Whether it walked the trial's steps.
    pub walks: bool,
}

/// One row: a sensing variant and an estimator over the policies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// The sensing variant.
    pub sensing: String,
    /// The estimator.
    pub estimator: String,
    /// Per policy, in seed order.
    pub walks: Vec<Errors>,
}

impl Row {
    /// Mean RMS angle error over the walks, mrad.
    pub fn angle_mrad(&self) -> f64 {
        mean(self.walks.iter().map(|w| w.angle_mrad))
    }
    /// Mean RMS velocity error over the walks, rad/s.
    pub fn velocity_rad_s(&self) -> f64 {
        mean(self.walks.iter().map(|w| w.velocity_rad_s))
    }
    /// The most common age found.
    pub fn extra_periods(&self) -> u8 {
        let mut counts = [0usize; 256];
        for w in &self.walks {
            counts[usize::from(w.extra_periods)] += 1;
        }
        (0..=255u8)
            .max_by_key(|&p| counts[usize::from(p)])
            .unwrap_or(0)
    }
    /// Walks that reached the step limit.
    pub fn walking(&self) -> usize {
        self.walks.iter().filter(|w| w.walks).count()
    }
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { 0.0 } else { sum / n as f64 }
}

/// Walks `policy` on the robot `variation` makes, with `estimator`, and measures the estimate.
pub fn measure(
    config: &LearnConfig,
    policy: &footfall_firmware::learner::Policy,
    variation: &Variation,
    estimator: EstimatorConfig,
) -> Result<Errors, LearnError> {
    let mut controller = config.controller;
    controller.estimator = estimator;
    let topology = controller.topology;
    let (mut sq_angle, mut sq_velocity, mut n) = (0.0f64, 0.0f64, 0usize);
    let (record, c) = walk_policy_observed(
        config,
        controller,
        policy,
        config.max_trial_duration_s,
        variation,
        |view| {
            for joint in footfall_hal::types::Joint::ALL {
                if !topology.has(joint) {
                    continue;
                }
                let i = joint.index();
                let (e, t) = (view.estimate_at_tick[i], view.truth_at_tick[i]);
                sq_angle += f64::from(e.angle_rad - t.angle_rad).powi(2);
                sq_velocity += f64::from(e.velocity_rad_s - t.velocity_rad_s).powi(2);
                n += 1;
            }
        },
    )?;
    let n = n.max(1) as f64;
    Ok(Errors {
        angle_mrad: (sq_angle / n).sqrt() * 1e3,
        velocity_rad_s: (sq_velocity / n).sqrt(),
        extra_periods: if estimator.estimation == Estimation::Kalman {
            c.estimator().extra_periods()
        } else {
            0
        },
        steps: record.steps,
        walks: record.outcome == Some(footfall_firmware::controller::Outcome::Success),
    })
}

/// Every sensing variant × estimator over the policies of `args.from`.
pub fn run(args: &EstimationArgs) -> anyhow::Result<Vec<Row>> {
    let (config, mut policies) = super::robustness::load(&args.from)?;
    policies.truncate(args.seeds.unwrap_or(usize::MAX));
    let sensing = sensing_variants();
    let estimators = estimators();
    let bar = ProgressBar::new((sensing.len() * estimators.len() * policies.len()) as u64);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} walks, {elapsed}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix("estimation");
    let mut jobs = Vec::new();
    for (s, (_, variation)) in sensing.iter().enumerate() {
        for (e, (_, estimator)) in estimators.iter().enumerate() {
            jobs.push((s, e, *variation, *estimator));
        }
    }
    let rows: Vec<anyhow::Result<Row>> = std::thread::scope(|scope| {
        let handles: Vec<_> = jobs
            .chunks(jobs.len().div_ceil(2).max(1))
            .map(|chunk| {
                let (config, policies, sensing, estimators, bar) =
                    (&config, &policies, &sensing, &estimators, &bar);
                scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|&(s, e, variation, estimator)| {
                            let mut walks = Vec::new();
                            for (_, policy) in policies {
                                walks.push(measure(config, policy, &variation, estimator)?);
                                bar.inc(1);
                            }
                            Ok(Row {
                                sensing: sensing[s].0.clone(),
                                estimator: estimators[e].0.clone(),
                                walks,
                            })
                        })
                        .collect::<Vec<anyhow::Result<Row>>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("no worker panics"))
            .collect()
    });
    bar.finish_and_clear();
    rows.into_iter().collect()
}

/// The table a person reads (Markdown).
pub fn table(rows: &[Row], policies: usize) -> String {
    let mut out = format!(
        "| sensing | estimator | angle RMS, mrad | velocity RMS, rad/s | age found, periods | walk ({policies}) |\n\
         | --- | --- | ---: | ---: | ---: | ---: |\n"
    );
    for r in rows {
        out.push_str(&format!(
            "| {} | {} | {:.2} | {:.3} | {} | {}/{} |\n",
            r.sensing,
            r.estimator,
            r.angle_mrad(),
            r.velocity_rad_s(),
            r.extra_periods(),
            r.walking(),
            r.walks.len()
        ));
    }
    out
}

/// `footfall-sim estimation`: measures, prints the table, writes `estimation.json` in `--from`.
pub fn main(args: &EstimationArgs) -> anyhow::Result<()> {
    let rows = run(args)?;
    let policies = rows.first().map_or(0, |r| r.walks.len());
    print!("{}", table(&rows, policies));
    let path = args.from.join("estimation.json");
    let json = serde_json::to_string_pretty(&rows)? + "\n";
    write_atomic(&path, json.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    println!("wrote {}", path.display());
    Ok(())
}
