//! `footfall-sim robustness`: the policies `learn` wrote, walked on robots other than the one
//! they learned on: a grid of sensing (a coarser encoder, noise on the velocity, readings older
//! than the controller predicts for) by plant (heavier or lighter links, a softer or harder
//! ground, less friction) by slope.
//!
//! Each `policy-<seed>.fflp` of a learning directory (the policy a board gets) walks once per
//! [`Cell`] from the initial step, without exploration or learning, up to the trial's step
//! limit, as `learn`'s policy check walks it ([`PolicyCheck::on`] with the cell's
//! [`Variation`]); the "as learned, nominal, 0°" cell is that check, walk for walk. The table
//! counts the policies that still walk per cell; `robustness.json` holds every walk, and
//! `robustness.svg` / `robustness.png` draw the counts as a heat map, all beside the policies.
//!
//! [`Grid::full`] is the default; [`Grid::short`] (`--short`, and [`short_form`], which `learn`
//! prints at its end) a few cells of it.
//!
//! `--shard K/N` walks part K (from 1) of N of the grid: the cells of index `c` (in
//! [`Grid::cells`]' order, from 0) with `c mod N = K − 1`, every policy on each, into
//! `robustness-K-of-N.json`; `footfall-sim merge --robustness` joins the parts
//! ([`shard::merge_parts`]) into the `robustness.json` one run of the whole grid writes.

mod shard;

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context as _, bail};
use footfall_firmware::learner::Policy;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

pub use shard::{merge_main, merge_parts, part_file_name};

use super::files::{self, board_policy_path};
use super::plots::{self, CountGrid};
use super::policy::load_policy;
use super::records::{CHECK_NOISE_SEED, LearnConfig, PolicyCheck, Summary};
use super::shards::ShardArg;
use super::walk::{NOISY_COUNTS_PER_REV, NOISY_DELAY_PERIODS, NOISY_VELOCITY_NOISE_RAD_S, Sensing};
use crate::envelope::Variation;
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
    /// A small grid for a quick look: sensing as learned, 12-bit, +0.2 rad/s and +1 period, on
    /// the nominal, 20 % heavier and 20 % lighter robot, on 0° and 3° (24 cells, not 144).
    #[arg(long)]
    pub short: bool,
    /// Walk part K (from 1) of N of the grid, for a cluster: the cells of index c (sensing-major,
    /// then plant, then slope, from 0) with c mod N = K − 1, every policy on each. Written to
    /// robustness-K-of-N.json, without table or heat map; `footfall-sim merge --robustness`
    /// joins the N parts into the robustness.json and heat map of one run, bit for bit.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<ShardArg>,
    /// The directory to write robustness.json and the heat map (or a part's
    /// robustness-K-of-N.json) to [default: --from].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// The learning directory's policies, by seed.
pub type Policies = Vec<(u64, Box<Policy>)>;

/// The robots the policies walk on: every sensing variant on every plant variant on every
/// slope. A variant changes only its own fields of [`Variation::NOMINAL`].
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// Ways of reading the robot relative to the sensing the policies learned with (only
    /// [`Variation`]'s sensing fields count), the unchanged one first.
    pub sensing: Vec<(String, Variation)>,
    /// Bodies and grounds (only [`Variation`]'s plant fields count, slope aside), the nominal
    /// one first.
    pub plants: Vec<(String, Variation)>,
    /// Slopes added to the learned one, degrees, positive downhill.
    pub slopes_deg: Vec<f64>,
}

/// The sensing variants: as learned; a 12-bit and a 10-bit encoder; velocity noise +0.05 and
/// +0.2 rad/s; one and two periods of delay more; and `--sensing noisy`'s three at once.
pub fn sensing_variants() -> Vec<(String, Variation)> {
    let with = |name: &str, v: Variation| (name.to_string(), v);
    let n = Variation::NOMINAL;
    vec![
        with("as learned", n),
        with(
            "12-bit encoder (4 096 counts/rev)",
            Variation {
                encoder_bits: Some(12),
                ..n
            },
        ),
        with(
            "10-bit encoder (1 024 counts/rev)",
            Variation {
                encoder_bits: Some(10),
                ..n
            },
        ),
        with(
            "velocity noise +0.05 rad/s",
            Variation {
                velocity_noise_rad_s: 0.05,
                ..n
            },
        ),
        with(
            "velocity noise +0.2 rad/s",
            Variation {
                velocity_noise_rad_s: 0.2,
                ..n
            },
        ),
        with(
            "+1 period of delay",
            Variation {
                extra_delay_periods: 1,
                ..n
            },
        ),
        with(
            "+2 periods of delay",
            Variation {
                extra_delay_periods: 2,
                ..n
            },
        ),
        with(
            "12-bit, +0.1 rad/s and +1 period",
            Variation {
                encoder_bits: Some(NOISY_COUNTS_PER_REV.trailing_zeros()),
                velocity_noise_rad_s: NOISY_VELOCITY_NOISE_RAD_S,
                extra_delay_periods: NOISY_DELAY_PERIODS,
                ..n
            },
        ),
    ]
}

/// The plant variants: nominal; every link's mass (and inertia) +20 % and −20 %; the ground's
/// stiffness and damping −50 % and +50 %; friction −50 %.
pub fn plant_variants() -> Vec<(String, Variation)> {
    let with = |name: &str, v: Variation| (name.to_string(), v);
    let n = Variation::NOMINAL;
    let ground = |scale| Variation {
        ground_stiffness_scale: scale,
        ground_damping_scale: scale,
        ..n
    };
    vec![
        with("nominal", n),
        with(
            "mass +20 %",
            Variation {
                mass_scale: [1.2; 3],
                ..n
            },
        ),
        with(
            "mass −20 %",
            Variation {
                mass_scale: [0.8; 3],
                ..n
            },
        ),
        with("ground −50 %", ground(0.5)),
        with("ground +50 %", ground(1.5)),
        with(
            "friction −50 %",
            Variation {
                friction_scale: 0.5,
                ..n
            },
        ),
    ]
}

impl Grid {
    /// Every sensing variant × every plant variant × 0°, 1° and 3°: 144 cells.
    pub fn full() -> Grid {
        Grid {
            sensing: sensing_variants(),
            plants: plant_variants(),
            slopes_deg: vec![0.0, 1.0, 3.0],
        }
    }

    /// Sensing as learned, 12-bit, +0.2 rad/s, +1 period × nominal, mass +20 %, mass −20 % ×
    /// 0° and 3°: 24 cells.
    pub fn short() -> Grid {
        let pick = |all: Vec<(String, Variation)>, names: &[&str]| -> Vec<(String, Variation)> {
            names
                .iter()
                .map(|name| {
                    all.iter()
                        .find(|(n, _)| n.starts_with(name))
                        .cloned()
                        .expect("a listed variant")
                })
                .collect()
        };
        Grid {
            sensing: pick(
                sensing_variants(),
                &[
                    "as learned",
                    "12-bit encoder",
                    "velocity noise +0.2",
                    "+1 period",
                ],
            ),
            plants: pick(plant_variants(), &["nominal", "mass +20", "mass −20"]),
            slopes_deg: vec![0.0, 3.0],
        }
    }

    /// The cells' variations, sensing-major, then plant, then slope (the order of
    /// [`Robustness::cells`]).
    pub fn cells(&self) -> Vec<(String, String, f64, Variation)> {
        let mut out = Vec::new();
        for (sensing_name, sensing) in &self.sensing {
            for (plant_name, plant) in &self.plants {
                for &slope_deg in &self.slopes_deg {
                    out.push((
                        sensing_name.clone(),
                        plant_name.clone(),
                        slope_deg,
                        combine(sensing, plant, slope_deg),
                    ));
                }
            }
        }
        out
    }
}

// The sensing fields of `sensing`, the plant fields of `plant`, on `slope_deg`.
fn combine(sensing: &Variation, plant: &Variation, slope_deg: f64) -> Variation {
    Variation {
        encoder_bits: sensing.encoder_bits,
        velocity_noise_rad_s: sensing.velocity_noise_rad_s,
        extra_delay_periods: sensing.extra_delay_periods,
        pll_bandwidth_rad_s: sensing.pll_bandwidth_rad_s,
        mass_scale: plant.mass_scale,
        ground_stiffness_scale: plant.ground_stiffness_scale,
        ground_damping_scale: plant.ground_damping_scale,
        friction_scale: plant.friction_scale,
        slope_deg,
    }
}

/// One robot of the grid, walked by every policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// The sensing variant's name (the row).
    pub sensing: String,
    /// The plant variant's name.
    pub plant: String,
    /// The slope added to the learned one, degrees, positive downhill.
    pub slope_deg: f64,
    /// The robot: [`PolicyCheck::on`] walks it, its sensors from the learned sensing's with
    /// noise seeded by [`CHECK_NOISE_SEED`].
    pub variation: Variation,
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
    /// Its simulated sensors, which each cell's sensing varies.
    pub learned_sensors: SensorConfig,
    /// The learned slope, degrees (each cell's adds to it).
    pub learned_slope_deg: f64,
    /// The steps a walk must take.
    pub steps_per_trial: Option<u32>,
    /// The policies' seeds.
    pub seeds: Vec<u64>,
    /// The rows: the sensing variants' names.
    pub sensing: Vec<String>,
    /// The plant variants' names.
    pub plants: Vec<String>,
    /// The slopes, degrees.
    pub slopes_deg: Vec<f64>,
    /// Every cell, sensing-major, then plant, then slope; of a part, its cells only.
    pub cells: Vec<Cell>,
    /// Which part of the grid this is (`robustness --shard K/N`); absent for the whole grid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<RobustnessShard>,
}

/// `robustness --shard K/N`: the part of a grid's cells a `robustness-K-of-N.json` holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RobustnessShard {
    /// K, from 1: the cells of index c with c mod N = K − 1.
    pub index: u32,
    /// N, the number of parts.
    pub count: u32,
}

impl RobustnessShard {
    /// Whether the cell of index `c` (in [`Grid::cells`]' order) is of this part.
    pub fn has(&self, c: usize) -> bool {
        c % self.count as usize == self.index as usize - 1
    }
}

/// A cell's policies walking and mean steps, from its walks.
pub fn tally(walks: &[(u64, PolicyCheck)]) -> (u32, f64) {
    let walking = walks.iter().filter(|(_, c)| c.walks).count() as u32;
    let mean_steps =
        walks.iter().map(|(_, c)| f64::from(c.steps)).sum::<f64>() / walks.len().max(1) as f64;
    (walking, mean_steps)
}

impl Robustness {
    /// The cell of sensing `row`, plant `plant` and slope `slope` (indices).
    pub fn cell(&self, row: usize, plant: usize, slope: usize) -> &Cell {
        &self.cells[(row * self.plants.len() + plant) * self.slopes_deg.len() + slope]
    }

    /// The fewest policies walking, the fewest mean steps among those; the first of equals.
    pub fn worst(&self) -> Option<&Cell> {
        self.cells.iter().reduce(|worst, c| {
            if (c.walking, c.mean_steps) < (worst.walking, worst.mean_steps) {
                c
            } else {
                worst
            }
        })
    }
}

/// Walks every policy of `dir` on every robot of the grid (`--short`'s or the full one).
pub fn run(args: &RobustnessArgs) -> anyhow::Result<Robustness> {
    let (config, policies) = load(&args.from)?;
    let grid = if args.short {
        Grid::short()
    } else {
        Grid::full()
    };
    let Some(arg) = args.shard else {
        return walk_grid(&config, &policies, &grid, args.threads);
    };
    let cells = grid.cells().len();
    if arg.count as usize > cells {
        bail!(
            "--shard {}/{}: the grid has {cells} cells, so at most {cells} parts; ask for --shard K/{cells} or fewer",
            arg.index,
            arg.count
        );
    }
    let shard = RobustnessShard {
        index: arg.index,
        count: arg.count,
    };
    walk_cells(&config, &policies, &grid, Some(shard), args.threads)
}

/// Walks each of `policies` (learned with `config`) on every cell of `grid`, `threads` walks at
/// once [default: the available cores], with a progress bar on stderr.
pub fn walk_grid(
    config: &LearnConfig,
    policies: &[(u64, Box<Policy>)],
    grid: &Grid,
    threads: Option<usize>,
) -> anyhow::Result<Robustness> {
    walk_cells(config, policies, grid, None, threads)
}

/// [`walk_grid`] of the cells of `shard` only (every cell without one).
pub fn walk_cells(
    config: &LearnConfig,
    policies: &[(u64, Box<Policy>)],
    grid: &Grid,
    shard: Option<RobustnessShard>,
    threads: Option<usize>,
) -> anyhow::Result<Robustness> {
    let cells: Vec<_> = grid
        .cells()
        .into_iter()
        .enumerate()
        .filter(|(c, _)| shard.is_none_or(|s| s.has(*c)))
        .map(|(_, cell)| cell)
        .collect();
    let jobs: Vec<(usize, usize)> = (0..cells.len())
        .flat_map(|c| (0..policies.len()).map(move |p| (c, p)))
        .collect();
    let threads = threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .clamp(1, jobs.len().max(1));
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
                    let Some(&(c, p)) = jobs.get(i) else { break };
                    let (seed, policy) = &policies[p];
                    let (sensing, plant, slope, variation) = &cells[c];
                    let check = PolicyCheck::on(config, policy, variation).with_context(|| {
                        format!("policy of seed {seed}, {sensing}, {plant}, {slope}°")
                    });
                    results.lock().expect("no worker panics holding the lock")[i] = Some(check);
                    bar.inc(1);
                }
            });
        }
    });
    bar.finish_and_clear();
    let mut checks = results.into_inner().expect("workers joined").into_iter();
    let mut out = Vec::new();
    for (sensing, plant, slope_deg, variation) in cells {
        let mut walks = Vec::new();
        for (seed, _) in policies {
            let check = checks.next().flatten().expect("every job ran")?;
            walks.push((*seed, check));
        }
        let (walking, mean_steps) = tally(&walks);
        out.push(Cell {
            sensing,
            plant,
            slope_deg,
            variation,
            walks,
            walking,
            mean_steps,
        });
    }
    Ok(Robustness {
        learned_with: config.sensing,
        learned_sensors: config.sensing.sensors(CHECK_NOISE_SEED),
        learned_slope_deg: config.slope_rad.to_degrees(),
        steps_per_trial: config.controller.gait.steps_per_trial,
        seeds: policies.iter().map(|(s, _)| *s).collect(),
        sensing: grid.sensing.iter().map(|(n, _)| n.clone()).collect(),
        plants: grid.plants.iter().map(|(n, _)| n.clone()).collect(),
        slopes_deg: grid.slopes_deg.clone(),
        cells: out,
        shard,
    })
}

/// The configuration `dir`'s summary.json was learned with, and its policies by seed; refused
/// unless it is `learn`'s default configuration with the summary's `--sensing`.
pub fn load(dir: &Path) -> anyhow::Result<(LearnConfig, Policies)> {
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
    let config = LearnConfig::of_settings(&summary.settings);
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
        let file = board_policy_path(dir, seed);
        let blob = std::fs::read(&file).with_context(|| format!("reading {}", file.display()))?;
        let policy =
            load_policy(&config, &blob).with_context(|| format!("loading {}", file.display()))?;
        policies.push((seed, policy));
    }
    if policies.is_empty() {
        bail!("{} lists no seeds", path.display());
    }
    Ok((config, policies))
}

// `--sensing`'s value for `sensing`: "bus", "noisy", "ideal".
fn sensing_arg(sensing: Sensing) -> String {
    format!("{sensing:?}").to_lowercase()
}

// "0°", "1°", "-0.5°".
fn degrees(slope_deg: f64) -> String {
    format!("{slope_deg}°")
}

/// The table a person reads: a row per sensing variant, a column per plant and slope, each
/// entry the policies walking of all; a line on the worst cell.
pub fn table(r: &Robustness) -> String {
    let n = r.seeds.len();
    let entry = (format!("{n}/{n}").chars().count() + 1).max(5);
    let slopes = r.slopes_deg.len();
    let group = r
        .plants
        .iter()
        .map(|p| p.chars().count())
        .max()
        .unwrap_or(0)
        .max(slopes * entry);
    let label = r
        .sensing
        .iter()
        .map(|s| s.chars().count())
        .max()
        .unwrap_or(0)
        .max("sensing".len());
    let mut out = format!(
        "policies walking {} steps, of {n} learned with --sensing {}\n\
         (mass: every link's; ground: stiffness and damping; slope: downhill, added to the \
         learned {})\n",
        r.steps_per_trial
            .map_or("unlimited".into(), |s| s.to_string()),
        sensing_arg(r.learned_with),
        degrees(r.learned_slope_deg),
    );
    out.push_str(&format!("{:label$}", ""));
    for plant in &r.plants {
        out.push_str(&format!("  {plant:^group$}"));
    }
    out.push('\n');
    out.push_str(&format!("{:<label$}", "sensing"));
    for _ in &r.plants {
        let slopes: String = r
            .slopes_deg
            .iter()
            .map(|s| format!("{:>entry$}", degrees(*s)))
            .collect();
        out.push_str(&format!("  {slopes:>group$}"));
    }
    out.push('\n');
    for (row, name) in r.sensing.iter().enumerate() {
        out.push_str(&format!("{name:<label$}"));
        for plant in 0..r.plants.len() {
            let entries: String = (0..slopes)
                .map(|slope| {
                    let c = r.cell(row, plant, slope);
                    format!("{:>entry$}", format!("{}/{n}", c.walking))
                })
                .collect();
            out.push_str(&format!("  {entries:>group$}"));
        }
        out.push('\n');
    }
    if let Some(w) = r.worst() {
        let equals = r
            .cells
            .iter()
            .filter(|c| c.walking == w.walking)
            .count()
            .saturating_sub(1);
        out.push_str(&format!(
            "worst cell: {}, {}, {}: {}/{n} walking, {:.1} steps on average{}\n",
            w.sensing,
            w.plant,
            degrees(w.slope_deg),
            w.walking,
            w.mean_steps,
            if equals > 0 {
                format!(" ({equals} other cells with {}/{n})", w.walking)
            } else {
                String::new()
            }
        ));
    }
    out
}

/// The heat map of `r`: rows sensing, columns plant by slope, each cell coloured by the
/// fraction of policies walking and labelled with their count.
pub fn heat_map(r: &Robustness) -> CountGrid {
    let counts = (0..r.sensing.len())
        .map(|row| {
            (0..r.plants.len())
                .flat_map(|plant| {
                    (0..r.slopes_deg.len()).map(move |slope| r.cell(row, plant, slope).walking)
                })
                .collect()
        })
        .collect();
    CountGrid {
        title: format!(
            "Policies walking {} steps, of {} learned with --sensing {}",
            r.steps_per_trial.map_or("on".into(), |s| s.to_string()),
            r.seeds.len(),
            sensing_arg(r.learned_with)
        ),
        row_title: "sensing".into(),
        rows: r.sensing.clone(),
        column_title: "plant (mass: every link's; ground: stiffness and damping), slope downhill"
            .into(),
        groups: r.plants.clone(),
        columns: r.slopes_deg.iter().map(|s| degrees(*s)).collect(),
        counts,
        total: r.seeds.len() as u32,
    }
}

/// Writes `robustness.json`, `robustness.svg` and `robustness.png` into `dir`; returns their
/// paths.
pub fn write(r: &Robustness, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let path = dir.join("robustness.json");
    let json = serde_json::to_string_pretty(r)? + "\n";
    files::write_atomic(&path, json.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    let mut written = vec![path];
    written.extend(plots::save_count_grid(
        &heat_map(r),
        &dir.join("robustness"),
    )?);
    Ok(written)
}

/// The [`Grid::short`] table of the policies in `dir` (a directory `learn` wrote), walked
/// `threads` at once: what `learn` prints at its end. Writes nothing.
pub fn short_form(dir: &Path, threads: Option<usize>) -> anyhow::Result<String> {
    let (config, policies) = load(dir)?;
    short_form_of(&config, &policies, threads)
}

/// [`short_form`] of policies already loaded, learned with `config`.
pub fn short_form_of(
    config: &LearnConfig,
    policies: &[(u64, Box<Policy>)],
    threads: Option<usize>,
) -> anyhow::Result<String> {
    Ok(table(&walk_grid(
        config,
        policies,
        &Grid::short(),
        threads,
    )?))
}

/// `footfall-sim robustness`: runs, prints the table, writes `robustness.json` and the heat
/// map in `--out` (default `--from`); with `--shard K/N`, writes `robustness-K-of-N.json` only.
pub fn main(args: &RobustnessArgs) -> anyhow::Result<()> {
    let r = run(args)?;
    let out = args.out.as_deref().unwrap_or(&args.from);
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    if let Some(shard) = r.shard {
        let path = out.join(part_file_name(shard));
        let json = serde_json::to_string_pretty(&r)? + "\n";
        files::write_atomic(&path, json.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
        println!(
            "part {}/{}: {} cells of {}, {} policies on each",
            shard.index,
            shard.count,
            r.cells.len(),
            r.sensing.len() * r.plants.len() * r.slopes_deg.len(),
            r.seeds.len()
        );
        println!("wrote {}", path.display());
        return Ok(());
    }
    print!("{}", table(&r));
    for path in write(&r, out)? {
        println!("wrote {}", path.display());
    }
    Ok(())
}

#[cfg(test)]
// The factors compared are set, not computed, and the distances whole millimetres: exact.
#[allow(clippy::float_cmp)]
mod tests {
    use super::*;

    // A policy `learn` wrote that walks 50 steps (the board's default), and the policy that
    // has learned nothing (A = 0), which falls within a few steps.
    fn policies(config: &LearnConfig) -> Policies {
        let blob = include_bytes!("../../../firmware/boards/nucleo-f446re/policy/default.fflp");
        let untrained = Policy::new(config.learner.state_grid).expect("the learner's grid");
        vec![
            (1, load_policy(config, blob).expect("the board's policy")),
            (2, Box::new(untrained)),
        ]
    }

    // As learned and the 10-bit encoder, on the nominal and the 20 % heavier robot, level.
    fn tiny_grid() -> Grid {
        let full = Grid::full();
        Grid {
            sensing: vec![full.sensing[0].clone(), full.sensing[2].clone()],
            plants: vec![full.plants[0].clone(), full.plants[1].clone()],
            slopes_deg: vec![0.0],
        }
    }

    #[test]
    fn the_grids_hold_every_combination_and_the_combined_sensing_is_noisys() {
        let full = Grid::full();
        assert_eq!(
            (full.sensing.len(), full.plants.len(), full.slopes_deg.len()),
            (8, 6, 3)
        );
        let cells = full.cells();
        assert_eq!(cells.len(), 144);
        assert_eq!(cells[0].3, Variation::NOMINAL);
        // Sensing-major: the last cell is the combined sensing, friction −50 %, 3°.
        let (s, p, slope, v) = &cells[143];
        assert_eq!(
            (s.as_str(), p.as_str(), *slope),
            ("12-bit, +0.1 rad/s and +1 period", "friction −50 %", 3.0)
        );
        assert_eq!(v.friction_scale, 0.5);
        assert_eq!(v.mass_scale, [1.0; 3]);
        assert_eq!(v.encoder_bits, Some(12));
        // Read from the bus's drives, the combined variant is `--sensing noisy`.
        let bus = Sensing::Bus.sensors(CHECK_NOISE_SEED);
        assert_eq!(v.sensors(bus), Sensing::Noisy.sensors(CHECK_NOISE_SEED));
        let short = Grid::short();
        let names =
            |v: &[(String, Variation)]| v.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>();
        assert_eq!(
            names(&short.sensing),
            [
                "as learned",
                "12-bit encoder (4 096 counts/rev)",
                "velocity noise +0.2 rad/s",
                "+1 period of delay"
            ]
        );
        assert_eq!(
            names(&short.plants),
            ["nominal", "mass +20 %", "mass −20 %"]
        );
        assert_eq!(short.slopes_deg, [0.0, 3.0]);
        assert_eq!(short.cells().len(), 24);
    }

    // One walk of the grid checks (a) its first cell against `learn`'s own policy check, (b)
    // that a plant variation reaches the simulation, (c) that the table, the heat map and the
    // JSON hold the same counts.
    #[test]
    fn the_grid_repeats_learns_check_varies_the_plant_and_reports_its_counts_everywhere() {
        let config = LearnConfig::default();
        let policies = policies(&config);
        let r = walk_grid(&config, &policies, &tiny_grid(), Some(2)).unwrap();
        assert_eq!(r.cells.len(), 4);
        assert_eq!(r.seeds, [1, 2]);

        // (a) As learned, nominal, 0°: `PolicyCheck::of`, walk for walk.
        let first = r.cell(0, 0, 0);
        assert_eq!(first.variation, Variation::NOMINAL);
        for ((seed, check), (_, policy)) in first.walks.iter().zip(&policies) {
            let reference = PolicyCheck::of(&config, policy).unwrap();
            assert_eq!(*check, reference, "seed {seed}");
        }
        assert!(
            first.walks[0].1.walks,
            "the board's policy walks as learned"
        );
        assert!(!first.walks[1].1.walks, "the untrained policy falls");
        assert_eq!(first.walking, 1);

        // (b) Links 20 % heavier: the same policies walk otherwise.
        let heavier = r.cell(0, 1, 0);
        assert_eq!(heavier.variation.mass_scale, [1.2; 3]);
        assert!(
            first
                .walks
                .iter()
                .zip(&heavier.walks)
                .any(|((_, a), (_, b))| a.steps != b.steps || a.distance_m != b.distance_m),
            "nominal {:?}, heavier {:?}",
            first.walks,
            heavier.walks
        );

        // (c) The table's entries, the heat map's counts and the JSON's cells agree.
        let text = table(&r);
        let rows: Vec<&str> = text.lines().skip(4).take(r.sensing.len()).collect();
        for (i, (line, name)) in rows.iter().zip(&r.sensing).enumerate() {
            let entries: Vec<String> = line
                .strip_prefix(name.as_str())
                .unwrap_or_else(|| panic!("row {i} `{line}` starts with {name}"))
                .split_whitespace()
                .map(String::from)
                .collect();
            let expected: Vec<String> = (0..r.plants.len())
                .map(|p| format!("{}/2", r.cell(i, p, 0).walking))
                .collect();
            assert_eq!(entries, expected, "{text}");
        }
        assert!(text.contains("worst cell: "), "{text}");
        let map = heat_map(&r);
        assert_eq!(map.rows, r.sensing);
        assert_eq!(map.groups, r.plants);
        assert_eq!(map.columns, ["0°"]);
        assert_eq!(map.total, 2);
        for (i, row) in map.counts.iter().enumerate() {
            let cells: Vec<u32> = (0..r.plants.len())
                .map(|p| r.cell(i, p, 0).walking)
                .collect();
            assert_eq!(*row, cells);
        }

        let dir = tempfile::tempdir().unwrap();
        let written = write(&r, dir.path()).unwrap();
        assert_eq!(written.len(), 3);
        let json: Robustness =
            serde_json::from_slice(&std::fs::read(dir.path().join("robustness.json")).unwrap())
                .unwrap();
        assert_eq!(json, r);
        for cell in &json.cells {
            let walking = cell.walks.iter().filter(|(_, c)| c.walks).count() as u32;
            assert_eq!(cell.walking, walking);
        }
        // Every cell's count is written in the picture.
        let svg = std::fs::read_to_string(dir.path().join("robustness.svg")).unwrap();
        // (plotters writes each text on a line of its own, in row-major order.)
        let labels: Vec<&str> = svg
            .lines()
            .map(str::trim)
            .filter(|l| l.ends_with("/2") && l[..l.len() - 2].parse::<u32>().is_ok())
            .collect();
        let counts: Vec<String> = r.cells.iter().map(|c| format!("{}/2", c.walking)).collect();
        assert_eq!(labels, counts, "one count per cell in the SVG, row by row");
        // A PNG of the size the grid asks for.
        let png = std::fs::read(dir.path().join("robustness.png")).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
        assert_eq!((be(&png[16..20]), be(&png[20..24])), map.size_px());
    }

    // What `learn` prints at its end: the short grid's table, four rows of six entries.
    #[test]
    fn the_short_form_is_the_short_grids_table() {
        let config = LearnConfig::default();
        let policies = policies(&config);
        let text = short_form_of(&config, &policies, Some(2)).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2 + 2 + 4 + 1, "{text}");
        assert!(lines[4].starts_with("as learned"), "{text}");
        let entries: Vec<&str> = lines[4..8]
            .iter()
            .flat_map(|l| l.split_whitespace().filter(|w| w.ends_with("/2")))
            .collect();
        assert_eq!(entries.len(), 24, "{text}");
        // The board's policy walks as learned on the nominal level robot; A = 0 does not.
        assert_eq!(entries[0], "1/2", "{text}");
        assert!(lines[8].starts_with("worst cell: "), "{text}");
    }
}
