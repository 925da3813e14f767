//! `footfall-sim robustness`: the policies `learn` wrote, walked under worse sensing than they
//! learned with (issue #13): a coarser encoder, noise on the velocity, readings older than the
//! controller predicts for.
//!
//! Each `policy-<seed>.fflp` of a learning directory (the policy a board gets) walks once per
//! [`Variant`] from the initial step, without exploration or learning, up to the trial's step
//! limit, as `learn`'s policy check walks it; only the simulated sensors change. The table
//! counts the policies that still walk and writes `robustness.json` beside them.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context as _, bail};
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use super::learn::{self, CHECK_NOISE_SEED, LearnConfig, PolicyCheck, Summary};
use super::walk::Sensing;
use crate::robot::SensorConfig;

/// `footfall-sim robustness`.
#[derive(Debug, clap::Args)]
pub struct RobustnessArgs {
    /// A directory `learn` wrote: its summary.json and policy-<seed>.fflp.
    #[arg(long, value_name = "DIR", default_value = "out/learn")]
    pub from: PathBuf,
    /// Walks run at once [default: the available cores].
    #[arg(long)]
    pub threads: Option<usize>,
}

/// A way of reading the robot, relative to the sensing the policies learned with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Variant {
    /// What changes.
    pub name: String,
    /// The simulated sensors, their noise seeded with [`CHECK_NOISE_SEED`] as `learn`'s
    /// policy check seeds it: the first row is that check, walk for walk.
    pub sensors: SensorConfig,
}

/// The variants of `sensing`'s sensors, the unchanged one first.
pub fn variants(sensing: Sensing) -> Vec<Variant> {
    let base = sensing.sensors(CHECK_NOISE_SEED);
    let with = |name: &str, f: &dyn Fn(&mut SensorConfig)| {
        let mut sensors = base;
        f(&mut sensors);
        Variant {
            name: name.into(),
            sensors,
        }
    };
    vec![
        with("as learned", &|_| {}),
        with("12-bit encoder (4 096 counts/rev)", &|s| {
            s.encoder_counts_per_rev = Some(4_096)
        }),
        with("10-bit encoder (1 024 counts/rev)", &|s| {
            s.encoder_counts_per_rev = Some(1_024)
        }),
        with("velocity noise +0.05 rad/s", &|s| {
            s.velocity_noise_std_rad_s += 0.05
        }),
        with("velocity noise +0.2 rad/s", &|s| {
            s.velocity_noise_std_rad_s += 0.2
        }),
        with("+1 period of delay", &|s| s.delay_periods += 1),
        with("+2 periods of delay", &|s| s.delay_periods += 2),
        with("12-bit, +0.1 rad/s and +1 period", &|s| {
            *s = SensorConfig {
                encoder_counts_per_rev: Some(super::walk::NOISY_COUNTS_PER_REV),
                velocity_noise_std_rad_s: s.velocity_noise_std_rad_s
                    + super::walk::NOISY_VELOCITY_NOISE_RAD_S,
                delay_periods: s.delay_periods + super::walk::NOISY_DELAY_PERIODS,
                ..*s
            }
        }),
    ]
}

/// One variant over the policies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VariantResult {
    /// The variant.
    pub variant: Variant,
    /// Per policy, in seed order: its seed and its walk.
    pub walks: Vec<(u64, PolicyCheck)>,
    /// Policies that walked the trial's steps.
    pub walking: u32,
    /// Mean steps over the policies.
    pub mean_steps: f64,
}

/// `robustness.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Robustness {
    /// The sensing the policies learned with.
    pub learned_with: Sensing,
    /// The steps a walk must take.
    pub steps_per_trial: Option<u32>,
    /// Per variant.
    pub variants: Vec<VariantResult>,
}

/// Walks every policy of `dir` under every variant.
pub fn run(args: &RobustnessArgs) -> anyhow::Result<Robustness> {
    let (config, policies) = load(&args.from)?;
    let variants = variants(config.sensing);
    let jobs: Vec<(usize, usize)> = (0..variants.len())
        .flat_map(|v| (0..policies.len()).map(move |p| (v, p)))
        .collect();
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let bar = ProgressBar::new(jobs.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} walks, {elapsed}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix("robustness");
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<anyhow::Result<PolicyCheck>>>> =
        Mutex::new((0..jobs.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(v, p)) = jobs.get(i) else { break };
                    let (seed, policy) = &policies[p];
                    let check = PolicyCheck::read_with(&config, policy, variants[v].sensors)
                        .with_context(|| format!("policy of seed {seed}, {}", variants[v].name));
                    results.lock().expect("no worker panics holding the lock")[i] = Some(check);
                    bar.inc(1);
                }
            });
        }
    });
    bar.finish();
    let mut checks = results.into_inner().expect("workers joined").into_iter();
    let mut out = Vec::new();
    for variant in variants {
        let mut walks = Vec::new();
        for (seed, _) in &policies {
            let check = checks.next().flatten().expect("every job ran")?;
            walks.push((*seed, check));
        }
        let walking = walks.iter().filter(|(_, c)| c.walks).count() as u32;
        let mean_steps =
            walks.iter().map(|(_, c)| f64::from(c.steps)).sum::<f64>() / walks.len() as f64;
        out.push(VariantResult {
            variant,
            walks,
            walking,
            mean_steps,
        });
    }
    Ok(Robustness {
        learned_with: config.sensing,
        steps_per_trial: config.controller.gait.steps_per_trial,
        variants: out,
    })
}

// The configuration `dir`'s summary.json was learned with, and its policies by seed.
#[allow(clippy::type_complexity)]
fn load(
    dir: &Path,
) -> anyhow::Result<(
    LearnConfig,
    Vec<(u64, Box<footfall_firmware::learner::Policy>)>,
)> {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "reading {}: run `footfall-sim learn --out {}` first",
            path.display(),
            dir.display()
        )
    })?;
    let summary: Summary = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a summary `learn` wrote", path.display()))?;
    let config = LearnConfig {
        sensing: summary.settings.sensing,
        ..LearnConfig::default()
    };
    if summary.settings.config != config.identity() {
        bail!(
            "{} was learned with other settings than `learn`'s defaults with --sensing {:?} \
             (robot, slope, profile or trial limit): robustness walks the default configuration \
             only; learn again without those options",
            path.display(),
            config.sensing
        );
    }
    let mut policies = Vec::new();
    for seed in summary.seeds.iter().map(|s| s.seed) {
        let file = learn::board_policy_path(dir, seed);
        let blob = std::fs::read(&file).with_context(|| format!("reading {}", file.display()))?;
        let policy = learn::load_policy(&config, &blob)
            .with_context(|| format!("loading {}", file.display()))?;
        policies.push((seed, policy));
    }
    if policies.is_empty() {
        bail!("{} lists no seeds", path.display());
    }
    Ok((config, policies))
}

/// The table a person reads.
pub fn table(r: &Robustness) -> String {
    let n = r.variants.first().map_or(0, |v| v.walks.len());
    let mut out = format!(
        "policies learned with --sensing {:?}, each walked once per row ({} steps)\n",
        r.learned_with,
        r.steps_per_trial.map_or("no".into(), |s| s.to_string())
    );
    out.push_str(&format!(
        "{:<42} {:>9} {:>11}\n",
        "sensing", "walk", "mean steps"
    ));
    for v in &r.variants {
        out.push_str(&format!(
            "{:<42} {:>5}/{:<3} {:>11.1}\n",
            v.variant.name, v.walking, n, v.mean_steps
        ));
    }
    out
}

/// `footfall-sim robustness`: runs, prints the table, writes `robustness.json` in `--from`.
pub fn main(args: &RobustnessArgs) -> anyhow::Result<()> {
    let r = run(args)?;
    print!("{}", table(&r));
    let path = args.from.join("robustness.json");
    let json = serde_json::to_string_pretty(&r)? + "\n";
    learn::write_atomic(&path, json.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    println!("wrote {}", path.display());
    Ok(())
}
