//! `footfall-sim merge`: the parts of a sweep learned by `learn --shard K/N`, joined into the
//! directory one `learn` of every seed writes.
//!
//! The merged `summary.json` is the [`Summary`] of the parts' seeds, in increasing order, with
//! the aggregate over all of them ([`aggregate`]): field for field what one run of the whole
//! sweep writes, but for the fields of the run rather than of the seeds: `wall_time.total_s`
//! is the longest part's (the sweep's wall time when the parts ran at once), each seed's
//! `wall_time.seeds` entry is its part's, and the parts' `shard` is not written. The per-seed
//! files are copied as they are: `learner-<seed>.bin`, `policy-<seed>.fflp`,
//! `trials-<seed>.json`, the figures `*-seed<seed>.{svg,png}` and the trial logs
//! `trial-<seed>-<trial>.mcap`, with `envelope.toml`. The figures over every seed (Fig. 10,
//! Fig. 13) need each seed's learned models in memory and are not drawn by `merge`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::experiments::shards::first_difference;
use anyhow::Context as _;

use super::*;

/// `footfall-sim merge`: the parts of a sweep (`learn --shard K/N`) joined into one directory;
/// with `--robustness`, the parts of a robustness grid (`robustness --shard K/N`).
#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// The parts' output directories (each `learn --shard K/N --out DIR`), in any order; with
    /// --robustness, the parts' robustness-K-of-N.json files or directories holding them.
    #[arg(required = true, value_name = "DIR")]
    pub dirs: Vec<PathBuf>,
    /// The directory to write the joined summary.json and the seeds' files to (with
    /// --robustness, robustness.json and the heat map); it must not hold that JSON already.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Join the parts of `robustness --shard K/N` instead: into the robustness.json and heat
    /// map (robustness.svg, .png) one `robustness` of the whole grid writes, each cell's counts
    /// recounted from its walks. Parts of different grids or policies are refused, the field
    /// named; a part twice or missing is named.
    #[arg(long)]
    pub robustness: bool,
}

/// Runs `footfall-sim merge`.
pub fn merge(args: &MergeArgs) -> anyhow::Result<()> {
    if args.robustness {
        return crate::experiments::robustness::merge_main(&args.dirs, &args.out);
    }
    let mut parts = Vec::new();
    for dir in &args.dirs {
        let path = dir.join("summary.json");
        let bytes = std::fs::read(&path).with_context(|| {
            format!(
                "reading {}: merge joins the directories `learn --shard K/N` wrote",
                path.display()
            )
        })?;
        let summary: Summary = serde_json::from_slice(&bytes)
            .with_context(|| format!("{} is not a learn summary.json", path.display()))?;
        parts.push((dir.clone(), summary));
    }
    let summary = merge_summaries(&parts)?;
    let target = args.out.join("summary.json");
    if target.exists() {
        anyhow::bail!(
            "{} exists: merge writes into a directory without a summary.json; remove it or choose another --out",
            target.display()
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut copied = 0;
    for (dir, part) in &parts {
        let seeds: Vec<u64> = part.seeds.iter().map(|s| s.seed).collect();
        copied += copy_seed_files(dir, &seeds, &args.out)?;
    }
    let envelope = parts[0].0.join("envelope.toml");
    if envelope.exists() {
        std::fs::copy(&envelope, args.out.join("envelope.toml"))
            .with_context(|| format!("copying {}", envelope.display()))?;
    }
    let json = serde_json::to_vec_pretty(&summary).context("summary.json")?;
    write_atomic(&target, &json)?;
    print!("{}", table(&summary));
    eprintln!(
        "footfall-sim: merged {} parts, {} seeds; wrote summary.json, envelope.toml and {copied} files of the seeds to {}",
        parts.len(),
        summary.seeds.len(),
        args.out.display()
    );
    Ok(())
}

/// The summary of one run of every seed of `parts` (each a directory and its summary.json),
/// or why they are not parts of one sweep: different settings (the field named), a seed in
/// two parts, a part of the sweep missing.
pub fn merge_summaries(parts: &[(PathBuf, Summary)]) -> anyhow::Result<Summary> {
    let Some((first_dir, first)) = parts.first() else {
        anyhow::bail!("merge needs at least one directory");
    };
    let first_settings = serde_json::to_value(&first.settings)?;
    for (dir, part) in &parts[1..] {
        if part.format != first.format || part.experiment != first.experiment {
            anyhow::bail!(
                "{} is summary format {} of `{}`, {} format {} of `{}`: merge parts written by one version of footfall-sim learn",
                dir.display(),
                part.format,
                part.experiment,
                first_dir.display(),
                first.format,
                first.experiment
            );
        }
        let settings = serde_json::to_value(&part.settings)?;
        if let Some((field, a, b)) = first_difference("settings", &first_settings, &settings) {
            anyhow::bail!(
                "the parts were learned with different settings: {field} is {a} in {} and {b} in {}; {}",
                first_dir.display(),
                dir.display(),
                fix_for(&field)
            );
        }
        if part
            .shard
            .map(|s| (s.count, s.sweep_seed_base, s.sweep_seeds))
            != first
                .shard
                .map(|s| (s.count, s.sweep_seed_base, s.sweep_seeds))
        {
            anyhow::bail!(
                "{} and {} are not parts of one sweep: their shards are {} and {}; learn every part with the same --seeds, --seed-base and N of --shard K/N",
                first_dir.display(),
                dir.display(),
                describe(first.shard),
                describe(part.shard)
            );
        }
    }

    let mut seeds: BTreeMap<u64, (&Path, &SeedSummary, &SeedWall)> = BTreeMap::new();
    for (dir, part) in parts {
        if part.wall_time.seeds.len() != part.seeds.len() {
            anyhow::bail!(
                "{}/summary.json has {} seeds and {} wall times",
                dir.display(),
                part.seeds.len(),
                part.wall_time.seeds.len()
            );
        }
        for (s, w) in part.seeds.iter().zip(&part.wall_time.seeds) {
            if let Some((other, _, _)) = seeds.insert(s.seed, (dir, s, w)) {
                anyhow::bail!(
                    "seed {} is in both {} and {}: merge parts that share no seed (each --shard K/N once)",
                    s.seed,
                    other.display(),
                    dir.display()
                );
            }
        }
    }
    if let Some(shard) = first.shard {
        let whole = Shard {
            index: 1,
            count: 1,
            ..shard
        };
        let missing: Vec<u64> = whole
            .seeds()
            .into_iter()
            .filter(|s| !seeds.contains_key(s))
            .collect();
        if !missing.is_empty() {
            let mut shards: Vec<u32> = missing
                .iter()
                .map(|s| ((s - shard.sweep_seed_base) % u64::from(shard.count)) as u32 + 1)
                .collect();
            shards.dedup();
            let shards: Vec<String> = shards
                .iter()
                .map(|k| format!("{k}/{}", shard.count))
                .collect();
            anyhow::bail!(
                "the sweep's seeds {} are missing: add the output of --shard {}",
                join(&missing),
                shards.join(", --shard ")
            );
        }
        if seeds.len() != whole.seeds().len() {
            let extra: Vec<u64> = seeds
                .keys()
                .copied()
                .filter(|s| !whole.seeds().contains(s))
                .collect();
            anyhow::bail!(
                "seeds {} are not of the sweep of {} seeds from {}",
                join(&extra),
                shard.sweep_seeds,
                shard.sweep_seed_base
            );
        }
    }

    let seed_summaries: Vec<SeedSummary> = seeds.values().map(|(_, s, _)| (*s).clone()).collect();
    Ok(Summary {
        format: first.format,
        experiment: first.experiment.clone(),
        settings: first.settings.clone(),
        aggregate: aggregate(&seed_summaries),
        wall_time: WallTime {
            total_s: parts
                .iter()
                .map(|(_, p)| p.wall_time.total_s)
                .fold(0.0, f64::max),
            seeds: seeds.values().map(|(_, _, w)| (*w).clone()).collect(),
        },
        seeds: seed_summaries,
        shard: None,
    })
}

// Copies the files of `seeds` from `dir` into `out`; how many.
fn copy_seed_files(dir: &Path, seeds: &[u64], out: &Path) -> anyhow::Result<usize> {
    let mut copied = 0;
    for &seed in seeds {
        for required in [
            learner_path(dir, seed),
            board_policy_path(dir, seed),
            records_path(dir, seed),
        ] {
            if !required.exists() {
                anyhow::bail!(
                    "{} is missing: its summary.json names seed {seed}, whose files are learner-<seed>.bin, policy-<seed>.fflp and trials-<seed>.json",
                    required.display()
                );
            }
        }
    }
    let entries = std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))?;
    for entry in entries {
        let entry = entry?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        if !entry.file_type()?.is_file() || !seeds.iter().any(|&s| is_seed_file(name, s)) {
            continue;
        }
        let from = entry.path();
        std::fs::copy(&from, out.join(name))
            .with_context(|| format!("copying {} to {}", from.display(), out.display()))?;
        copied += 1;
    }
    Ok(copied)
}

// Whether `name` is one of `seed`'s files in a `learn` directory.
fn is_seed_file(name: &str, seed: u64) -> bool {
    let Some((stem, ext)) = name.rsplit_once('.') else {
        return false;
    };
    if stem.contains(".tmp") {
        return false;
    }
    match ext {
        "bin" => stem == format!("learner-{seed}"),
        "fflp" => stem == format!("policy-{seed}"),
        "json" => stem == format!("trials-{seed}"),
        "mcap" => stem
            .strip_prefix(&format!("trial-{seed}-"))
            .is_some_and(|t| !t.is_empty() && t.bytes().all(|b| b.is_ascii_digit())),
        "svg" | "png" => stem.ends_with(&format!("-seed{seed}")),
        _ => false,
    }
}

// What to do about parts whose settings differ in `field`.
fn fix_for(field: &str) -> String {
    let key = field.split('.').nth(1).unwrap_or(field);
    let option = match key {
        "trials" => "--trials",
        "robot" => "--robot",
        "slope_deg" => "--slope",
        "envelope" => "--envelope",
        "sensing" | "sensors" => "--sensing",
        "estimation" => "--estimator",
        "sigma_decay_rad" => "--sigma-decay",
        "sigma_decay_trials" => "--sigma-decay-trials",
        "sigma_min_rad" => "--sigma-min",
        "alpha" => "--alpha",
        "gamma" => "--gamma",
        "start_speed_m_s" => "--start-speed",
        "value_policy_p_init" => "--p-init",
        "servo_k_nm_per_rad" => "--servo-gain-scale",
        _ => "",
    };
    if option.is_empty() {
        "learn every part with the same options and the same footfall-sim".into()
    } else {
        format!("learn every part with the same {option} (and every other option)")
    }
}

fn describe(shard: Option<Shard>) -> String {
    match shard {
        Some(s) => format!(
            "{}/{} of {} seeds from {}",
            s.index, s.count, s.sweep_seeds, s.sweep_seed_base
        ),
        None => "none (a whole run)".into(),
    }
}

fn join(seeds: &[u64]) -> String {
    seeds
        .iter()
        .map(u64::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_seeds_files_are_told_from_another_seeds() {
        for name in [
            "learner-1.bin",
            "policy-1.fflp",
            "trials-1.json",
            "fig8-after-seed1.svg",
            "fig11-value-seed1.png",
            "trial-1-150.mcap",
        ] {
            assert!(is_seed_file(name, 1), "{name}");
        }
        for name in [
            "learner-11.bin",
            "fig8-after-seed11.svg",
            "trial-11-1.mcap",
            "summary.json",
            "fig10-reward.svg",
            "learner-1.tmp.bin",
            "envelope.toml",
        ] {
            assert!(!is_seed_file(name, 1), "{name}");
        }
    }

    #[test]
    fn a_shard_is_k_of_n() {
        let parsed: ShardArg = "2/8".parse().unwrap();
        assert_eq!((parsed.index, parsed.count), (2, 8));
        for wrong in ["0/2", "3/2", "2", "a/2", "1/0", ""] {
            assert!(wrong.parse::<ShardArg>().is_err(), "{wrong}");
        }
    }

    #[test]
    fn shards_split_the_seeds_without_overlap() {
        let shard = |index| Shard {
            index,
            count: 3,
            sweep_seed_base: 10,
            sweep_seeds: 7,
        };
        assert_eq!(shard(1).seeds(), [10, 13, 16]);
        assert_eq!(shard(2).seeds(), [11, 14]);
        assert_eq!(shard(3).seeds(), [12, 15]);
    }
}
