//! `footfall-sim learn` run: the seeds in parallel, each with its progress bar, then the
//! summary, the figures and the short robustness grid.

use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::Context as _;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use super::progress::progress_message;
use super::*;
use crate::experiments::plots;

/// The most seeds `learn` runs at once without `--threads` (each thread holds its seed's models
/// and robot, a few MB).
const DEFAULT_MAX_THREADS: usize = 64;

/// Runs `footfall-sim learn`.
pub fn run(args: &LearnArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let config = args.config()?;
    let (seeds, shard) = args.seed_list()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let threads = args
        .threads
        .map_or(DEFAULT_MAX_THREADS, |t| t as usize)
        .min(seeds.len());

    let progress = MultiProgress::new();
    let style = ProgressStyle::with_template(
        "{prefix:>8} [{bar:30.cyan/blue}] {pos:>4}/{len} {elapsed:>4} {msg}",
    )
    .expect("the template is valid")
    .progress_chars("=> ");
    let bars: Vec<ProgressBar> = seeds
        .iter()
        .map(|seed| {
            let bar = progress.add(ProgressBar::new(u64::from(args.trials)));
            bar.set_style(style.clone());
            bar.set_prefix(format!("seed {seed}"));
            bar.set_message("waiting");
            bar
        })
        .collect();

    const SEED_STACK_BYTES: usize = 64 << 20;
    let next = AtomicUsize::new(0);
    type Outcome = anyhow::Result<(SeedResult, Vec<PathBuf>)>;
    let results: Mutex<Vec<Option<Outcome>>> = Mutex::new((0..seeds.len()).map(|_| None).collect());
    let writer = CheckpointWriter::new(&args.out);
    std::thread::scope(|scope| {
        scope.spawn(|| writer.run());
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                // A seed's run keeps its controller and robot on its stack; an unoptimised
                // build's frames need more than a thread's default 2 MiB.
                std::thread::Builder::new()
                    .stack_size(SEED_STACK_BYTES)
                    .spawn_scoped(scope, || {
                        loop {
                            let i = next.fetch_add(1, Ordering::Relaxed);
                            if i >= seeds.len() {
                                break;
                            }
                            let outcome = learn_one(&config, seeds[i], args, &bars[i], &writer);
                            if let Err(e) = &outcome {
                                bars[i].abandon_with_message(format!("error: {e:#}"));
                            }
                            results.lock().expect("no worker panics holding the lock")[i] =
                                Some(outcome);
                        }
                    })
                    .expect("a seed's thread starts")
            })
            .collect();
        let joined: Vec<_> = workers.into_iter().map(|w| w.join()).collect();
        writer.close();
        if let Some(panic) = joined.into_iter().find_map(Result::err) {
            std::panic::resume_unwind(panic);
        }
    });
    let mut done = Vec::new();
    let mut written = Vec::new();
    let mut first_error = None;
    for outcome in results
        .into_inner()
        .expect("workers joined")
        .into_iter()
        .flatten()
    {
        match outcome {
            Ok((result, files)) => {
                done.push(result);
                written.extend(files);
            }
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
    }
    if let Some(e) = first_error {
        // A checkpoint that cannot be resumed says itself what to do; nothing was learned.
        if matches!(
            e.downcast_ref::<LearnError>(),
            Some(LearnError::Checkpoint { .. })
        ) {
            return Err(e);
        }
        return Err(e.context(format!(
            "learning stopped; finished trials are kept in {} and a new run there goes on from them",
            args.out.display()
        )));
    }

    if !args.no_plots {
        written.extend(plots::run_figures(&args.out, &done)?);
    }
    let mut summary = summarize(&config, args.trials, &done, started.elapsed().as_secs_f64());
    summary.shard = shard;
    let json = serde_json::to_vec_pretty(&summary).context("summary.json")?;
    write_atomic(&args.out.join("summary.json"), &json)?;
    write_atomic(
        &args.out.join("envelope.toml"),
        config.envelope.to_toml().as_bytes(),
    )?;
    print!("{}", table(&summary));
    for s in &summary.seeds {
        let path = board_policy_path(&args.out, s.seed);
        let board = &s.board_policy;
        let final_check = s.trials.last().and_then(|t| t.policy);
        if !board.check.walks {
            eprintln!(
                "footfall-sim: warning: no checked policy of seed {} walked without exploration (checked every {} trials, and back from the last to the check before it); {} is its final one, which falls after {} steps: not one to flash (learn more trials, or check every trial with --check-interval 1)",
                s.seed,
                config.check_interval_trials,
                path.display(),
                board.check.steps
            );
        } else if let Some(check) = final_check.filter(|c| !c.walks) {
            eprintln!(
                "footfall-sim: seed {}'s final policy falls after {} steps without exploration; {} holds the policy of trial {}, the newest checked that walked",
                s.seed,
                check.steps,
                path.display(),
                board.trial
            );
        }
    }
    if !args.no_robustness {
        // The short robustness grid over the board policies: how they walk on robots that
        // are not the one of the table above (`footfall-sim robustness` walks the full grid).
        let mut policies = Vec::new();
        for s in &summary.seeds {
            let path = board_policy_path(&args.out, s.seed);
            let blob =
                std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
            policies.push((s.seed, load_policy(&config, &blob)?));
        }
        let threads = args.threads.map(|t| t as usize);
        print!(
            "{}",
            crate::experiments::robustness::short_form_of(&config, &policies, threads)?
        );
    }
    eprintln!(
        "footfall-sim: {} seeds × {} trials in {:.1} s; wrote summary.json, envelope.toml, learner-<seed>.bin (the learner's whole state), policy-<seed>.fflp (the policy alone, for a board), trials-<seed>.json and {} figure files to {}",
        seeds.len(),
        args.trials,
        summary.wall_time.total_s,
        written.len(),
        args.out.display(),
    );
    Ok(())
}

// The least wall time between two checkpoints of one seed.
const CHECKPOINT_INTERVAL: std::time::Duration = std::time::Duration::from_secs(1);

// One seed: resume or start, trials with checkpoints between them, per-seed figures.
pub(super) fn learn_one(
    config: &LearnConfig,
    seed: u64,
    args: &LearnArgs,
    bar: &ProgressBar,
    writer: &CheckpointWriter,
) -> anyhow::Result<(SeedResult, Vec<PathBuf>)> {
    let mut run = match SeedRun::resume(config, seed, &args.out)? {
        Some(run) => run,
        None => SeedRun::new(config, seed)?,
    };
    run.log_trials(&args.out, &args.log_trials);
    if run.trials_done() > args.trials {
        anyhow::bail!(
            "{} holds {} trials of seed {seed}, more than --trials {}; ask for at least that many or use another --out",
            args.out.display(),
            run.trials_done(),
            args.trials
        );
    }
    bar.set_position(u64::from(run.trials_done()));
    bar.reset_elapsed();
    bar.set_message(progress_message(run.trials()));
    let mut last_checkpoint: Option<std::time::Instant> = None;
    while run.trials_done() < args.trials {
        run.run_trial()?;
        // The first trial's at once, then one a CHECKPOINT_INTERVAL at most (encoding one
        // takes as long as several falling trials); while the disk is busy with this seed,
        // the next trial's will do. A run killed loses at most that much of its work.
        let due = last_checkpoint.is_none_or(|at| at.elapsed() >= CHECKPOINT_INTERVAL);
        if due && !writer.is_busy(seed) {
            writer.submit(run.checkpoint()?)?;
            last_checkpoint = Some(std::time::Instant::now());
        }
        bar.inc(1);
        bar.set_message(progress_message(run.trials()));
    }
    // The last trial on disk, its policy checked, before the figures and the summary are made
    // of it.
    run.check_last_trial()?;
    writer.submit(run.checkpoint()?)?;
    writer.flush(seed, run.trials_done())?;
    let result = run.into_result()?;
    // The policy alone, small enough for a board (≈ 20 kB, `firmware/boards/`).
    write_atomic(&board_policy_path(&args.out, seed), &result.board_blob)?;
    let verdict = match result.acquisition {
        Some(a) => format!("acquired at trial {a}"),
        None => "not acquired".to_string(),
    };
    let files = if args.no_plots {
        Vec::new()
    } else {
        bar.set_message(format!("{verdict}; drawing figures"));
        plots::seed_figures(&args.out, config, &result)?
    };
    bar.finish_with_message(verdict);
    Ok((result, files))
}
