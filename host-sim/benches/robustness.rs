//! The full robustness grid as a benchmark: the default `learn` (`FOOTFALL_BENCH_SEEDS` seeds,
//! 5 by default, 150 trials each), then every board policy walked on every cell of the
//! 144-cell grid (sensing × plant × slope), as `footfall-sim robustness` walks it. Prints the
//! table and the wall time of each part; the targets (at least 19 of 20 policies walking in
//! every cell up to a 12-bit encoder, +0.2 rad/s, +1 period, mass ±20 % and 3°) are read off the
//! table, not asserted. The ordinary test run walks the short grid
//! (`experiments::robustness` tests).
//!
//! `cargo bench -p footfall-sim --bench robustness`; `FOOTFALL_BENCH_SEEDS=20` for the figures
//! of docs/measurements.md.
use std::time::Instant;

use footfall_sim::experiments::learn::{LearnConfig, learn_seed, load_policy};
use footfall_sim::experiments::robustness::{Grid, table, walk_grid};

const TRIALS: u32 = 150;

fn main() {
    if let Some(filter) = std::env::args().skip(1).find(|a| !a.starts_with('-'))
        && !"robustness_full_grid".contains(&filter)
    {
        return;
    }
    let seeds: u64 = std::env::var("FOOTFALL_BENCH_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let config = LearnConfig::section_iv_a();
    let started = Instant::now();
    let results: Vec<_> = std::thread::scope(|scope| {
        let handles: Vec<_> = (1..=seeds)
            .map(|seed| {
                let config = &config;
                scope.spawn(move || learn_seed(config, seed, TRIALS, |_| {}).expect("trials run"))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("no seed panics"))
            .collect()
    });
    let learned_s = started.elapsed().as_secs_f64();
    let policies: Vec<_> = results
        .iter()
        .map(|r| {
            (
                r.seed,
                load_policy(&config, &r.board_blob).expect("its own blob"),
            )
        })
        .collect();
    let started = Instant::now();
    let grid = walk_grid(&config, &policies, &Grid::full(), None).expect("walks run");
    let walked_s = started.elapsed().as_secs_f64();
    print!("{}", table(&grid));
    println!(
        "robustness_full_grid: {seeds} seeds learned in {learned_s:.1} s, {} walks in {walked_s:.1} s",
        grid.cells.iter().map(|c| c.walks.len()).sum::<usize>()
    );
}
