//! `summary.json` made of the seeds' results ([`summarize`]), and its table.

use std::fmt::Write as _;

use super::*;
use crate::experiments::stability;

/// The summary of `results`, learned with `config` for `trials` trials each.
pub fn summarize(
    config: &LearnConfig,
    trials: u32,
    results: &[SeedResult],
    total_s: f64,
) -> Summary {
    let seeds: Vec<SeedSummary> = results
        .iter()
        .map(|r| SeedSummary {
            seed: r.seed,
            first_success: r.first_success,
            acquisition: r.acquisition,
            successes: r.trials.iter().filter(|t| t.succeeded()).count() as u32,
            final_stability: r.trials.last().and_then(|t| t.stability),
            board_policy: r.board_policy,
            trials: r.trials.clone(),
        })
        .collect();
    Summary {
        format: SUMMARY_FORMAT,
        experiment: "learn".into(),
        settings: settings(config, trials),
        aggregate: aggregate(&seeds),
        wall_time: WallTime {
            total_s,
            seeds: results
                .iter()
                .map(|r| SeedWall {
                    seed: r.seed,
                    learning_s: r.wall_s,
                })
                .collect(),
        },
        seeds,
        shard: None,
    }
}

/// The statistics over `seeds` of a summary.
pub fn aggregate(seeds: &[SeedSummary]) -> Aggregate {
    let mut acquired: Vec<u32> = seeds.iter().filter_map(|s| s.acquisition).collect();
    acquired.sort_unstable();
    let mean = (!acquired.is_empty())
        .then(|| acquired.iter().map(|&a| f64::from(a)).sum::<f64>() / acquired.len() as f64);
    let median = (!acquired.is_empty()).then(|| {
        let n = acquired.len();
        if n % 2 == 1 {
            f64::from(acquired[n / 2])
        } else {
            0.5 * (f64::from(acquired[n / 2 - 1]) + f64::from(acquired[n / 2]))
        }
    });
    Aggregate {
        acquired: acquired.len() as u32,
        not_acquired: seeds
            .iter()
            .filter(|s| s.acquisition.is_none())
            .map(|s| s.seed)
            .collect(),
        mean_acquisition: mean,
        median_acquisition: median,
        worst_acquisition: acquired.last().copied(),
        stable_after_learning: seeds
            .iter()
            .filter(|s| {
                s.final_stability.is_some_and(|e| {
                    e.at == stability::EvaluatedAt::FixedPoint && e.spectral_radius() < 1.0
                })
            })
            .count() as u32,
        board_policies_walking: seeds.iter().filter(|s| s.board_policy.check.walks).count() as u32,
        final_policies_walking: seeds
            .iter()
            .filter(|s| {
                s.trials
                    .last()
                    .is_some_and(|t| t.policy.is_some_and(|p| p.walks))
            })
            .count() as u32,
    }
}

// The settings of a run of `config` for `trials` trials each.
fn settings(config: &LearnConfig, trials: u32) -> Settings {
    Settings {
        robot: config.model.name.clone(),
        slope_deg: config.slope_rad.to_degrees(),
        omega_rad_s: config.controller.oscillator.omega_init_rad_s,
        servo_k_nm_per_rad: {
            let servo = &config.controller.servo;
            [
                servo.hip.k_nm_per_rad,
                servo.swing_knee.k_nm_per_rad,
                servo.stance_knee.k_nm_per_rad,
            ]
        },
        sigma_decay_rad: config.learner.exploration.decay_std_rad,
        sigma_decay_trials: config.learner.exploration.decay_trials,
        sigma_min_rad: config.learner.exploration.min_std_rad,
        alpha: config.learner.alpha,
        gamma: config.learner.gamma,
        start_speed_m_s: config.initial_step.forward_velocity_m_s,
        value_policy_p_init: config.learner.state_grid.p_init,
        sensing: config.sensing,
        sensors: Some(config.sensing.sensors(0)),
        envelope: config.envelope,
        estimation: config.controller.estimator.estimation,
        check_interval_trials: config.check_interval_trials,
        steps_per_trial: config.controller.gait.steps_per_trial,
        trials,
        acquisition_run: ACQUISITION_RUN,
        config: config.identity(),
        stability_method: "eq. (21) with the executed (clamped) action, at the fixed point of the learned map under the learned policy found by Newton from the mean section state of the trial, or else from up to 16 of its section states, if it lies within two grid steps of the trial's section states (at = fixed_point), else at that mean (at = mean_section_state); null where less than half of the map's or the policy's activation comes from trained fields".into(),
    }
}

/// The table `learn` prints at the end.
pub fn table(summary: &Summary) -> String {
    let mut out = String::new();
    let cell = |v: Option<u32>| v.map_or("—".to_string(), |v| v.to_string());
    let _ = writeln!(
        out,
        "{:>6}  {:>13}  {:>11}  {:>9}  {:>14}  {:>17}  {:>9}",
        "seed",
        "first success",
        "acquisition",
        "successes",
        "final max |λ|",
        "board policy",
        "wall s"
    );
    for (s, w) in summary.seeds.iter().zip(&summary.wall_time.seeds) {
        let lambda = s.final_stability.map_or("—".to_string(), |e| {
            let at = match e.at {
                stability::EvaluatedAt::FixedPoint => "x*",
                stability::EvaluatedAt::MeanSectionState => "x̄",
            };
            format!("{:.3} at {at}", e.spectral_radius())
        });
        let board = &s.board_policy;
        let walks = if board.check.walks {
            format!("trial {}, {:.1} m", board.trial, board.check.distance_m)
        } else {
            format!("none; {} steps", board.check.steps)
        };
        let _ = writeln!(
            out,
            "{:>6}  {:>13}  {:>11}  {:>9}  {:>14}  {:>17}  {:>9.1}",
            s.seed,
            cell(s.first_success),
            cell(s.acquisition),
            format!("{}/{}", s.successes, s.trials.len()),
            lambda,
            walks,
            w.learning_s
        );
    }
    let a = &summary.aggregate;
    let _ = writeln!(
        out,
        "acquired: {}/{} seeds; acquisition trial mean {}, median {}, worst {}; stable (max |λ| < 1 at x*) after learning: {}; policy walks without noise: {} final, {} for a board",
        a.acquired,
        summary.seeds.len(),
        a.mean_acquisition.map_or("—".into(), |m| format!("{m:.1}")),
        a.median_acquisition
            .map_or("—".into(), |m| format!("{m:.1}")),
        cell(a.worst_acquisition),
        a.stable_after_learning,
        a.final_policies_walking,
        a.board_policies_walking
    );
    out
}
