//! `footfall-controller --learn` learns as `footfall-sim learn --sensing bus --envelope none` does.
//!
//! The runner, configured by its own command line (`--learn --lockstep --seed S`, everything else
//! its defaults: the `learning` profile, 50 steps a trial, 500 ms of rest), learns against the
//! simulator's bus nodes (`footfall-sim can-node`'s code, with its trial reset) on the in-memory
//! bus. The reference is `learn`'s own run of seed S through the bus's sensing (`SeedRun`, the
//! code of `footfall-sim learn --sensing bus`), trial by trial. They must agree bit for bit: the
//! steps, the outcome, the reward, the trial's length in control periods, and at every Poincaré
//! section the state x = (d, ḋ) and the action θ_act, as f32 bits.
//!
//! What is not the same, and why it does not matter: between trials the runner rests 500 ms
//! with torque off and the node puts the robot back on its initial step, where `learn` puts it
//! back at once behind a fresh bus; the runner's clock runs on across trials. Neither reaches
//! the controller: the robot is held still on the same initial step, the learner has finished
//! its updates when a trial ends, and the controller uses differences of times only. The trial
//! starts on a cycle whose COMMAND the boom board answers, as on `learn`'s fresh nodes.

mod learn_reference;
mod runner_rig;

use clap::Parser as _;
use footfall_controller::cli::Cli;
use footfall_controller::runner::{Pacing, TrialOutcome};
use footfall_firmware::safety::FaultCode;
use footfall_sim::can_node::MemoryBus;

use learn_reference::{Trial, assert_learned_something, bits, learn_trials};
use runner_rig::*;

/// The seed: `learn`'s first default seed.
const SEED: u64 = 1;
/// Trials compared: enough for the learner to have learned from several falls, few enough for a
/// few seconds of test.
const TRIALS: u32 = 10;

/// `footfall-controller --learn --lockstep --seed SEED --trials <trials> <args>` against the
/// node.
fn runner_trials(
    trials: u32,
    args: &[&str],
) -> (Vec<Trial>, footfall_controller::runner::RunReport) {
    let seed = SEED.to_string();
    let trials = trials.to_string();
    let cli = Cli::try_parse_from(
        [
            "footfall-controller",
            "--learn",
            "--lockstep",
            "--seed",
            &seed,
            "--trials",
            &trials,
        ]
        .iter()
        .chain(args),
    )
    .unwrap();
    let mut config = cli.args.config().unwrap();
    let placement = cli.args.placement(&config).unwrap();
    // A lockstep run must not depend on how the machine schedules the node's thread.
    config.pacing = Pacing::Lockstep {
        feedback_timeout: std::time::Duration::from_secs(5),
    };
    let bus = MemoryBus::new();
    let node = NodeThread::spawn(node(bus.port()), |_| {});
    let report = run(bus.port(), config, placement);
    node.finish();
    let trials = report
        .trials
        .iter()
        .map(|t| Trial {
            steps: t.steps,
            outcome: match t.outcome {
                TrialOutcome::Success => "Success".into(),
                TrialOutcome::Fell => "Fell".into(),
                TrialOutcome::Fault(code) => FaultCode::ALL
                    .into_iter()
                    .find(|c| c.code() == code)
                    .map_or_else(|| format!("fault {code}"), |c| format!("{c:?}")),
                other => format!("{other:?}"),
            },
            reward_bits: t.total_reward.to_bits(),
            periods: t.end_cycle.map_or(0, |end| end - t.start_cycle),
            sections: bits(
                report
                    .sections
                    .iter()
                    .filter(|s| s.trial == t.trial)
                    .map(|s| (s.x, s.theta_act_rad)),
            ),
        })
        .collect();
    (trials, report)
}

#[test]
fn the_runner_learning_on_the_bus_runs_the_trials_learn_runs_through_the_bus_bit_for_bit() {
    let (reference, report) = same_trials(TRIALS, &[], None);
    assert_eq!(report.feedback_timeouts, 0);
    assert_learned_something(&reference, SEED);
}

/// Runs `trials` trials in the runner (with `args`) and in learn (with `time_limit_s`), and
/// asserts that every one ended and that they are the same, trial for trial; gives learn's
/// trials and the runner's report.
fn same_trials(
    trials: u32,
    args: &[&str],
    time_limit_s: Option<f64>,
) -> (Vec<Trial>, footfall_controller::runner::RunReport) {
    let (runner, report) = runner_trials(trials, args);
    let (reference, _) = learn_trials(SEED, trials, time_limit_s);
    assert_eq!(report.trials_ended, trials);
    assert!(
        !report.halted,
        "the runner halted: fault {:?}",
        report.fault
    );
    for (n, (got, want)) in runner.iter().zip(&reference).enumerate() {
        assert_eq!(got, want, "trial {}: the runner, then learn", n + 1);
    }
    assert_eq!(runner.len(), reference.len());
    (reference, report)
}

/// With a time limit shorter than most trials (1 s; three steps take about 1.1 s), trials end
/// by it, on both sides after the same number of periods, and learning goes on the same.
#[test]
fn trials_that_reach_the_time_limit_end_alike_in_the_runner_and_in_learn() {
    const LIMITED: u32 = 6;
    let (reference, _) = same_trials(LIMITED, &["--trial-time-limit-s", "1"], Some(1.0));
    let limited = reference
        .iter()
        .filter(|t| t.outcome == "TimeLimit")
        .count();
    assert!(limited >= 2, "only {limited} trials reached the limit");
    assert!(
        reference
            .iter()
            .filter(|t| t.outcome == "TimeLimit")
            .all(|t| t.periods == 1000)
    );
}
