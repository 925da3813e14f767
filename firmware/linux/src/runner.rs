//! The runner: the firmware controller's 1 kHz loop over a CAN bus, trial after trial.
//!
//! ```text
//!  every cycle k:
//!    wait      deadlines: sleep until t0 + k·period (CLOCK_MONOTONIC, absolute), log the lateness
//!              lockstep:  wait until the answers to COMMAND k−1 are in (a simulator node)
//!    poll      bus.poll(now): feedback, heartbeats, e-stops, blob segments
//!    blob?     a complete blob is checked now and loaded at the next trial's start
//!    tick      read_sensors → Controller::tick(now, …) → apply: one COMMAND
//!    trials    start-up: torque-off until every node answered; then rest (torque-off) → trial
//!              → trial end → rest → trial …; a fault that is not the gait's halts the trials
//!  on stop:    torque-off COMMAND (SIGINT, SIGTERM, a limit)
//! ```
//!
//! The controller's clock starts at one period: `now` = (wake − t0) + period with deadlines,
//! k·period + period in lockstep, so a reading's stamp is never 0 and a stamp of 0 means "never
//! received". A reading is stamped with its arrival: with deadlines, the kernel's receive stamp
//! (SocketCAN), so a frame that waited in the socket through a stall is as old as it is; in
//! lockstep, the simulated time of the COMMAND it answers (the node answers at once), one
//! period before the tick that reads it, as `learn`'s in-memory bus stamps it.
//!
//! Between trials the runner holds torque-off for [`RunnerConfig::rest_cycles`] (and one cycle
//! more if need be: a trial starts on a cycle whose COMMAND the boom board answers); the simulator
//! node puts the robot back on its initial step during that rest, as the operator of the real
//! robot would (docs/protocol.md, "Trials"). A latched Fall or JointLimit fault — the robot lying
//! on the ground at the end of a trial — is cleared when the next trial starts; any other fault
//! (stale or bad readings, a bus error, an e-stop) halts the trials with torque off until an
//! operator clears it: the tool's `CLEAR` (`footfall-controller clear`), after which the runner
//! rests and starts the next trial, or a restart.
//!
//! Nothing in the loop allocates: the bus client's blob storage, the jitter histogram and the
//! record buffers are sized at start; a record that does not fit is counted, not stored.

// A no_std crate: this std module names its prelude and macros itself.
#[allow(unused_imports)]
use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration as StdDuration;

use footfall_hal::bus::{BusConfig, BusRobot, BusStats, StampedReceive};
use footfall_hal::drives::description::RobotBus;
use footfall_hal::protocol::segmented::BlobKind;
use footfall_hal::protocol::{ClearRepr, ErrorCode};
use footfall_hal::robot::{Boom, JointEncoders, JointMotors, apply_servo, read_sensors};
use footfall_hal::types::{Command, Instant, Sensors, Topology};
use serde::Serialize;

use footfall_firmware::controller::{
    Controller, ControllerConfig, Event, Mode, Outcome, TrialStart,
};
use footfall_firmware::learner::{
    Decision, FootPlacement, Learner, LearnerConfig, Models, Policy, PolicyOnly, State, TrialEnd,
};
use footfall_firmware::params::{self, Contents, Loaded, ParamsError, Target};
use footfall_firmware::profile::{Profile, TRIAL_TIME_LIMIT_S};
use footfall_firmware::rfwr::ConfigError;
use footfall_firmware::safety::{FaultCode, Recovery};

use super::jitter::{JitterHistogram, JitterReport};
use super::realtime::{monotonic_us, sleep_until_us};
use footfall_log::{
    BusRecord, EventRecord, LogSummary, Record, Recorder, RunRecord, ticks as log_ticks,
};

/// How often the runner hands queued frames to a full socket while it waits for the next
/// deadline, µs: a frame's time on a 1 Mbit/s wire is 50–130 µs.
const PUMP_SLICE_US: u64 = 100;

/// How long an operator's clear waits for readings with no e-stop and no drive fault, µs: a
/// drive's feedback computed before it heard the `CLEAR` may still carry its fault bit.
const CLEAR_SETTLE_US: u64 = 20_000;

/// Polls a lockstep cycle yields the core between before it sleeps between them: some tens of
/// microseconds, what a node on this machine takes to answer.
const LOCKSTEP_YIELDS: u32 = 200;

/// How the loop keeps time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// The real thing: tick k at t0 + k·period on CLOCK_MONOTONIC (absolute deadlines); `now`
    /// is the measured wake-up. A tick that wakes more than a period late is an overrun; the
    /// deadlines it missed are skipped, not made up in a burst.
    Deadlines,
    /// Against a simulator node in lockstep: tick k has the time (k + 1)·period and starts when
    /// the answers to the previous COMMAND are in (every drive each cycle, the boom every second,
    /// as the schedule says), or after `feedback_timeout` of wall time — then the readings
    /// missing are stale, as they would be on a real bus. Deterministic: the same run on any
    /// machine, however loaded.
    Lockstep {
        /// The longest wait for one cycle's answers.
        feedback_timeout: StdDuration,
    },
}

/// When a run ends by itself (it always ends on the stop flag).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Limits {
    /// After this many control cycles.
    pub cycles: Option<u64>,
    /// After this many trials have ended.
    pub trials: Option<u32>,
    /// After this many steps (touchdowns), summed over the trials.
    pub steps: Option<u64>,
}

impl Limits {
    /// End after `trials` trials, and on nothing else.
    pub fn trials(trials: u32) -> Self {
        Limits {
            trials: Some(trials),
            ..Limits::default()
        }
    }
}

/// How the runner runs; `RunnerConfig::five_link` is the paper's robot with the `learning`
/// profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunnerConfig {
    /// The controller (its `control_period_s` is the loop's period).
    pub controller: ControllerConfig,
    /// The learner (also the grids that a policy blob's fingerprint must match).
    pub learner: LearnerConfig,
    /// The profile `controller` and `learner` came from (`--profile`); for messages.
    pub profile: Profile,
    /// How each trial starts (the initial step of Section IV-A: φ = 0, straight knees).
    pub trial_start: TrialStart,
    /// How the loop keeps time.
    pub pacing: Pacing,
    /// Torque-off cycles before the first trial and between trials. 500 (0.5 s): the simulator
    /// node puts the robot back after 100.
    pub rest_cycles: u32,
    /// When the run ends by itself.
    pub limits: Limits,
    /// A trial that neither falls nor reaches the step limit is stopped after this many control
    /// cycles (and the next one follows), `None`: never. Default: [`TRIAL_TIME_LIMIT_S`] in
    /// periods, 60 000 at 1 kHz, as `footfall-sim learn` stops its trials.
    pub max_trial_cycles: Option<u64>,
    /// Trials kept in the report; later ones are counted only.
    pub max_trial_records: usize,
    /// Poincaré sections kept in the report (x and θ_act of each); later ones are counted only.
    pub max_section_records: usize,
}

impl RunnerConfig {
    /// The 5-link robot learning (or walking a policy) on real deadlines, with the `learning`
    /// profile.
    pub fn five_link() -> Self {
        RunnerConfig::of_profile(Profile::learning())
    }

    /// The runner of `profile`'s controller and learner, with the defaults for everything else.
    pub fn of_profile(profile: Profile) -> Self {
        let mut config = RunnerConfig {
            // Over the bus, the readings are stamped at arrival and predicted to now.
            controller: profile.controller,
            learner: profile.learner,
            profile,
            trial_start: TrialStart {
                phase_rad: 0.0,
                theta_act_rad: [0.0; 2],
            },
            pacing: Pacing::Deadlines,
            rest_cycles: 500,
            limits: Limits::default(),
            max_trial_cycles: None,
            max_trial_records: 4096,
            max_section_records: 1 << 16,
        };
        config.max_trial_cycles = Some(config.cycles_of_s(TRIAL_TIME_LIMIT_S));
        config
    }

    /// Whole control cycles in `duration_s` seconds, rounded (0 for a duration that is not a
    /// positive number).
    pub fn cycles_of_s(&self, duration_s: f32) -> u64 {
        let cycles = (f64::from(duration_s) * 1.0e6 / self.period_us() as f64).round();
        // `as` saturates; NaN gives 0.
        if cycles > 0.0 { cycles as u64 } else { 0 }
    }

    /// The runner of `controller` with the `learning` profile's learner.
    pub fn new(controller: ControllerConfig) -> Self {
        RunnerConfig::of_profile(Profile::of(controller, Profile::learning().learner))
    }

    /// The loop's period, µs (the controller's control period, at least 1 µs).
    pub fn period_us(&self) -> u64 {
        ((self.controller.control_period_s * 1.0e6).round() as u64).max(1)
    }

    /// The fingerprint a blob must carry to be loaded (`params::fingerprint`).
    pub fn fingerprint(&self) -> u32 {
        params::fingerprint(&self.controller, &self.learner)
    }

    /// The configuration as a [`Profile`]: `profile`'s name and scale with this `controller` and
    /// `learner` (which may have been changed since).
    pub fn as_profile(&self) -> Profile {
        Profile {
            controller: self.controller,
            learner: self.learner,
            ..self.profile
        }
    }
}

mod placement;
pub use placement::Placement;

mod report;
pub use report::{
    BlobRecord, BusReport, RunReport, SectionRecord, StopReason, TrialOutcome, TrialRecord,
};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    // Torque-off, no tick, until every node has answered once.
    Startup,
    // Torque-off ticks until this cycle, then a trial.
    Rest { until: u64 },
    Trial,
    // A fault that is not the gait's: torque-off ticks until the run ends.
    Halted,
}

/// The runner: the bus client, the controller and the loop.
pub struct Runner<C: StampedReceive> {
    robot: BusRobot<C, Vec<u8>>,
    controller: Controller<Placement>,
    config: RunnerConfig,
    phase: Phase,
    cycle: u64,
    // The cycle of the current (or last) trial's first tick.
    trial_start_cycle: u64,
    boom_fresh_last_cycle: Option<bool>,
    blob_pending: bool,
    jitter: JitterHistogram,
    overruns: u64,
    report: RunReport,
    // The flight recorder, if logging; the last tick's lateness, µs.
    recorder: Option<Recorder>,
    last_late_us: u64,
    // An operator's clear waiting for clean readings: until this cycle, and what it clears.
    clearing: Option<(u64, ClearRepr)>,
}

impl<C: StampedReceive> Runner<C> {
    /// A runner on `can` with `placement`, for Footfall's own robot. Allocates everything the
    /// loop needs.
    pub fn new(can: C, config: RunnerConfig, placement: Placement) -> Self {
        let robot = RobotBus::builtin(config.controller.topology);
        Self::with_robot_bus(can, config, placement, robot)
    }

    /// A runner on `can` for the robot `robot` describes (its drives: Footfall's, ODrive, MIT;
    /// a description of the controller's joints, checked with [`RobotBus::validate`]).
    pub fn with_robot_bus(
        can: C,
        config: RunnerConfig,
        placement: Placement,
        robot: RobotBus,
    ) -> Self {
        debug_assert_eq!(robot.topology, config.controller.topology);
        let storage = vec![0u8; params::max_encoded_len(Contents::ALL)];
        let robot = BusRobot::with_blob_storage(can, BusConfig::with_robot(robot), storage);
        let report = RunReport {
            pacing: match config.pacing {
                Pacing::Deadlines => "deadlines",
                Pacing::Lockstep { .. } => "lockstep",
            },
            period_us: config.period_us(),
            cycles: 0,
            jitter: None,
            feedback_timeouts: 0,
            torque_commands: 0,
            torque_off_commands: 0,
            command_errors: 0,
            startup_cycles: 0,
            total_steps: 0,
            trials: Vec::with_capacity(config.max_trial_records),
            trials_ended: 0,
            sections: Vec::with_capacity(config.max_section_records),
            sections_total: 0,
            blobs: Vec::with_capacity(64),
            clears: 0,
            log_dropped: None,
            fault: None,
            halted: false,
            emergency_stop: false,
            bus: BusReport::from(&BusStats::default()),
            stopped_by: None,
        };
        Runner {
            robot,
            controller: Controller::new(config.controller, placement),
            config,
            phase: Phase::Startup,
            cycle: 0,
            trial_start_cycle: 0,
            boom_fresh_last_cycle: None,
            blob_pending: false,
            jitter: JitterHistogram::new(),
            overruns: 0,
            report,
            recorder: None,
            last_late_us: 0,
            clearing: None,
        }
    }

    /// Logs every tick to `recorder` (the flight recorder, [`crate::recorder`]), after a
    /// `/run` record naming the robot's topology and the period.
    pub fn with_recorder(mut self, recorder: Recorder) -> Self {
        let robot = match self.config.controller.topology {
            Topology::HipsOnly => "three-link",
            Topology::HipsAndKnees => "five-link",
        };
        recorder.record(Record::Run(RunRecord {
            t_us: self.config.period_us(),
            writer: concat!("footfall-controller ", env!("CARGO_PKG_VERSION")).into(),
            robot: robot.into(),
            slope_deg: 0.0,
            period_us: self.config.period_us(),
        }));
        self.recorder = Some(recorder);
        self
    }

    /// Ends the log, if there is one: what it wrote.
    pub fn finish_log(&mut self) -> Option<std::io::Result<LogSummary>> {
        self.recorder.take().map(Recorder::finish)
    }

    /// The controller.
    pub fn controller(&self) -> &Controller<Placement> {
        &self.controller
    }

    /// The bus client.
    pub fn robot(&self) -> &BusRobot<C, Vec<u8>> {
        &self.robot
    }

    /// The report so far.
    pub fn report(&self) -> RunReport {
        let mut report = self.report.clone();
        report.cycles = self.cycle;
        report.jitter =
            (self.config.pacing == Pacing::Deadlines).then(|| self.jitter.report(self.overruns));
        report.fault = self.controller.fault().map(|f| f.code.code());
        report.halted = self.phase == Phase::Halted;
        report.emergency_stop = self.robot.emergency_stop().is_some();
        report.bus = BusReport::from(self.robot.stats());
        report.log_dropped = self.recorder.as_ref().map(Recorder::dropped);
        if let Some(tx) = self.robot.can().transmit_stats() {
            report.bus.transmit_queued = tx.queued;
            report.bus.transmit_queue_high_water = tx.high_water;
        }
        report
    }

    /// Runs until `stop` is set or a limit is reached; sends torque-off before it returns.
    /// `on_trial_end` sees each trial as it ends, with the controller (to save what was
    /// learned); it runs in the loop, between trials, with torque off.
    pub fn run(
        &mut self,
        stop: &AtomicBool,
        mut on_trial_end: impl FnMut(&TrialRecord, &Controller<Placement>),
    ) -> io::Result<RunReport> {
        let period_us = self.config.period_us();
        let t0_us = match self.config.pacing {
            Pacing::Deadlines => monotonic_us()?,
            Pacing::Lockstep { .. } => 0,
        };
        let mut k: u64 = 0;
        let stopped_by = loop {
            if stop.load(Ordering::Relaxed) {
                break StopReason::Signal;
            }
            if let Some(reason) = self.limit_reached() {
                break reason;
            }
            let now = match self.config.pacing {
                Pacing::Deadlines => {
                    let deadline_us = t0_us + k * period_us;
                    sleep_until_us(deadline_us, || stop.load(Ordering::Relaxed))?;
                    let wake_us = monotonic_us()?;
                    let late_us = wake_us.saturating_sub(deadline_us);
                    self.jitter.record(late_us);
                    self.last_late_us = late_us;
                    if late_us > period_us {
                        // Skip the deadlines already missed: this tick takes the latest one.
                        self.overruns += 1;
                        k = (wake_us - t0_us) / period_us;
                    }
                    let now = Instant::from_ticks(wake_us - t0_us + period_us);
                    let _ = self.robot.poll(now);
                    now
                }
                Pacing::Lockstep { feedback_timeout } => {
                    let now = Instant::from_ticks((self.cycle + 1) * period_us);
                    self.wait_for_answers(now, feedback_timeout);
                    now
                }
            };
            self.cycle_at(now, &mut on_trial_end);
            if let Pacing::Deadlines = self.config.pacing {
                // What the socket could not take yet goes as the interface drains, until the
                // next deadline; what is left then is late, and counted at the next command.
                let next_us = t0_us + (k + 1) * period_us;
                while self.robot.pump_transmits() > 0 && monotonic_us()? + PUMP_SLICE_US < next_us {
                    std::thread::sleep(StdDuration::from_micros(PUMP_SLICE_US));
                }
            }
            self.cycle += 1;
            k += 1;
        };
        // Torque off before anything else, then the report.
        if self.controller.mode() == Mode::Walking {
            self.controller.stop_trial();
            self.end_trial(TrialOutcome::Stopped, &mut on_trial_end);
        }
        if self.robot.torque_off().is_ok() {
            self.report.torque_off_commands += 1;
        } else {
            self.report.command_errors += 1;
        }
        let now = Instant::from_ticks((self.cycle + 1) * period_us);
        let _ = self.robot.poll(now);
        self.report.stopped_by = Some(stopped_by);
        Ok(self.report())
    }

    fn limit_reached(&self) -> Option<StopReason> {
        let limits = &self.config.limits;
        if limits.cycles.is_some_and(|n| self.cycle >= n) {
            return Some(StopReason::Cycles);
        }
        if limits.steps.is_some_and(|n| self.total_steps() >= n) {
            return Some(StopReason::Steps);
        }
        if limits.trials.is_some_and(|n| self.report.trials_ended >= n)
            && self.phase != Phase::Trial
        {
            return Some(StopReason::Trials);
        }
        None
    }

    fn total_steps(&self) -> u64 {
        let running = if self.phase == Phase::Trial {
            u64::from(self.controller.steps())
        } else {
            0
        };
        self.report.total_steps + running
    }

    // Lockstep: polls until every drive has answered the last COMMAND, and the boom if this is
    // its cycle, or the timeout passes. The answers arrived (in simulated time) when that
    // COMMAND was sent, one period ago; before the first COMMAND, what is there arrived now.
    fn wait_for_answers(&mut self, now: Instant, timeout: StdDuration) {
        let started = std::time::Instant::now();
        let sent = match self.cycle {
            0 => now,
            _ => Instant::from_ticks(self.cycle * self.config.period_us()),
        };
        // The answers of a node on this machine come within microseconds: yield the core for
        // that long (a sleep would take tens of microseconds each cycle), then sleep.
        let mut polls = 0u32;
        loop {
            let _ = self.robot.poll_arrived(now, sent);
            if self.cycle == 0 || self.answers_in(sent) {
                break;
            }
            if started.elapsed() >= timeout {
                // At start-up the nodes may not be there yet: that is what start-up waits for.
                if self.phase != Phase::Startup {
                    self.report.feedback_timeouts += 1;
                }
                break;
            }
            polls += 1;
            if polls < LOCKSTEP_YIELDS {
                std::thread::yield_now();
            } else {
                std::thread::sleep(StdDuration::from_micros(10));
            }
        }
        let boom = self.robot.answer_stamps().1 == sent;
        self.boom_fresh_last_cycle = match self.boom_fresh_last_cycle {
            // Until the boom has answered once, its phase is unknown.
            None if !boom => None,
            _ => Some(boom),
        };
    }

    // Whether every answer to the COMMAND `sent` is in. By the readings' stamps, not the
    // reads: the nodes answer while an e-stop or a fault is latched too (limp), and a runner
    // that did not wait for them then would run ahead of the simulator, which after an
    // operator's clear would walk on answers to long-gone COMMANDs.
    fn answers_in(&mut self, sent: Instant) -> bool {
        let (joints, hip) = self.robot.answer_stamps();
        if !self
            .config
            .controller
            .topology
            .joints()
            .iter()
            .all(|j| joints[j.index()] == sent)
        {
            return false;
        }
        // The boom answers every second COMMAND: expected if it did not answer last cycle.
        match self.boom_fresh_last_cycle {
            Some(false) => hip == sent,
            Some(true) | None => true,
        }
    }

    // Whether the boom board will answer this cycle's COMMAND, as far as the runner knows its
    // phase (lockstep: it did not answer the last one; unknown: yes). A trial starts on such a
    // cycle, so that its first COMMAND is answered by every node, as by nodes powered up for the
    // trial (the simulator's `BusPlant`): the hip is read fresh in the trial's second tick and
    // every second one after, whatever the length of the trials and rests before it.
    fn boom_answers_this_command(&self) -> bool {
        self.boom_fresh_last_cycle != Some(true)
    }

    fn every_node_answered(&mut self) -> bool {
        let joints = self.config.controller.topology.joints();
        let drives = joints.iter().all(|&j| {
            self.robot
                .read_joint(j)
                .is_ok_and(|s| s.stamp.as_ticks() > 0)
        });
        drives && self.robot.read_hip().is_ok_and(|s| s.stamp.as_ticks() > 0)
    }

    fn cycle_at(
        &mut self,
        now: Instant,
        on_trial_end: &mut impl FnMut(&TrialRecord, &Controller<Placement>),
    ) {
        self.check_blob();
        if let Some(clear) = self.robot.take_clear_request() {
            self.on_clear(now, clear);
        }
        if self.phase == Phase::Startup {
            if self.every_node_answered() {
                self.phase = Phase::Rest {
                    until: self.cycle + u64::from(self.config.rest_cycles),
                };
            } else {
                self.report.startup_cycles += 1;
                // Nodes may not be there yet: a refused torque-off is counted, not a fault.
                let _ = self.send(&Command::TorqueOff);
                if self.recorder.is_some() {
                    self.log_tick(now, None, &Command::TorqueOff, &[]);
                }
                return;
            }
        }
        if let Phase::Rest { until } = self.phase
            && self.cycle >= until
            && self.boom_answers_this_command()
        {
            self.start_trial();
        }
        if self.phase == Phase::Trial
            && self
                .config
                .max_trial_cycles
                .is_some_and(|n| self.cycle - self.trial_start_cycle >= n)
        {
            // As `learn`: the trial has had its ticks; this cycle's tick finds it ended.
            self.controller.stop_trial();
            self.end_trial(TrialOutcome::TimeLimit, on_trial_end);
        }
        let (command, events, sensors) = match read_sensors(&mut self.robot) {
            Ok(sensors) => {
                if self.clearing.is_some() {
                    self.finish_clear(now);
                }
                let out = self.controller.tick(now, &sensors);
                (out.command, out.events, Some(sensors))
            }
            // No readings to tick with: an e-stop on the bus, or a drive's fault bit. The
            // controller latches it and ends the trial, as at any fault.
            Err(e) => {
                if self.clearing.is_some_and(|(until, _)| self.cycle >= until) {
                    self.clearing = None;
                    self.log_clear(now, format!("not cleared: {e} (still, after 20 ms)"));
                }
                let events = if self.robot.emergency_stop().is_some() {
                    self.controller.emergency_stop(now)
                } else {
                    self.controller.robot_error(now)
                };
                (Command::TorqueOff, events, None)
            }
        };
        if self.recorder.is_some() {
            self.log_tick(now, sensors.as_ref(), &command, &events);
        }
        self.on_events(&events, on_trial_end);
        let code = self
            .controller
            .fault()
            .map_or(ErrorCode::None, |f| ErrorCode::from(f.code));
        self.robot.set_fault(code);
        if !self.send(&command) {
            // A COMMAND that cannot be sent (a jammed or bus-off interface, a full queue) is a
            // bus error: latched, as the board latches it (docs/choices.md, "Bus faults").
            let events = self.controller.robot_error(now);
            self.on_events(&events, on_trial_end);
        }
    }

    // The tool's CLEAR: the bus client's e-stop at once; the controller's fault once the
    // readings come clean (`finish_clear`), the next trial after a rest. Counted whatever it
    // finds; what it does is in the flight recorder.
    fn on_clear(&mut self, now: Instant, clear: ClearRepr) {
        self.report.clears += 1;
        let stop = clear.emergency_stop && self.robot.emergency_stop().is_some();
        if stop {
            self.robot.clear_emergency_stop();
        }
        let fault = self
            .controller
            .fault()
            .filter(|f| Recovery::of(f.code) == Recovery::Operator && clear.covers(f.code));
        if fault.is_some() {
            let settle = CLEAR_SETTLE_US.div_ceil(self.config.period_us());
            self.clearing = Some((self.cycle + settle, clear));
        } else if stop {
            self.log_clear(now, "cleared the emergency stop".into());
        } else {
            let what = match self.controller.fault() {
                Some(f) if Recovery::of(f.code) == Recovery::AfterRest => {
                    format!("nothing to clear: {} clears after the rest", f.code)
                }
                Some(f) => format!("nothing cleared: this clear does not name {}", f.code),
                None => "nothing to clear: nothing latched".into(),
            };
            self.log_clear(now, what);
        }
    }

    // The readings are clean after a clear: the fault goes, the rest begins.
    fn finish_clear(&mut self, now: Instant) {
        self.clearing = None;
        let Some(fault) = self.controller.fault() else {
            return;
        };
        self.controller.reset_fault();
        self.phase = Phase::Rest {
            until: self.cycle + u64::from(self.config.rest_cycles),
        };
        self.log_clear(
            now,
            format!(
                "cleared {}: rest, then trial {}",
                fault.code,
                self.report.trials_ended + 1
            ),
        );
    }

    fn log_clear(&self, now: Instant, detail: String) {
        if let Some(recorder) = &self.recorder {
            recorder.record(Record::Event(EventRecord {
                t_us: now.as_ticks(),
                kind: "clear".into(),
                detail,
            }));
        }
    }

    // The tick in the flight recorder; the bus at 10 Hz.
    fn log_tick(
        &self,
        now: Instant,
        sensors: Option<&Sensors>,
        command: &Command,
        events: &[Event],
    ) {
        let Some(recorder) = &self.recorder else {
            return;
        };
        let t_us = now.as_ticks();
        let gate = log_ticks::gate(self.controller.fault(), self.phase == Phase::Startup);
        let tick = log_ticks::tick(
            self.cycle,
            t_us,
            sensors,
            self.controller.telemetry(),
            command,
            gate,
            None,
        );
        recorder.record(Record::Tick(Box::new(tick)));
        let trial = self.report.trials_ended + 1;
        log_ticks::events(t_us, trial, events, |r| recorder.record(r));
        if self.cycle.is_multiple_of(100) {
            let s = self.robot.stats();
            recorder.record(Record::Bus(BusRecord {
                t_us,
                frames_received: s.frames_received,
                frames_sent: s.frames_sent,
                malformed: s.malformed,
                receive_lost: s.receive_lost,
                transmit_late: s.transmit_late,
                late_us: self.last_late_us,
                log_dropped: recorder.dropped(),
            }));
        }
    }

    fn on_events(
        &mut self,
        events: &[Event],
        on_trial_end: &mut impl FnMut(&TrialRecord, &Controller<Placement>),
    ) {
        for event in events {
            match *event {
                Event::Section { x, decision, .. } => self.on_section(x, decision),
                Event::TrialEnded { outcome, .. } => {
                    self.end_trial(TrialOutcome::of(outcome), on_trial_end);
                }
                Event::Touchdown { .. } | Event::Fault(_) => {}
            }
        }
    }

    // Sends `command`, counting it; false if the driver refused it.
    fn send(&mut self, command: &Command) -> bool {
        // A drive that runs the servo itself (MIT, `servo = "drive"`) takes its terms.
        let terms = self.controller.servo_terms();
        match (apply_servo(&mut self.robot, command, &terms), command) {
            (Ok(()), Command::Torques(_)) => self.report.torque_commands += 1,
            (Ok(()), Command::TorqueOff) => self.report.torque_off_commands += 1,
            (Err(_), _) => {
                self.report.command_errors += 1;
                return false;
            }
        }
        true
    }

    fn on_section(&mut self, x: [f32; 2], decision: Decision) {
        self.report.sections_total += 1;
        let trial = self.report.trials_ended + 1;
        if let Some(t) = self.report.trials.last_mut()
            && t.trial == trial
        {
            t.sections += 1;
            t.first_theta_act_rad.get_or_insert(decision.theta_act_rad);
        }
        if self.report.sections.len() < self.config.max_section_records {
            self.report.sections.push(SectionRecord {
                cycle: self.cycle,
                trial,
                x,
                theta_act_rad: decision.theta_act_rad,
            });
        }
    }

    // A blob that came complete is checked at once and loaded at the next trial's start.
    fn check_blob(&mut self) {
        if self.blob_pending {
            return;
        }
        let Some((kind, bytes)) = self.robot.blob() else {
            return;
        };
        let refused = match kind {
            BlobKind::LearnedState => {
                params::decode(bytes, self.config.fingerprint(), Target::None)
                    .err()
                    .map(|e| e.to_string())
            }
            other => Some(format!(
                "a {other:?} blob: the runner loads learned state only"
            )),
        };
        let len = bytes.len();
        if refused.is_some() {
            self.robot.release_blob();
        } else {
            self.blob_pending = true;
        }
        if self.report.blobs.len() < self.report.blobs.capacity() {
            self.report.blobs.push(BlobRecord {
                cycle: self.cycle,
                len,
                refused,
                loaded_at_trial: None,
            });
        }
    }

    fn start_trial(&mut self) {
        if self
            .config
            .limits
            .trials
            .is_some_and(|n| self.report.trials_ended >= n)
        {
            // Rest on until the loop sees the limit.
            return;
        }
        let trial = self.report.trials_ended + 1;
        if self.blob_pending {
            let fingerprint = self.config.fingerprint();
            if let Some((_, bytes)) = self.robot.blob() {
                let result = self.controller.placement_mut().load(bytes, fingerprint);
                if let Some(record) = self.report.blobs.last_mut() {
                    match result {
                        Ok(_) => record.loaded_at_trial = Some(trial),
                        Err(e) => record.refused = Some(e.to_string()),
                    }
                }
            }
            self.robot.release_blob();
            self.blob_pending = false;
        }
        // The fault policy (`Recovery`): a fall or a joint limit clears after the rest, the
        // robot having been put back; anything else holds torque off until a restart.
        if self.controller.rearm().is_err() {
            self.phase = Phase::Halted;
            return;
        }
        if self
            .controller
            .start_trial(self.config.trial_start)
            .is_err()
        {
            self.phase = Phase::Halted;
            return;
        }
        self.phase = Phase::Trial;
        self.trial_start_cycle = self.cycle;
        if let Some(recorder) = &self.recorder {
            recorder.record(log_ticks::trial_start(
                (self.cycle + 1) * self.config.period_us(),
                trial,
                "",
            ));
        }
        let blobs_loaded = self
            .report
            .blobs
            .iter()
            .filter(|b| b.loaded_at_trial.is_some())
            .count() as u32;
        if self.report.trials.len() < self.config.max_trial_records {
            self.report.trials.push(TrialRecord {
                trial,
                start_cycle: self.cycle,
                end_cycle: None,
                outcome: TrialOutcome::Running,
                steps: 0,
                total_reward: 0.0,
                sections: 0,
                first_theta_act_rad: None,
                blobs_loaded,
            });
        }
    }

    fn end_trial(
        &mut self,
        outcome: TrialOutcome,
        on_trial_end: &mut impl FnMut(&TrialRecord, &Controller<Placement>),
    ) {
        if self.phase != Phase::Trial {
            return;
        }
        let trial = self.report.trials_ended + 1;
        self.report.trials_ended = trial;
        self.report.total_steps += u64::from(self.controller.steps());
        let record = match self.report.trials.last_mut() {
            Some(t) if t.trial == trial => {
                t.end_cycle = Some(self.cycle);
                t.outcome = outcome;
                t.steps = self.controller.steps();
                t.total_reward = self.controller.total_reward();
                *t
            }
            _ => TrialRecord {
                trial,
                start_cycle: 0,
                end_cycle: Some(self.cycle),
                outcome,
                steps: self.controller.steps(),
                total_reward: self.controller.total_reward(),
                sections: 0,
                first_theta_act_rad: None,
                blobs_loaded: 0,
            },
        };
        self.phase = if outcome.allows_next_trial() {
            Phase::Rest {
                until: self.cycle + u64::from(self.config.rest_cycles),
            }
        } else {
            Phase::Halted
        };
        on_trial_end(&record, &self.controller);
    }
}

/// A policy blob whose A(x) is `theta_act_rad` everywhere on the grid (every field trained, no
/// slope): a fixed foot placement in the shape of a learned policy, for tests and for a first
/// walk on the real robot.
pub fn constant_policy_blob(
    config: &RunnerConfig,
    theta_act_rad: f32,
) -> Result<Vec<u8>, ParamsError> {
    let mut models: Box<Models> = bytemuck::zeroed_box();
    models
        .reset(&config.learner)
        .map_err(|_| ParamsError::Malformed)?;
    for field in models.policy.fields_mut() {
        field.w = nalgebra::SMatrix::zeros();
        field.w[(2, 0)] = theta_act_rad;
        field.p = nalgebra::SMatrix::identity();
        field.trained = true;
    }
    let mut blob = vec![0u8; params::max_encoded_len(Contents::POLICY)];
    let len = params::encode(
        &params::Snapshot {
            models: &models,
            contents: Contents::POLICY,
            oscillator: footfall_firmware::oscillator::Oscillator::new(
                config.controller.oscillator,
            )
            .state(),
            trials: 0,
            fingerprint: config.fingerprint(),
        },
        &mut blob,
    )?;
    blob.truncate(len);
    Ok(blob)
}
