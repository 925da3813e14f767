//! A rehearsal of learning on a robot whose sensing is worse than Footfall's drives: for each
//! seed S, `footfall-controller --learn --lockstep --seed S --trials 150` against
//! `footfall-sim can-node --sensing noisy --noise-seed S`, both programs' own code over the
//! in-memory bus (the node as `can-node` builds it from its command line, the runner as
//! `footfall-controller` configures itself from its). For each seed it prints the trials'
//! successes and the acquisition trial (the first of `ACQUISITION_RUN` successes in a row,
//! `learn`'s rule), then how many seeds acquired. The target: at least 18 of 20.
//!
//! `cargo bench -p footfall-tests --bench rehearsal` runs 20 seeds (`FOOTFALL_BENCH_SEEDS=N`
//! for the first N; `FOOTFALL_BENCH_SENSING=bus` for Footfall's drives instead). The seeds run
//! two at a time, each pair of threads (runner and node) in lockstep; nothing is written.
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use clap::Parser;
use footfall_controller::cli::Cli;
use footfall_controller::runner::{Pacing, Runner, TrialOutcome};
use footfall_sim::can_node::cli::{CanNodeArgs, node_for};
use footfall_sim::can_node::{MemoryBus, NodeError};
use footfall_sim::experiments::records::{ACQUISITION_RUN, first_run_of_successes};

const TRIALS: u32 = 150;
const TARGET_OF_20: usize = 18;

/// `footfall-sim can-node`'s command line.
#[derive(Parser)]
struct NodeCli {
    #[command(flatten)]
    args: CanNodeArgs,
}

/// What one seed's rehearsal gave.
struct Rehearsal {
    seed: u64,
    successes: usize,
    acquisition: Option<usize>,
    wall_s: f64,
}

fn rehearse(seed: u64, sensing: &str) -> Rehearsal {
    let started = Instant::now();
    let seed_arg = seed.to_string();
    let node_cli = NodeCli::try_parse_from([
        "can-node",
        "--lockstep",
        "--sensing",
        sensing,
        "--noise-seed",
        &seed_arg,
    ])
    .expect("can-node's options");
    let trials = TRIALS.to_string();
    let cli = Cli::try_parse_from([
        "footfall-controller",
        "--learn",
        "--lockstep",
        "--seed",
        &seed_arg,
        "--trials",
        &trials,
    ])
    .expect("footfall-controller's options");
    let mut config = cli.args.config().expect("the runner's configuration");
    let placement = cli.args.placement(&config).expect("the learner");
    // Lockstep: the node answers every COMMAND, however the machine schedules its thread.
    config.pacing = Pacing::Lockstep {
        feedback_timeout: Duration::from_secs(5),
    };
    let bus = MemoryBus::new();
    let mut node = node_for(&node_cli.args, bus.port()).expect("the node");
    let stop = Arc::new(AtomicBool::new(false));
    let node_stop = Arc::clone(&stop);
    let node = std::thread::spawn(move || {
        while !node_stop.load(Ordering::Relaxed) {
            match node.poll() {
                Ok(0) => std::thread::yield_now(),
                Ok(_) => {}
                Err(NodeError::Can(e)) => panic!("node: CAN error {e:?}"),
                Err(e) => panic!("node: {e}"),
            }
        }
    });
    let report = Runner::new(bus.port(), config, placement)
        .run(&AtomicBool::new(false), |_, _| {})
        .expect("the runner");
    stop.store(true, Ordering::Relaxed);
    node.join().expect("the node's thread");
    assert_eq!(
        report.trials_ended, TRIALS,
        "seed {seed}: the runner stopped early"
    );
    let succeeded: Vec<bool> = report
        .trials
        .iter()
        .map(|t| t.outcome == TrialOutcome::Success)
        .collect();
    Rehearsal {
        seed,
        successes: succeeded.iter().filter(|&&s| s).count(),
        acquisition: first_run_of_successes(&succeeded, ACQUISITION_RUN)
            .map(|i| report.trials[i].trial as usize),
        wall_s: started.elapsed().as_secs_f64(),
    }
}

fn main() {
    // `cargo bench` passes `--bench`; a filter that does not name this benchmark skips it.
    if let Some(filter) = std::env::args().skip(1).find(|a| !a.starts_with('-'))
        && !"rehearsal_noisy_20_seeds".contains(&filter)
    {
        return;
    }
    let seeds: u64 = std::env::var("FOOTFALL_BENCH_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    let sensing = std::env::var("FOOTFALL_BENCH_SENSING").unwrap_or_else(|_| "noisy".into());
    let started = Instant::now();
    let next = std::sync::atomic::AtomicU64::new(1);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..2 {
            scope.spawn(|| {
                loop {
                    let seed = next.fetch_add(1, Ordering::Relaxed);
                    if seed > seeds {
                        break;
                    }
                    let r = rehearse(seed, &sensing);
                    println!(
                        "seed {:>2}: {:>3}/{TRIALS} trials succeed, acquisition {} ({:.0} s)",
                        r.seed,
                        r.successes,
                        r.acquisition
                            .map_or_else(|| "none".to_string(), |t| format!("trial {t}")),
                        r.wall_s
                    );
                    results.lock().expect("results").push(r);
                }
            });
        }
    });
    let results = results.into_inner().expect("results");
    let acquired: Vec<usize> = results.iter().filter_map(|r| r.acquisition).collect();
    let mean = if acquired.is_empty() {
        "-".to_string()
    } else {
        format!(
            "{:.1}",
            acquired.iter().sum::<usize>() as f64 / acquired.len() as f64
        )
    };
    println!(
        "rehearsal_noisy_20_seeds (--sensing {sensing}): {}/{seeds} seeds acquire, mean acquisition trial {mean}; target ≥ {TARGET_OF_20}/20; {:.0} s wall",
        acquired.len(),
        started.elapsed().as_secs_f64()
    );
}
