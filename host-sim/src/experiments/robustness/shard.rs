//! The parts of a grid walked by `robustness --shard K/N`, joined by
//! `footfall-sim merge --robustness` into the `robustness.json` one run of the whole grid
//! writes.
//!
//! Each cell is walked by one part only, every policy on it, as the whole run walks it; the
//! join puts the cells back in the grid's order and recounts each cell's policies walking and
//! mean steps from its walks, so the result equals the whole run's field for field (it has no
//! field of the run, such as a wall time, that could differ).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use serde_json::Value;

use super::{Cell, Robustness, RobustnessShard, table, tally, write};
use crate::experiments::shards::first_difference;

/// The file a part writes: `robustness-K-of-N.json`.
pub fn part_file_name(shard: RobustnessShard) -> String {
    format!("robustness-{}-of-{}.json", shard.index, shard.count)
}

// Whether `name` is a part's file name.
fn is_part_file(name: &str) -> bool {
    name.strip_prefix("robustness-")
        .and_then(|n| n.strip_suffix(".json"))
        .and_then(|n| n.split_once("-of-"))
        .is_some_and(|(k, n)| k.parse::<u32>().is_ok() && n.parse::<u32>().is_ok())
}

// `r` without what differs between the parts of one grid: the cells and the part's index.
fn header(r: &Robustness) -> anyhow::Result<Value> {
    let mut v = serde_json::to_value(r)?;
    let object = v.as_object_mut().expect("a struct is an object");
    object.remove("cells");
    if let Some(shard) = object.get_mut("shard").and_then(Value::as_object_mut) {
        shard.remove("index");
    }
    Ok(v)
}

// What to do about parts whose `field` differs.
fn fix_for(field: &str) -> &'static str {
    match field.split('.').next().unwrap_or(field) {
        "sensing" | "plants" | "slopes_deg" => {
            "walk every part with --short, or every part without it"
        }
        "shard" => "walk every part with the same N of --shard K/N",
        _ => "walk every part from the same learn directory (--from) with the same footfall-sim",
    }
}

/// The `robustness.json` of one run of the whole grid, from `parts` (each a file and the part
/// it holds, in any order), or why they are not the parts of one grid: a field differing (named,
/// with the fix), a part twice or missing (named), a cell out of its part.
pub fn merge_parts(parts: &[(PathBuf, Robustness)]) -> anyhow::Result<Robustness> {
    let Some((first_path, first)) = parts.first() else {
        bail!("merge --robustness needs at least one part");
    };
    for (path, part) in parts {
        if part.shard.is_none() {
            bail!(
                "{} is the whole grid, not a part: merge --robustness joins the robustness-K-of-N.json files of `robustness --shard K/N`",
                path.display()
            );
        }
    }
    let first_header = header(first)?;
    for (path, part) in &parts[1..] {
        if let Some((field, a, b)) = first_difference("", &first_header, &header(part)?) {
            let field = field.trim_start_matches('.');
            bail!(
                "the parts are not of one grid: {field} is {a} in {} and {b} in {}; {}",
                first_path.display(),
                path.display(),
                fix_for(field)
            );
        }
    }
    let count = first.shard.expect("checked above").count;

    let mut by_index: BTreeMap<u32, &Path> = BTreeMap::new();
    for (path, part) in parts {
        let index = part.shard.expect("checked above").index;
        if let Some(other) = by_index.insert(index, path) {
            bail!(
                "part {index}/{count} is both {} and {}: merge each part of `robustness --shard K/N` once",
                other.display(),
                path.display()
            );
        }
    }
    let missing: Vec<String> = (1..=count)
        .filter(|k| !by_index.contains_key(k))
        .map(|k| format!("{k}/{count}"))
        .collect();
    if !missing.is_empty() {
        bail!(
            "parts {} of the grid are missing: add the output of `robustness --shard {}`",
            missing.join(", "),
            missing.join("`, `robustness --shard ")
        );
    }

    let positions: Vec<(&str, &str, f64)> = first
        .sensing
        .iter()
        .flat_map(|s| {
            first.plants.iter().flat_map(move |p| {
                first
                    .slopes_deg
                    .iter()
                    .map(move |&slope| (s.as_str(), p.as_str(), slope))
            })
        })
        .collect();
    let mut cells: Vec<Option<Cell>> = vec![None; positions.len()];
    for (path, part) in parts {
        let shard = part.shard.expect("checked above");
        for cell in &part.cells {
            let name = format!("{}, {}, {}°", cell.sensing, cell.plant, cell.slope_deg);
            let Some(c) = positions.iter().position(|&(s, p, slope)| {
                (s, p, slope) == (&cell.sensing, &cell.plant, cell.slope_deg)
            }) else {
                bail!(
                    "{} has the cell {name}, which is not of its grid",
                    path.display()
                );
            };
            if !shard.has(c) {
                bail!(
                    "{} has the cell {name}, which is of part {}/{count}, not {}/{count}",
                    path.display(),
                    c % count as usize + 1,
                    shard.index
                );
            }
            let seeds: Vec<u64> = cell.walks.iter().map(|(s, _)| *s).collect();
            if seeds != first.seeds {
                bail!(
                    "{}'s cell {name} has walks of the seeds {seeds:?}, not of its seeds {:?}",
                    path.display(),
                    first.seeds
                );
            }
            if cells[c].replace(cell.clone()).is_some() {
                bail!("{} has the cell {name} twice", path.display());
            }
        }
    }
    let mut joined = Vec::with_capacity(cells.len());
    for (cell, (s, p, slope)) in cells.into_iter().zip(&positions) {
        let Some(mut cell) = cell else {
            bail!("no part has the cell {s}, {p}, {slope}°: walk its part again");
        };
        (cell.walking, cell.mean_steps) = tally(&cell.walks);
        joined.push(cell);
    }
    Ok(Robustness {
        cells: joined,
        shard: None,
        ..first.clone()
    })
}

/// `footfall-sim merge --robustness PART… --out DIR`: each `PART` a `robustness-K-of-N.json`
/// or a directory of them; writes `robustness.json` and the heat map into `out`, which must
/// not hold a robustness.json already.
pub fn merge_main(inputs: &[PathBuf], out: &Path) -> anyhow::Result<()> {
    let mut files = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(input)
                .with_context(|| format!("reading {}", input.display()))?
                .filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(is_part_file)
                })
                .collect();
            if found.is_empty() {
                bail!(
                    "{} holds no robustness-K-of-N.json: `robustness --shard K/N --out {}` writes one",
                    input.display(),
                    input.display()
                );
            }
            found.sort();
            files.extend(found);
        } else {
            files.push(input.clone());
        }
    }
    let mut parts = Vec::new();
    for path in files {
        let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
        let part: Robustness = serde_json::from_slice(&bytes)
            .with_context(|| format!("{} is not a robustness.json", path.display()))?;
        parts.push((path, part));
    }
    let merged = merge_parts(&parts)?;
    let target = out.join("robustness.json");
    if target.exists() {
        bail!(
            "{} exists: merge --robustness writes into a directory without a robustness.json; remove it or choose another --out",
            target.display()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    print!("{}", table(&merged));
    for path in write(&merged, out)? {
        println!("wrote {}", path.display());
    }
    eprintln!(
        "footfall-sim: merged {} parts, {} cells",
        parts.len(),
        merged.cells.len()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_parts_file_is_told_from_others() {
        let shard = RobustnessShard { index: 2, count: 8 };
        assert_eq!(part_file_name(shard), "robustness-2-of-8.json");
        assert!(is_part_file(&part_file_name(shard)));
        for name in [
            "robustness.json",
            "robustness-2-of-.json",
            "robustness.svg",
            "summary.json",
        ] {
            assert!(!is_part_file(name), "{name}");
        }
    }

    #[test]
    fn the_parts_split_the_cells_without_overlap() {
        let parts: Vec<RobustnessShard> = (1..=3)
            .map(|index| RobustnessShard { index, count: 3 })
            .collect();
        for c in 0..24 {
            assert_eq!(parts.iter().filter(|s| s.has(c)).count(), 1, "cell {c}");
        }
        assert!(parts[1].has(1) && parts[1].has(4) && !parts[1].has(2));
    }
}
