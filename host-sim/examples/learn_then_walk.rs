//! Learns to walk, then walks what was learned: one seed of `footfall-sim learn` for a few
//! trials (the library calls the command makes), its policy for a board written as
//! `policy-SEED.fflp`, read back and walked alone (no exploration, no learning).
//!
//! `cargo run --release -p footfall-sim --example learn_then_walk -- [TRIALS] [SEED]`
//!
//! TRIALS defaults to 100 and SEED to 1; `learn` runs 150 trials of 5 seeds. The file goes to a
//! folder under the system's temporary directory, the one printed.
use footfall_sim::experiments::learn::{
    LearnConfig, board_policy_path, learn_seed, load_policy, walk_policy, write_atomic,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let trials: u32 = args.next().map_or(Ok(100), |a| a.parse())?;
    let seed: u64 = args.next().map_or(Ok(1), |a| a.parse())?;
    // `learn`'s defaults: Section IV-A, the 5-link robot on flat ground.
    let config = LearnConfig::default();

    let result = learn_seed(&config, seed, trials, |t| {
        println!(
            "trial {:>3}: {:>2} steps, {:5.2} m, {:?}",
            t.trial, t.steps, t.distance_m, t.outcome
        );
    })?;
    match (result.first_success, result.acquisition) {
        (_, Some(trial)) => println!("learned: a run of 50-step trials from trial {trial}"),
        (Some(trial), None) => println!("a first 50-step trial at {trial}, no run of them yet"),
        (None, None) => println!("no 50-step trial in {trials} trials"),
    }

    let dir = std::env::temp_dir().join("footfall-learn-then-walk");
    std::fs::create_dir_all(&dir)?;
    let path = board_policy_path(&dir, seed);
    write_atomic(&path, &result.board_blob)?;
    println!(
        "wrote {} ({} bytes)",
        path.display(),
        result.board_blob.len()
    );

    let policy = load_policy(&config, &std::fs::read(&path)?)?;
    let walk = walk_policy(&config, &policy, 15.0)?.record;
    for (n, touchdown) in walk.touchdowns.iter().enumerate() {
        println!(
            "step {:>2} at {:5.2} s: {:?} foot",
            n + 1,
            touchdown.time_s,
            touchdown.leg
        );
    }
    println!(
        "the policy alone: {} steps, {:.2} m in {:.1} s ({})",
        walk.steps,
        walk.distance_m,
        walk.duration_s,
        walk.outcome
            .map_or("still walking".into(), |o| format!("{o:?}"))
    );
    Ok(())
}
