//! The controller on a Cortex-M4F computes, bit for bit, what the host build computes.
//!
//! `firmware/qemu/` replays a sensor log recorded from the simulator (its `fixtures/`) through
//! the policy-only and the learning controller on QEMU's `mps2-an386` and prints every tick's
//! torques as `f32` bit patterns. This test replays the same log through the same code built
//! for the host and compares the two outputs line by line.
//!
//! The Cortex-M7 build (`--features an500`, QEMU `mps2-an500`) runs the learner with the sparse
//! map (`replay::SparseReplayModels`) over several trials of the log and prints the learned state
//! after them; `FOOTFALL_QEMU_M7_ELF` names it, and the host's sparse learner is compared the same
//! way (and, on the host alone, with the dense one).
//!
//! QEMU runs when `FOOTFALL_QEMU_ELF` names the built `footfall-qemu-replay` (the `qemu` stage
//! of `.ci/run` builds it and sets it, with `FOOTFALL_QEMU_REQUIRED=1` so that a missing QEMU
//! fails rather than skips). `FOOTFALL_QEMU_PERTURB=1` flips one bit of one expected torque, to
//! see the comparison fail.

use std::process::Command;

use footfall_firmware::controller::TickOutput;
use footfall_firmware::learner::Models;
use footfall_firmware::rfwr::FieldStorage;
use footfall_hal::types::Command as MotorCommand;

#[path = "../../firmware/qemu/src/replay.rs"]
#[allow(dead_code, reason = "the recorder's writers are not used here")]
mod replay;

static SENSOR_LOG: &[u8] = include_bytes!("../../firmware/qemu/fixtures/sensor_log.ffsl");
static POLICY: &[u8] = include_bytes!("../../firmware/boards/nucleo-f446re/policy/default.fflp");

// A learner's tick as `push_line` writes it, counting its sections in `sections`; with
// `perturb`, the second section's first torque has its lowest bit flipped.
fn push_learner_line(
    text: &mut String,
    i: usize,
    out: &TickOutput,
    perturb: bool,
    sections: &mut u32,
) {
    let mut o = out.clone();
    if replay::tick_kind(&o) == b'S' {
        *sections += 1;
        if let (true, 2, MotorCommand::Torques(t)) = (perturb, *sections, &mut o.command) {
            t.0[0] = f32::from_bits(t.0[0].to_bits() ^ 1);
        }
    }
    push_line(text, i, &o);
}

fn push_line(text: &mut String, i: usize, out: &TickOutput) {
    let mut line = [0u8; replay::LINE_MAX];
    let n = replay::format_line(i, out, &mut line);
    text.push_str(std::str::from_utf8(&line[..n]).unwrap());
}

/// What the target prints, computed on the host; with `perturb`, the second section's first
/// torque of the learner case has its lowest bit flipped.
fn host_output(perturb: bool) -> String {
    let log = replay::Log::parse(SENSOR_LOG).expect("the fixture log parses");
    let mut models = Models::new_boxed(&replay::learner_config()).unwrap();
    let mut text = String::from("case policy\n");
    replay::load_policy(POLICY, &mut models.policy).expect("the board's default policy loads");
    replay::replay(
        &log,
        &mut replay::policy_controller(&models.policy),
        |i, o| push_line(&mut text, i, o),
    );

    text.push_str("case learner\n");
    let mut controller = replay::learner_controller(models).unwrap();
    let mut sections = 0;
    replay::replay(&log, &mut controller, |i, o| {
        push_learner_line(&mut text, i, o, perturb, &mut sections);
    });
    text.push_str("end\n");
    text
}

/// What the Cortex-M7 build prints, computed on the host with `models` (the map's fields in `F`): the
/// policy case, then [`replay::LEARNER_TRIALS`] trials of one learner, then its learned state;
/// with `perturb`, the first trial's second section's first torque has its lowest bit flipped.
fn host_output_m7<F: FieldStorage<4, 2>>(mut models: Box<Models<F>>, perturb: bool) -> String {
    let log = replay::Log::parse(SENSOR_LOG).expect("the fixture log parses");
    let mut text = String::from("case policy\n");
    replay::load_policy(POLICY, &mut models.policy).expect("the board's default policy loads");
    replay::replay(
        &log,
        &mut replay::policy_controller(&models.policy),
        |i, o| push_line(&mut text, i, o),
    );
    let mut controller = replay::learner_controller(models).unwrap();
    let mut sections = 0;
    for trial in 1..=replay::LEARNER_TRIALS {
        text.push_str(&format!("case learner trial {trial}\n"));
        replay::replay(&log, &mut controller, |i, o| {
            push_learner_line(&mut text, i, o, perturb, &mut sections);
        });
    }
    replay::write_state(&mut text, controller.placement().models()).unwrap();
    text.push_str("end\n");
    text
}

fn kinds(text: &str, case: &str) -> Vec<u8> {
    let body = text
        .split(&format!("case {case}\n"))
        .nth(1)
        .expect("the case is in the output");
    body.lines()
        .take_while(|l| !l.starts_with("case") && *l != "end")
        .map(|l| l.split(' ').nth(1).unwrap().as_bytes()[0])
        .collect()
}

#[test]
fn fixture_log_covers_touchdowns_sections_and_learning_updates() {
    let text = host_output(false);
    let learner = kinds(&text, "learner");
    let count = |k: u8| learner.iter().filter(|&&c| c == k).count();
    // Touchdowns reset the oscillator; sections after the first carry a reward and update the
    // map, value and policy (and the fall at the end updates the value once more).
    assert!(count(b'T') >= 3, "touchdowns: {}", count(b'T'));
    assert!(count(b'S') >= 3, "sections: {}", count(b'S'));
    assert!(
        learner.len() > 1000,
        "ticks: {}: too short a log",
        learner.len()
    );
    // The two cases differ (different θ_act), so each checks something the other does not.
    let policy_part = text.split("case learner\n").next().unwrap();
    let learner_part = text.split("case learner\n").nth(1).unwrap();
    assert_ne!(
        policy_part.lines().skip(1).collect::<Vec<_>>(),
        learner_part
            .lines()
            .take_while(|l| *l != "end")
            .collect::<Vec<_>>()
    );
}

#[test]
fn sensor_log_parser_refuses_damaged_logs_without_panicking() {
    use replay::{HEADER_LEN, Log, LogError, TICK_LEN};
    let log = Log::parse(SENSOR_LOG).unwrap();
    assert_eq!(SENSOR_LOG.len(), HEADER_LEN + log.len() * TICK_LEN);
    // Every truncation is refused (none is a whole log of fewer ticks: the count says).
    for len in 0..SENSOR_LOG.len() {
        assert!(
            Log::parse(&SENSOR_LOG[..len]).is_err(),
            "truncated to {len}"
        );
    }
    let mut longer = SENSOR_LOG.to_vec();
    longer.push(0);
    assert_eq!(Log::parse(&longer).unwrap_err(), LogError::TrailingBytes);
    let mut bad = SENSOR_LOG.to_vec();
    bad[0] ^= 0x20;
    assert_eq!(Log::parse(&bad).unwrap_err(), LogError::BadMagic);
    let mut bad = SENSOR_LOG.to_vec();
    bad[4] = 9;
    assert_eq!(
        Log::parse(&bad).unwrap_err(),
        LogError::UnsupportedVersion(9)
    );
    let mut bad = SENSOR_LOG.to_vec();
    bad[6] = 7;
    assert_eq!(Log::parse(&bad).unwrap_err(), LogError::BadTopology(7));
    // A tick count that overflows the length computation is refused, not wrapped.
    let mut bad = SENSOR_LOG.to_vec();
    bad[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
    assert_eq!(Log::parse(&bad).unwrap_err(), LogError::Truncated);
    assert!(log.sensors(log.len()).is_none());
}

/// Runs the ELF that `elf_var` names under `qemu-system-arm -cpu CPU -machine MACHINE` and
/// compares what it prints with `expected(perturb)`, line by line (`what` names the lines).
/// Skipped when the variable is unset or QEMU does not start, unless `FOOTFALL_QEMU_REQUIRED=1`.
fn target_prints_the_hosts(
    elf_var: &str,
    (cpu, machine, name): (&str, &str, &str),
    what: &str,
    expected: impl FnOnce(bool) -> String,
) {
    let required = std::env::var_os("FOOTFALL_QEMU_REQUIRED").is_some_and(|v| v == "1");
    let Some(elf) = std::env::var_os(elf_var) else {
        assert!(
            !required,
            "FOOTFALL_QEMU_REQUIRED=1 but {elf_var} is not set"
        );
        eprintln!("skipped: {elf_var} is not set (bash .ci/run qemu runs this)");
        return;
    };
    let perturb = std::env::var_os("FOOTFALL_QEMU_PERTURB").is_some_and(|v| v == "1");
    let expected = expected(perturb);
    // `timeout`: a target that hangs fails the test instead of stalling it.
    let run = Command::new("timeout")
        .args(["120", "qemu-system-arm", "-cpu", cpu, "-machine", machine])
        .args([
            "-nographic",
            "-semihosting-config",
            "enable=on,target=native",
            "-kernel",
        ])
        .arg(&elf)
        .output();
    let run = match run {
        Ok(run) => run,
        Err(e) => {
            assert!(!required, "qemu-system-arm did not start: {e}");
            eprintln!("skipped: qemu-system-arm did not start: {e}");
            return;
        }
    };
    assert!(
        run.status.success(),
        "the target failed ({}): {}{}",
        run.status,
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );
    let actual = String::from_utf8_lossy(&run.stdout);
    for (n, (a, e)) in actual.lines().zip(expected.lines()).enumerate() {
        assert_eq!(a, e, "line {n} ({what}): {name} left, host right");
    }
    assert_eq!(
        actual.lines().count(),
        expected.lines().count(),
        "the target printed a different number of lines"
    );
}

#[test]
fn cortex_m4f_torques_equal_the_host_builds_bit_for_bit() {
    target_prints_the_hosts(
        "FOOTFALL_QEMU_ELF",
        ("cortex-m4", "mps2-an386", "Cortex-M4F"),
        "tick index, kind, torque bits HipL KneeL HipR KneeR",
        host_output,
    );
}

#[test]
fn sparse_learner_over_the_fixture_learns_as_the_dense_one() {
    let sparse = host_output_m7(sparse_models(), false);
    let dense = host_output_m7(Models::new_boxed(&replay::learner_config()).unwrap(), false);
    assert_eq!(
        sparse, dense,
        "the sparse map's pool changed what was learned"
    );
    // Every trial learns from its transitions, and none is refused for want of room.
    for trial in 1..=replay::LEARNER_TRIALS {
        let learner = kinds(&sparse, &format!("learner trial {trial}"));
        assert!(
            learner.iter().filter(|&&k| k == b'S').count() >= 3,
            "trial {trial}: too few sections"
        );
    }
    let map = sparse
        .lines()
        .find(|l| l.starts_with("state map "))
        .expect("the learned state is printed");
    let fields: Vec<&str> = map.split(' ').collect();
    let trained: usize = fields[2].parse().unwrap();
    assert!(trained > 0 && trained <= replay::MAP_POOL, "{map}");
    assert_eq!(fields[3], "0", "updates skipped for want of room: {map}");
}

fn sparse_models() -> Box<replay::SparseReplayModels> {
    replay::SparseReplayModels::boxed(&replay::learner_config()).unwrap()
}

#[test]
fn cortex_m7_sparse_learner_equals_the_host_builds_bit_for_bit() {
    target_prints_the_hosts(
        "FOOTFALL_QEMU_M7_ELF",
        ("cortex-m7", "mps2-an500", "Cortex-M7"),
        "tick index, kind, torque bits HipL KneeL HipR KneeR; or the learned state",
        |perturb| host_output_m7(sparse_models(), perturb),
    );
}
