//! The speed targets for the main job: the default `learn` (5 seeds × 150 trials, each
//! seed on its own thread, as `learn` runs them by default) in at most 5 s of wall time on
//! this 2-core machine, and at least 2 million simulated control ticks a second of CPU, all of
//! learning included (the trials and the policy checks, every tenth trial and the last).
//!
//! `cargo bench -p footfall-sim --bench learn` runs it three times and prints each wall time,
//! the CPU time of the process and the ticks per CPU second; no figures are written. A run takes seconds, so this is a plain
//! timing report rather than a Criterion benchmark (which would need ten samples of it).
mod common;
use common::process_cpu_time_s;
use std::time::Instant;

use footfall_sim::experiments::learn::{LearnConfig, learn_seed};
use footfall_sim::experiments::walk::ticks_run;

const SEEDS: u64 = 5;
const TRIALS: u32 = 150;
const TARGET_S: f64 = 5.0;
const TARGET_TICKS_PER_CPU_S: f64 = 2.0e6;

fn main() {
    // `cargo bench` passes `--bench`; a filter that does not name this benchmark skips it.
    if let Some(filter) = std::env::args().skip(1).find(|a| !a.starts_with('-'))
        && !"learn_default_5_seeds".contains(&filter)
    {
        return;
    }
    let config = LearnConfig::section_iv_a();
    let threads = SEEDS;
    let mut walls = Vec::new();
    for run in 1..=3 {
        let cpu0 = process_cpu_time_s();
        let ticks0 = ticks_run();
        let started = Instant::now();
        let acquired = std::sync::atomic::AtomicU32::new(0);
        std::thread::scope(|scope| {
            for seed in 1..=SEEDS {
                let (config, acquired) = (&config, &acquired);
                scope.spawn(move || {
                    let result = learn_seed(config, seed, TRIALS, |_| {}).expect("trials run");
                    if result.acquisition.is_some() {
                        acquired.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    }
                });
            }
        });
        let wall_s = started.elapsed().as_secs_f64();
        let ticks = ticks_run() - ticks0;
        let cpu = match (cpu0, process_cpu_time_s()) {
            (Some(a), Some(b)) => format!(
                "{:.1} s CPU, {:.2} M ticks a CPU second (target ≥ {:.1} M)",
                b - a,
                ticks as f64 / (b - a) / 1e6,
                TARGET_TICKS_PER_CPU_S / 1e6
            ),
            _ => "CPU time unknown".into(),
        };
        println!(
            "learn_default_5_seeds run {run}: {wall_s:.1} s wall ({cpu}; {:.1} M ticks simulated, {threads} threads), {}/{SEEDS} seeds acquire; target ≤ {TARGET_S} s",
            ticks as f64 / 1e6,
            acquired.into_inner()
        );
        walls.push(wall_s);
    }
    walls.sort_by(f64::total_cmp);
    println!(
        "learn_default_5_seeds: best {:.1} s, median {:.1} s of wall time (target ≤ {TARGET_S} s: {})",
        walls[0],
        walls[1],
        if walls[1] <= TARGET_S {
            "met"
        } else {
            "missed"
        }
    );
}
