//! The learning run as a library: determinism, checkpoints and resuming.
//!
//! Few trials each (the learning itself is checked in `tests/tests/learning.rs`): what these
//! check holds from the first trial on.

use std::path::Path;

use footfall_firmware::controller::Outcome;
use footfall_firmware::params::{self, Contents, Target};
use footfall_sim::experiments::learn::{
    CheckpointWriter, LearnConfig, LearnError, SeedRun, TrialOutcome, TrialSummary, learn_seed,
    learner_path, records_path, walk_saved_policy,
};

fn records(run: &SeedRun) -> Vec<TrialSummary> {
    run.trials().to_vec()
}

fn straight(config: &LearnConfig, seed: u64, trials: u32) -> SeedRun {
    let mut run = SeedRun::new(config, seed).unwrap();
    for _ in 0..trials {
        run.run_trial().unwrap();
    }
    run
}

// At servo gains × 6 the untrained policy already walks (docs/choices.md, "Learning on this
// plant"): policies are kept from the first trial on. The policy checked every `interval` trials.
fn walking_from_the_start(interval: u32) -> LearnConfig {
    LearnConfig {
        check_interval_trials: interval,
        ..LearnConfig::section_iv_a()
            .with_servo_gain_scale(6.0)
            .unwrap()
    }
}

fn resumed(config: &LearnConfig, seed: u64, dir: &Path) -> SeedRun {
    SeedRun::resume(config, seed, dir)
        .unwrap()
        .expect("a checkpoint is there")
}

#[test]
fn the_same_seed_gives_bit_identical_trials_and_models() {
    let config = LearnConfig::section_iv_a();
    let mut calls = 0;
    let a = learn_seed(&config, 7, 20, |_| calls += 1).unwrap();
    let b = learn_seed(&config, 7, 20, |_| {}).unwrap();
    assert_eq!(calls, 20, "on_trial runs once per trial");
    assert_eq!(a.trials.len(), 20);
    // Bit equality of every float in the records (PartialEq on f32 is exact) and of the models.
    assert_eq!(a.trials, b.trials);
    assert_eq!(
        a.encode(&config, Contents::ALL).unwrap(),
        b.encode(&config, Contents::ALL).unwrap()
    );
    // The check can fail: another seed explores otherwise.
    let c = learn_seed(&config, 8, 20, |_| {}).unwrap();
    assert_ne!(a.trials, c.trials);
}

#[test]
fn a_resumed_run_equals_one_never_interrupted() {
    let config = LearnConfig::section_iv_a();
    let dir = tempfile::tempdir().unwrap();
    let first = straight(&config, 3, 10);
    first.save_checkpoint(dir.path()).unwrap();
    drop(first);

    let mut second = resumed(&config, 3, dir.path());
    assert_eq!(second.trials_done(), 10);
    for _ in 0..10 {
        second.run_trial().unwrap();
    }
    let reference = straight(&config, 3, 20);
    assert_eq!(records(&second), records(&reference));
    assert_eq!(second.encode().unwrap(), reference.encode().unwrap());
}

#[test]
fn a_checkpoint_holds_the_blob_with_every_model_and_the_records() {
    let config = LearnConfig::section_iv_a();
    let dir = tempfile::tempdir().unwrap();
    let run = straight(&config, 5, 3);
    run.save_checkpoint(dir.path()).unwrap();
    let blob = std::fs::read(learner_path(dir.path(), 5)).unwrap();
    let loaded = params::decode(&blob, config.fingerprint(), Target::None).unwrap();
    assert_eq!(loaded.trials, 3);
    assert_eq!(loaded.contents, Contents::ALL);
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(records_path(dir.path(), 5)).unwrap()).unwrap();
    assert_eq!(json["trials"].as_array().unwrap().len(), 3);
    // Trial 1 is a figure trial (Fig. 8): its frames are kept with the records.
    assert_eq!(json["frames"][0]["trial"], 1);
    // Nothing temporary is left behind.
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn records_a_trial_ahead_of_the_blob_are_dropped_on_resume() {
    // A run killed between writing the records of trial 5 and the blob of trial 5.
    let config = LearnConfig::section_iv_a();
    let (ahead, behind) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let mut run = straight(&config, 2, 4);
    run.save_checkpoint(behind.path()).unwrap();
    run.run_trial().unwrap();
    run.save_checkpoint(ahead.path()).unwrap();
    std::fs::copy(
        records_path(ahead.path(), 2),
        records_path(behind.path(), 2),
    )
    .unwrap();

    let mut resumed = resumed(&config, 2, behind.path());
    assert_eq!(resumed.trials_done(), 4);
    resumed.run_trial().unwrap();
    assert_eq!(records(&resumed), records(&run));
}

#[test]
fn a_checkpoint_of_other_settings_or_a_corrupt_blob_is_refused() {
    let config = LearnConfig::section_iv_a();
    let dir = tempfile::tempdir().unwrap();
    straight(&config, 1, 2).save_checkpoint(dir.path()).unwrap();

    let mut downhill = config.clone();
    downhill.slope_rad = 1f64.to_radians();
    let err = SeedRun::resume(&downhill, 1, dir.path()).err().unwrap();
    assert!(
        matches!(err, LearnError::Checkpoint { .. }) && err.to_string().contains("other settings"),
        "{err}"
    );
    // Another seed's checkpoint is absent, not wrong.
    assert!(SeedRun::resume(&config, 9, dir.path()).unwrap().is_none());

    let path = learner_path(dir.path(), 1);
    let mut blob = std::fs::read(&path).unwrap();
    let mid = blob.len() / 2;
    blob[mid] ^= 0x40;
    std::fs::write(&path, &blob).unwrap();
    let err = SeedRun::resume(&config, 1, dir.path()).err().unwrap();
    assert!(err.to_string().contains("corrupted"), "{err}");

    // A policy with no records beside it is not a checkpoint.
    std::fs::remove_file(records_path(dir.path(), 1)).unwrap();
    let err = SeedRun::resume(&config, 1, dir.path()).err().unwrap();
    assert!(
        err.to_string().contains("without its trial records"),
        "{err}"
    );
}

#[test]
fn trials_are_numbered_and_explore_as_eq_14_says() {
    for (config, sigma_of) in [
        // The paper's σ = (100 − N)/100 + 0.1.
        (
            LearnConfig::as_printed(),
            (|n| (100.0 - n) / 100.0 + 0.1) as fn(f32) -> f32,
        ),
        // This project's: σ = 0.2 (50 − N)/50 + 0.01.
        (LearnConfig::section_iv_a(), |n| {
            0.2 * (50.0 - n) / 50.0 + 0.01
        }),
    ] {
        trials_explore_and_pay_as_configured(&config, sigma_of);
    }
}

fn trials_explore_and_pay_as_configured(config: &LearnConfig, sigma_of: fn(f32) -> f32) {
    let run = straight(config, 4, 3);
    for (i, t) in run.trials().iter().enumerate() {
        let n = i as u32 + 1;
        assert_eq!(t.trial, n);
        let sigma = sigma_of(n as f32);
        assert!((t.exploration_std_rad - sigma).abs() < 1e-6, "trial {n}");
        assert!(t.duration_s > 0.0 && t.duration_s <= config.max_trial_duration_s);
        // 0.1 per section after the first, −1 at a fall (and nothing else).
        let fall = match t.outcome {
            TrialOutcome::Fell => -1.0,
            TrialOutcome::Success | TrialOutcome::TimeLimit => 0.0,
            // The controller's accounting of a fault is its own (tested there).
            TrialOutcome::Fault(_) => continue,
        };
        let paid = 0.1 * t.sections.saturating_sub(1) as f32;
        assert!(
            (t.reward - (paid + fall)).abs() < 1e-4,
            "trial {n}: reward {} for {} sections and {:?}",
            t.reward,
            t.sections,
            t.outcome
        );
    }
}

#[test]
fn the_checkpoint_writer_lands_the_newest_checkpoint_and_reports_a_failed_write() {
    let config = LearnConfig::section_iv_a();
    let dir = tempfile::tempdir().unwrap();
    let writer = CheckpointWriter::new(dir.path());
    let mut run = SeedRun::new(&config, 6).unwrap();
    std::thread::scope(|scope| {
        scope.spawn(|| writer.run());
        for _ in 0..3 {
            run.run_trial().unwrap();
            writer.submit(run.checkpoint().unwrap()).unwrap();
        }
        writer.flush(6, 3).unwrap();
        writer.close();
    });
    assert!(!writer.is_busy(6));
    let resumed = resumed(&config, 6, dir.path());
    assert_eq!(records(&resumed), records(&run));

    // Into a directory that is not there: the write fails, and the learner hears of it.
    let missing = dir.path().join("not").join("there");
    let writer = CheckpointWriter::new(&missing);
    std::thread::scope(|scope| {
        scope.spawn(|| writer.run());
        writer.submit(run.checkpoint().unwrap()).unwrap();
        let err = writer.flush(6, 3).unwrap_err();
        assert!(err.to_string().contains("not"), "{err}");
        assert!(writer.submit(run.checkpoint().unwrap()).is_err());
        writer.close();
    });
}

#[test]
fn the_kept_policy_survives_a_resume_and_a_kill_between_records_and_blob() {
    // Policies kept from the first trial on, each trial's checked.
    let config = walking_from_the_start(1);
    let (ahead, behind) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let mut run = straight(&config, 2, 4);
    let at_four = run.board_policy().unwrap();
    run.save_checkpoint(behind.path()).unwrap();
    run.run_trial().unwrap();
    let at_five = run.board_policy().unwrap();
    run.save_checkpoint(ahead.path()).unwrap();
    assert_eq!((at_four.0.trial, at_five.0.trial), (4, 5));
    std::fs::copy(
        records_path(ahead.path(), 2),
        records_path(behind.path(), 2),
    )
    .unwrap();

    // The records hold the kept policies of trials 4 and 5; the blob is of trial 4.
    let mut resumed = resumed(&config, 2, behind.path());
    assert_eq!(resumed.board_policy().unwrap(), at_four);
    // Trial 4's kept policy came back from the records (the final policy of trial 4 is the
    // same policy, so only the records tell it was read), trial 5's was dropped.
    let records: serde_json::Value =
        serde_json::from_slice(&resumed.checkpoint().unwrap().records).unwrap();
    let kept = records["kept"].as_array().unwrap();
    assert_eq!(kept.last().unwrap()["trial"], 4);
    assert_eq!(
        kept.last().unwrap()["blob"].as_str().unwrap(),
        hex::encode(&at_four.1)
    );
    resumed.run_trial().unwrap();
    assert_eq!(resumed.board_policy().unwrap(), at_five);
    // The kept blob is a policy that walks, walked from the file's bytes alone.
    let walk = walk_saved_policy(&config, &at_five.1, config.max_trial_duration_s).unwrap();
    assert_eq!(
        (walk.steps, walk.outcome),
        (at_five.0.check.steps, Some(Outcome::Success))
    );

    // Records whose kept policy is not the one of its trial are refused, naming the file.
    let path = records_path(ahead.path(), 2);
    let mut json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    json["kept"][1]["trial"] = 3.into();
    std::fs::write(&path, serde_json::to_vec(&json).unwrap()).unwrap();
    let err = SeedRun::resume(&config, 2, ahead.path()).err().unwrap();
    assert!(
        err.to_string().contains("kept policy of trial 3")
            && err.to_string().contains("trials-2.json"),
        "{err}"
    );
}

#[test]
fn the_policy_is_checked_at_its_interval_and_after_the_last_trial_learning_unchanged() {
    // Every check keeps a policy.
    let (every, sparse) = (walking_from_the_start(1), walking_from_the_start(3));
    let reference = straight(&every, 5, 5);
    let mut run = straight(&sparse, 5, 5);
    // Mid-run the board's policy is the newest checked one: trial 3's.
    assert_eq!(run.board_policy().unwrap().0.trial, 3);
    run.check_last_trial().unwrap();
    // Checking twice checks once.
    run.check_last_trial().unwrap();
    let checked: Vec<u32> = run
        .trials()
        .iter()
        .filter(|t| t.policy.is_some())
        .map(|t| t.trial)
        .collect();
    assert_eq!(checked, [3, 5]);
    // The checks are the reference's, and everything else, the models included, is the same:
    // checking less changes no learning.
    for (a, b) in run.trials().iter().zip(reference.trials()) {
        if a.policy.is_some() {
            assert_eq!(a, b);
        } else {
            assert_eq!(
                a,
                &TrialSummary {
                    policy: None,
                    ..b.clone()
                }
            );
        }
    }
    assert_eq!(run.encode().unwrap(), reference.encode().unwrap());
    assert_eq!(
        run.board_policy().unwrap(),
        reference.board_policy().unwrap()
    );
    // A run that goes on, in memory or resumed from the checkpoint of its last trial, checks
    // as one that never stopped: trial 5's check was the last trial's, and is dropped.
    let dir = tempfile::tempdir().unwrap();
    run.save_checkpoint(dir.path()).unwrap();
    let mut resumed = resumed(&sparse, 5, dir.path());
    let result = run.into_result().unwrap();
    assert_eq!(result.board_policy.trial, 5);
    let mut on = straight(&sparse, 5, 5);
    on.check_last_trial().unwrap();
    on.run_trial().unwrap();
    resumed.run_trial().unwrap();
    let six = straight(&sparse, 5, 6);
    assert_eq!(records(&on), records(&six));
    assert_eq!(records(&resumed), records(&six));
    assert!(
        six.trials()
            .iter()
            .all(|t| t.policy.is_some() == (t.trial % 3 == 0))
    );
    assert_eq!(on.board_policy().unwrap().0.trial, 6);
    // Resumed where it stopped, it checks its last trial again, to the same result.
    let mut again = SeedRun::resume(&sparse, 5, dir.path()).unwrap().unwrap();
    assert!(again.trials()[4].policy.is_none());
    again.check_last_trial().unwrap();
    assert_eq!(
        again.into_result().unwrap().board_policy,
        result.board_policy
    );
    // An interval of 0 is refused, saying what to give.
    let err = SeedRun::new(&walking_from_the_start(0), 5).err().unwrap();
    assert!(err.to_string().contains("at least 1"), "{err}");
}

#[test]
fn when_the_last_policy_falls_the_board_gets_the_newest_since_the_last_check_that_walks() {
    // At servo gains × 6 on the one robot, seed 7's policies walk after trials 1 and 2 and fall
    // after trial 3 (checked after every trial).
    let one_robot = |interval| LearnConfig {
        envelope: footfall_sim::envelope::Envelope::none(),
        ..walking_from_the_start(interval)
    };
    let (every, sparse) = (one_robot(1), one_robot(10));
    let reference = straight(&every, 7, 3);
    let walks: Vec<bool> = reference
        .trials()
        .iter()
        .map(|t| t.policy.unwrap().walks)
        .collect();
    assert_eq!(walks, [true, true, false]);
    let mut run = straight(&sparse, 7, 3);
    assert!(run.trials().iter().all(|t| t.policy.is_none()));
    let dir = tempfile::tempdir().unwrap();
    run.save_checkpoint(dir.path()).unwrap();
    run.check_last_trial().unwrap();
    // Trial 3's falls, trial 2's walks: the search stops there, trial 1 is not walked.
    let checked: Vec<Option<_>> = run.trials().iter().map(|t| t.policy).collect();
    let expected: Vec<Option<_>> = reference.trials().iter().map(|t| t.policy).collect();
    assert_eq!(checked, [None, expected[1], expected[2]]);
    let board = run.board_policy().unwrap();
    assert_eq!(board, reference.board_policy().unwrap());
    assert_eq!(board.0.trial, 2);
    // Resumed from the checkpoint before the search (its policies since the last check kept
    // in it), it finds the same; run on, it drops the search's checks.
    let resumed = resumed(&sparse, 7, dir.path());
    assert_eq!(resumed.into_result().unwrap().board_blob, board.1);
    run.run_trial().unwrap();
    assert_eq!(records(&run), records(&straight(&sparse, 7, 4)));
}

/// The learning profile's servo saturates at the robot's 5 N·m: the simulated motors never clip
/// a command the controller did not know about. The reference is the servo as it was before
/// (30 N·m for scaled gains): the same trial then has the plant clip at its push-offs.
#[test]
fn the_servo_saturates_where_the_motors_do_so_the_plant_never_clips_a_command() {
    use footfall_firmware::controller::Controller;
    use footfall_firmware::learner::{Policy, PolicyOnly};
    use footfall_hal::types::Command;
    use footfall_sim::experiments::walk::{ground_sim, run_trial};
    use footfall_sim::robot::SimRobot;

    let config = LearnConfig::section_iv_a();
    let limits = config.model.torque_limits_nm();
    assert_eq!(
        config.controller.servo.torque_limit_nm.map(f32::to_bits),
        limits.map(f32::to_bits),
        "the servo's limits are the robot's"
    );
    // The untrained policy's first trial (it falls within a few steps, pushing off hard).
    let walk = |servo_limit_nm: [f32; 4]| {
        let step = config.initial_step;
        let initial = step.state(&config.model, 0.0);
        let mut robot = SimRobot::new(ground_sim(config.model.clone(), 0.0, initial)).unwrap();
        let mut controller_config = config.controller;
        controller_config.servo.torque_limit_nm = servo_limit_nm;
        let policy = Box::new(Policy::new(config.learner.state_grid).unwrap());
        let placement = PolicyOnly::new(policy, config.learner.action_range_rad());
        let mut controller = Controller::new(controller_config, placement);
        let (mut saturated, mut clipped, mut ticks) = (0u32, 0u32, 0u32);
        run_trial(
            &mut robot,
            &mut controller,
            step.trial_start(),
            5.0,
            |view| {
                ticks += 1;
                if let Command::Torques(t) = view.command
                    && t.0.iter().zip(limits).any(|(nm, limit)| nm.abs() >= limit)
                {
                    saturated += 1;
                }
                if view.robot.torque_limited().iter().any(|&c| c) {
                    clipped += 1;
                }
            },
        )
        .unwrap();
        (saturated, clipped, ticks)
    };
    let (saturated, clipped, ticks) = walk(limits);
    println!(
        "robot's limits: {saturated} of {ticks} ticks saturated in the servo, {clipped} clipped by the motors"
    );
    assert!(saturated > 0, "the push-offs reach the limit");
    assert_eq!(clipped, 0, "no command beyond what the motors deliver");
    let (_, clipped_before, ticks_before) = walk([30.0; 4]);
    println!("30 N·m: {clipped_before} of {ticks_before} ticks clipped by the motors");
    assert!(
        clipped_before > 0,
        "with the old limit the motors clipped silently"
    );
}

/// Learning through the bus (`--sensing bus`) is as deterministic as learning on ideal readings:
/// a resumed run equals a straight one, since each trial starts behind a fresh bus. And it is
/// not ideal sensing: the same seed's trials differ (the readings are one period old and
/// quantised).
#[test]
fn learning_through_the_bus_resumes_bit_identically_and_differs_from_ideal_sensing() {
    use footfall_sim::experiments::walk::Sensing;
    let config = LearnConfig {
        sensing: Sensing::Bus,
        ..LearnConfig::section_iv_a()
    };
    let dir = tempfile::tempdir().unwrap();
    let first = straight(&config, 3, 4);
    first.save_checkpoint(dir.path()).unwrap();
    drop(first);
    let mut second = resumed(&config, 3, dir.path());
    for _ in 0..4 {
        second.run_trial().unwrap();
    }
    let reference = straight(&config, 3, 8);
    assert_eq!(records(&second), records(&reference));
    assert_eq!(second.encode().unwrap(), reference.encode().unwrap());
    let ideal = LearnConfig {
        sensing: Sensing::Ideal,
        ..LearnConfig::section_iv_a()
    };
    let ideal = straight(&ideal, 3, 8);
    assert_ne!(records(&ideal), records(&reference));
}

#[test]
fn each_trial_learns_on_the_robot_the_envelope_draws_for_it() {
    use footfall_sim::envelope::{Envelope, Resample};
    let across = LearnConfig::section_iv_a();
    assert!(
        !across.envelope.is_none(),
        "the default learns across an envelope"
    );
    let one = LearnConfig {
        envelope: Envelope::none(),
        ..across.clone()
    };
    let a = straight(&across, 4, 4);
    let b = straight(&one, 4, 4);
    // Every trial records its robot: the envelope's draw for (seed, trial), each another.
    let robots: Vec<_> = a.trials().iter().map(|t| t.robot.expect("drawn")).collect();
    for (n, robot) in robots.iter().enumerate() {
        assert_eq!(
            *robot,
            across.envelope.sample(4, n as u64),
            "trial {}",
            n + 1
        );
    }
    assert!(robots.windows(2).all(|w| w[0] != w[1]), "{robots:?}");
    assert!(b.trials().iter().all(|t| t.robot.is_none()));
    // The same seed explores the same way on both; the robots differ, so the trials do.
    let walked = |run: &SeedRun| -> Vec<(u32, f64)> {
        run.trials()
            .iter()
            .map(|t| (t.steps, t.distance_m))
            .collect()
    };
    assert_ne!(walked(&a), walked(&b));
    // One robot per seed: every trial's draw is the first.
    let per_seed = LearnConfig {
        envelope: Envelope {
            resample: Resample::Seed,
            ..across.envelope
        },
        ..across.clone()
    };
    let c = straight(&per_seed, 4, 2);
    let first = per_seed.envelope.sample(4, 0);
    assert!(c.trials().iter().all(|t| t.robot == Some(first)));
}
