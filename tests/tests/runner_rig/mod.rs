//! The rig the runner tests share (`runner_memory.rs` on the in-memory bus, `hil_runner.rs` on
//! vcan): the firmware runner and the simulated 5-link robot as bus nodes, walking a policy.
//!
//! The policy: a constant θ_act in the shape of a learned policy blob
//! (`runner::constant_policy_blob`), with the servo gains ×6: a policy whose behaviour is known
//! without a learning run (docs/choices.md, "Learning on this plant"). A constant θ_act of
//! −0.2 rad walks forward 50 steps, one step per half cycle of the oscillator: 7.4 m in process, 13.2 m
//! over the bus, whose one-period latency changes the gait (at ×10 the 50 steps of most
//! constants are a shuffle on the spot, under 1 m). Each test checks in process that its policy
//! walks before it relies on it.
#![allow(dead_code)]

#[cfg(feature = "vcan")]
pub mod vcan;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use footfall_controller::runner::{
    Limits, Pacing, Placement, RunReport, Runner, RunnerConfig, SectionRecord, TrialRecord,
    constant_policy_blob,
};
use footfall_firmware::controller::{ControllerConfig, FixedPlacement, Outcome};
use footfall_firmware::profile::Profile;
use footfall_hal::bus::StampedReceive;
use footfall_hal::drives::description::RobotBus;
use footfall_hal::protocol::{CommandRepr, HeartbeatRepr, Message, NodeState, RawFrame};
use footfall_sim::can_node::{CanNode, NodeConfig, NodeError, TrialReset};
use footfall_sim::experiments::walk::{InitialStep, drive_sim, walk_once};
use footfall_sim::model::RobotModel;

/// The servo gain scale under which a constant θ_act walks (docs/choices.md, "Learning on this plant").
pub const GAIN_SCALE: f32 = 6.0;
/// The policy the runner starts with, rad: 50 steps, 7.4 m in process, 13.2 m over the bus.
pub const THETA_A_RAD: f32 = -0.2;
/// The policy sent over the bus, rad: 50 steps over the bus. Read through Footfall's drives
/// (their velocity estimate) by the controller's estimator, constant policies from −0.26 to
/// −0.18 rad walk 50 steps forward (11.8–12.5 m over the in-memory bus), −0.17 and −0.16 fall
/// (18 and 39 steps), −0.15 to −0.10 walk 50 steps short (3–6 m): −0.23 lies inside the first.
pub const THETA_B_RAD: f32 = -0.23;
/// Less than this in 50 steps is not walking (a shuffle covers under 1 m), m.
pub const WALKED_50_STEPS_M: f64 = 5.0;
/// How close a constant policy's A(x) is to its constant: the RFWR's weighted mean of equal
/// offsets, in f32.
pub const POLICY_TOLERANCE_RAD: f32 = 1e-5;
/// Torque-off periods after which the node puts the robot back (the CLI's default, 100 ms).
pub const RESET_AFTER_PERIODS: u32 = 100;

/// The `learning` profile with the gains ×6, as `footfall-controller --servo-gain-scale 6` has it.
pub fn profile() -> Profile {
    Profile::learning().with_servo_gain_scale(GAIN_SCALE)
}

/// The 5-link controller with the gains ×6.
pub fn controller_config() -> ControllerConfig {
    profile().controller
}

/// The runner in lockstep with `limits`. The feedback timeout is long: a lockstep run must not
/// depend on how the machine schedules the node's thread (a silent node waits it out).
pub fn runner_config(limits: Limits, feedback_timeout: Duration) -> RunnerConfig {
    let mut config = RunnerConfig::of_profile(profile());
    config.pacing = Pacing::Lockstep { feedback_timeout };
    config.limits = limits;
    config
}

/// The blob of the constant policy `theta_act_rad`.
pub fn policy_blob(theta_act_rad: f32) -> Vec<u8> {
    let config = RunnerConfig::of_profile(profile());
    constant_policy_blob(&config, theta_act_rad).unwrap()
}

/// A fresh, empty directory for the test `name` under the system's temporary directory.
pub fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("footfall-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// [`policy_blob`] of `theta_act_rad` written to `dir/policy.bin`, for `footfall-controller
/// --policy`.
pub fn policy_file(dir: &std::path::Path, theta_act_rad: f32) -> std::path::PathBuf {
    let policy = dir.join("policy.bin");
    std::fs::write(&policy, policy_blob(theta_act_rad)).unwrap();
    policy
}

/// A policy-only placement loaded from [`policy_blob`].
pub fn placement(config: &RunnerConfig, theta_act_rad: f32) -> Placement {
    let mut placement = Placement::policy_only(&config.learner).unwrap();
    placement
        .load(&policy_blob(theta_act_rad), config.fingerprint())
        .unwrap();
    placement
}

/// The simulated robot on its initial step as bus nodes in lockstep, with trial resets.
pub fn node<C: StampedReceive>(can: C) -> CanNode<C> {
    five_link_node(can, None)
}

/// [`node`] behind the drives `robot` describes (their protocols, identifiers and buses).
pub fn drives_node<C: StampedReceive>(can: C, robot: RobotBus) -> CanNode<C> {
    five_link_node(can, Some(robot))
}

fn five_link_node<C: StampedReceive>(can: C, robot: Option<RobotBus>) -> CanNode<C> {
    let model = RobotModel::five_link();
    let initial = InitialStep::default().state(&model, 0.0);
    let sim = drive_sim(model, 0.0, initial).unwrap();
    let mut node = CanNode::new(can, sim, NodeConfig::default());
    if let Some(robot) = robot {
        node = node.with_robot_bus(robot).unwrap();
    }
    node.with_trial_reset(TrialReset {
        initial,
        after_torque_off_periods: RESET_AFTER_PERIODS,
    })
    .unwrap()
}

/// The same trial in process, no bus: the constant placement from the initial step, gains ×6.
/// Returns the steps and the outcome.
pub fn in_process_steps(theta_act_rad: f32) -> (u32, Option<Outcome>) {
    let (steps, outcome, _) = in_process_walk(theta_act_rad);
    (steps, outcome)
}

/// [`in_process_steps`] and the distance the hip covered, m.
pub fn in_process_walk(theta_act_rad: f32) -> (u32, Option<Outcome>, f64) {
    let model = RobotModel::five_link();
    let (record, _, robot) = walk_once(
        model,
        0.0,
        controller_config(),
        FixedPlacement { theta_act_rad },
        &InitialStep::default(),
        60.0,
    )
    .unwrap();
    (record.steps, record.outcome, robot.world().state().q[0])
}

/// The precondition of every walk over a bus: `theta_act_rad` walks forward 50 steps in
/// process, with no bus at all.
pub fn assert_walks_in_process(theta_act_rad: f32) {
    let (steps, outcome, walked_m) = in_process_walk(theta_act_rad);
    assert_eq!(
        (steps, outcome),
        (50, Some(Outcome::Success)),
        "the policy does not walk 50 steps in process"
    );
    assert!(
        walked_m > WALKED_50_STEPS_M,
        "50 steps cover only {walked_m} m"
    );
}

/// A node loop in a thread: polls until stopped, calling `after_command` after every poll that
/// handled a COMMAND (to silence a drive, inject a frame, …).
pub struct NodeThread<C: StampedReceive> {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<Result<CanNode<C>, String>>,
}

impl<C: StampedReceive + Send + 'static> NodeThread<C>
where
    C::Error: std::fmt::Debug,
{
    /// Starts `node`.
    pub fn spawn(
        mut node: CanNode<C>,
        mut after_command: impl FnMut(&mut CanNode<C>) + Send + 'static,
    ) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let handle = std::thread::spawn(move || {
            while !flag.load(Ordering::Relaxed) {
                match node.poll() {
                    Ok(0) => std::thread::sleep(Duration::from_micros(20)),
                    Ok(_) => after_command(&mut node),
                    Err(NodeError::Can(e)) => return Err(format!("node: CAN error {e:?}")),
                    Err(e) => return Err(format!("node: {e}")),
                }
            }
            Ok(node)
        });
        NodeThread { stop, handle }
    }

    /// Stops the loop and gives the node back.
    pub fn finish(self) -> CanNode<C> {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().expect("node thread").expect("node loop")
    }
}

/// Runs the runner to its limit in this thread.
pub fn run<C: StampedReceive>(can: C, config: RunnerConfig, placement: Placement) -> RunReport {
    let mut runner = Runner::new(can, config, placement);
    runner
        .run(&AtomicBool::new(false), |_, _| {})
        .expect("runner")
}

/// What a COMMAND frame says, if the frame is one.
pub fn command_of(frame: &RawFrame) -> Option<CommandRepr> {
    match Message::parse(frame) {
        Ok(Message::Command(c)) => Some(c),
        _ => None,
    }
}

/// Where in `log` the first heartbeat saying Boot is (a node restarted).
pub fn first_boot_heartbeat(log: &[RawFrame]) -> Option<usize> {
    log.iter().position(|f| {
        matches!(
            Message::parse(f),
            Ok(Message::Heartbeat {
                heartbeat: HeartbeatRepr {
                    state: NodeState::Boot,
                    ..
                },
                ..
            })
        )
    })
}

/// Asserts that every section of `report` chose `theta_act_rad` in the trials `trials`.
pub fn assert_policy(report: &RunReport, trials: std::ops::RangeInclusive<u32>, theta: f32) {
    let sections: Vec<_> = report
        .sections
        .iter()
        .filter(|s| trials.contains(&s.trial))
        .collect();
    assert!(!sections.is_empty(), "no sections in trials {trials:?}");
    for s in sections {
        assert!(
            (s.theta_act_rad - theta).abs() <= POLICY_TOLERANCE_RAD,
            "trial {} cycle {}: θ_act {} rad, the policy says {theta}",
            s.trial,
            s.cycle,
            s.theta_act_rad
        );
    }
}

/// A run as its trials and sections, with cycles counted from each trial's start: what two runs
/// that waited differently long for their nodes at start-up have in common.
pub fn trials_and_sections(report: &RunReport) -> (Vec<TrialRecord>, Vec<SectionRecord>) {
    let start = |trial: u32| report.trials[trial as usize - 1].start_cycle;
    let trials = report
        .trials
        .iter()
        .map(|t| TrialRecord {
            start_cycle: 0,
            end_cycle: t.end_cycle.map(|e| e - t.start_cycle),
            ..*t
        })
        .collect();
    let sections = report
        .sections
        .iter()
        .map(|s| SectionRecord {
            cycle: s.cycle - start(s.trial),
            ..*s
        })
        .collect();
    (trials, sections)
}

/// Writes the board's default policy (`policy-1.fflp` of `learn --sensing ideal`, seed 1) into
/// `dir` as `policy-1.fflp`, as a user would pass it to `footfall-controller --policy`.
pub fn write_board_default_policy(dir: &std::path::Path) -> std::path::PathBuf {
    let policy = dir.join("policy-1.fflp");
    std::fs::write(
        &policy,
        include_bytes!("../../../firmware/boards/nucleo-f446re/policy/default.fflp"),
    )
    .expect("write the board's default policy");
    policy
}
