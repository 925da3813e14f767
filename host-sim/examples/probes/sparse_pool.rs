//! Probe: how many of the Poincaré map's 8,000 fields a learning run trains, and with which
//! pool a sparse map learns as the dense one does (docs/measurements.md, "A sparse map").
//!
//! `cargo run --release -p footfall-sim --example probe_sparse_pool -- [SEEDS [TRIALS [POOL…]]]`
//!
//! Defaults: 20 seeds (1–20), 150 trials, `learn`'s defaults (`LearnConfig::section_iv_a()`: bus
//! sensing, a robot per trial from the default envelope), every pool of [`POOLS`]. Each seed
//! learns with the dense map, then with each sparse pool; a sparse run is "same" when every
//! trial (outcome, steps, reward and every section's state and action, as f32 bits) and the
//! learned models at the end equal the dense run's bit for bit. Seeds run on 2 threads
//! (`THREADS` overrides).
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use footfall_firmware::learner::{DenseMapFields, Learner, Models, SparseMapFields, SparseModels};
use footfall_firmware::rfwr::{Field, FieldStorage};
use footfall_sim::experiments::learn::{ACQUISITION_RUN, LearnConfig};
use footfall_sim::experiments::map_storage::{MapRun, MapTrial};

/// The pools this probe can run, fields.
const POOLS: [usize; 7] = [2500, 3000, 3250, 3500, 3750, 4000, 4500];

// What one run leaves to compare: the trials as bits, the models as bits, the usage.
struct Run {
    trials: Vec<(String, Vec<u32>)>,
    models: Vec<u32>,
    acquisition: Option<u32>,
    stored_end: usize,
    stored_max: usize,
    unstored_updates: u32,
}

fn trial_bits(t: &MapTrial) -> (String, Vec<u32>) {
    let mut v = vec![t.steps, t.total_reward.to_bits()];
    for (x, u) in &t.sections {
        v.extend([x[0].to_bits(), x[1].to_bits(), u.to_bits()]);
    }
    (format!("{:?}", t.outcome), v)
}

fn field_bits<const NA: usize, const M: usize>(out: &mut Vec<u32>, f: Option<Field<NA, M>>) {
    match f {
        Some(f) => {
            out.push(1);
            out.extend(f.w.iter().chain(f.p.iter()).map(|v| v.to_bits()));
        }
        None => out.push(0),
    }
}

fn models_bits<F: FieldStorage<4, 2>>(m: &Models<F>) -> Vec<u32> {
    let mut v = Vec::new();
    for k in 0..8000 {
        field_bits(&mut v, m.map.trained_field(k));
    }
    for k in 0..400 {
        field_bits(&mut v, m.value.trained_field(k));
        field_bits(&mut v, m.policy.trained_field(k));
    }
    v
}

fn run<F: FieldStorage<4, 2>>(
    config: &LearnConfig,
    seed: u64,
    trials: u32,
    models: Box<Models<F>>,
) -> Run {
    let mut r = MapRun::new(config, seed, models).expect("the run starts");
    let mut stored_max = 0;
    for _ in 0..trials {
        let t = r.run_trial().expect("the trial runs");
        stored_max = stored_max.max(t.map_usage.stored);
    }
    let usage = r.trials().last().map(|t| t.map_usage);
    Run {
        trials: r.trials().iter().map(trial_bits).collect(),
        models: models_bits(r.models()),
        acquisition: r.acquisition(ACQUISITION_RUN),
        stored_end: usage.map_or(0, |u| u.stored),
        stored_max,
        unstored_updates: usage.map_or(0, |u| u.unstored_updates),
    }
}

fn run_pool(config: &LearnConfig, seed: u64, trials: u32, pool: usize) -> Run {
    macro_rules! pools {
        ($($p:literal),*) => {
            match pool {
                $($p => run(config, seed, trials, SparseModels::<$p>::boxed(&config.learner_for(seed)).unwrap()),)*
                _ => panic!("pool {pool} is not one of {POOLS:?}"),
            }
        };
    }
    pools!(2500, 3000, 3250, 3500, 3750, 4000, 4500)
}

fn sparse_bytes(pool: usize) -> usize {
    macro_rules! pools {
        ($($p:literal),*) => {
            match pool {
                $($p => SparseModels::<$p>::BYTES
                    + std::mem::size_of::<Learner<&mut SparseModels<$p>, SparseMapFields<$p>>>(),)*
                _ => 0,
            }
        };
    }
    pools!(2500, 3000, 3250, 3500, 3750, 4000, 4500)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seeds: u64 = args.first().map_or(20, |a| a.parse().unwrap());
    let trials: u32 = args.get(1).map_or(150, |a| a.parse().unwrap());
    let pools: Vec<usize> = if args.len() > 2 {
        args[2..].iter().map(|a| a.parse().unwrap()).collect()
    } else {
        POOLS.to_vec()
    };
    let threads: usize = std::env::var("THREADS").map_or(2, |v| v.parse().unwrap());
    let config = LearnConfig::section_iv_a();
    let t0 = std::time::Instant::now();
    let next = AtomicUsize::new(0);
    let rows: Mutex<Vec<(u64, String)>> = Mutex::new(Vec::new());
    // Per pool: seeds the same as dense, seeds acquiring as dense did.
    let tally: Mutex<Vec<(usize, usize)>> = Mutex::new(vec![(0, 0); pools.len()]);
    let stored: Mutex<Vec<usize>> = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed) as u64;
                    if i >= seeds {
                        break;
                    }
                    let seed = 1 + i;
                    let models =
                        Models::<DenseMapFields>::boxed(&config.learner_for(seed)).unwrap();
                    let dense = run(&config, seed, trials, models);
                    let mut line = format!(
                        "| {seed:2} | {:>4} | {:5} | {:5} |",
                        dense.acquisition.map_or("–".into(), |a| a.to_string()),
                        dense.stored_end,
                        dense.stored_max
                    );
                    for (j, &pool) in pools.iter().enumerate() {
                        let sparse = run_pool(&config, seed, trials, pool);
                        let same = sparse.trials == dense.trials && sparse.models == dense.models;
                        let acquires_alike = sparse.acquisition == dense.acquisition;
                        {
                            let mut t = tally.lock().unwrap();
                            t[j].0 += usize::from(same);
                            t[j].1 += usize::from(acquires_alike);
                        }
                        line += &format!(
                            " {} {:>4} ({:>7}) |",
                            if same { "same" } else { "diff" },
                            sparse.acquisition.map_or("–".into(), |a| a.to_string()),
                            sparse.unstored_updates
                        );
                    }
                    eprintln!("{line}  [{:.0} s]", t0.elapsed().as_secs_f64());
                    stored.lock().unwrap().push(dense.stored_max);
                    rows.lock().unwrap().push((seed, line));
                }
            });
        }
    });
    let mut rows = rows.into_inner().unwrap();
    rows.sort_by_key(|(seed, _)| *seed);
    let mut head = "| seed | acq. (dense) | fields at end | fields max |".to_string();
    let mut rule = "|---|---|---|---|".to_string();
    for pool in &pools {
        head += &format!(" P = {pool}: same, acq. (skipped updates) |");
        rule += "---|";
    }
    println!("{head}\n{rule}");
    for (_, line) in &rows {
        println!("{line}");
    }
    let stored = stored.into_inner().unwrap();
    println!(
        "\nfields trained, max over {} seeds: {}; min {}",
        stored.len(),
        stored.iter().max().unwrap_or(&0),
        stored.iter().min().unwrap_or(&0)
    );
    println!(
        "dense learner state: {} bytes (models {})",
        Models::<DenseMapFields>::BYTES
            + std::mem::size_of::<Learner<&mut Models, DenseMapFields>>(),
        Models::<DenseMapFields>::BYTES
    );
    let tally = tally.into_inner().unwrap();
    for (pool, (same, alike)) in pools.iter().zip(tally) {
        println!(
            "P = {pool}: learner state {} bytes; {same}/{seeds} seeds bit for bit as dense, {alike}/{seeds} with the same acquisition",
            sparse_bytes(*pool)
        );
    }
    eprintln!("wall {:.0} s", t0.elapsed().as_secs_f64());
}
