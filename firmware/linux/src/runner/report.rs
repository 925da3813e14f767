//! What a run reports (`report.json`): its trials, sections, blobs, the bus, how it stopped.

use super::*;

/// How a trial ended, for the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum TrialOutcome {
    /// Still walking when the run ended.
    Running,
    /// The step limit was reached.
    Success,
    /// The hip went below the trial's minimum height.
    Fell,
    /// The safety gate latched this fault (`FaultCode` number).
    Fault(u8),
    /// Stopped by the runner (a limit, a signal).
    Stopped,
    /// Neither a fall nor the step limit within [`RunnerConfig::max_trial_cycles`]; the next
    /// trial follows.
    TimeLimit,
}

impl TrialOutcome {
    pub(super) fn of(outcome: Outcome) -> TrialOutcome {
        match outcome {
            Outcome::Success => TrialOutcome::Success,
            Outcome::Fell => TrialOutcome::Fell,
            Outcome::Fault(code) => TrialOutcome::Fault(code.code()),
            Outcome::Stopped => TrialOutcome::Stopped,
        }
    }

    /// Whether the next trial may follow: the gait's own endings, not a fault of the robot.
    pub fn allows_next_trial(self) -> bool {
        match self {
            TrialOutcome::Success | TrialOutcome::Fell | TrialOutcome::TimeLimit => true,
            TrialOutcome::Fault(code) => FaultCode::from_code(code)
                .is_some_and(|code| Recovery::of(code) == Recovery::AfterRest),
            TrialOutcome::Running | TrialOutcome::Stopped => false,
        }
    }
}

/// One trial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrialRecord {
    /// 1 for the first trial of the run.
    pub trial: u32,
    /// The cycle of its first tick.
    pub start_cycle: u64,
    /// The cycle it ended in.
    pub end_cycle: Option<u64>,
    /// How it ended.
    pub outcome: TrialOutcome,
    /// Steps (touchdowns).
    pub steps: u32,
    /// Reward collected.
    pub total_reward: f32,
    /// Poincaré sections crossed.
    pub sections: u32,
    /// θ_act of its first section, rad.
    pub first_theta_act_rad: Option<f32>,
    /// Blobs loaded so far (this trial uses the policy of the last one).
    pub blobs_loaded: u32,
}

/// One Poincaré section.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SectionRecord {
    /// The cycle.
    pub cycle: u64,
    /// The trial.
    pub trial: u32,
    /// x = (d, ḋ), m and m/s.
    pub x: [f32; 2],
    /// The action chosen, rad.
    pub theta_act_rad: f32,
}

/// A blob that came over the bus.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BlobRecord {
    /// The cycle it arrived complete in.
    pub cycle: u64,
    /// Its length, bytes.
    pub len: usize,
    /// Why it was refused, if it was.
    pub refused: Option<String>,
    /// The trial that first used it.
    pub loaded_at_trial: Option<u32>,
}

/// Why the run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum StopReason {
    /// The stop flag (SIGINT, SIGTERM).
    Signal,
    /// [`Limits::cycles`].
    Cycles,
    /// [`Limits::trials`].
    Trials,
    /// [`Limits::steps`].
    Steps,
}

/// What the bus client saw and did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct BusReport {
    /// Frames received.
    pub frames_received: u32,
    /// Frames sent.
    pub frames_sent: u32,
    /// Received frames that did not decode and were ignored.
    pub malformed: u32,
    /// Driver receive errors (error frames, bus-off).
    pub receive_errors: u32,
    /// Frames the driver could not send.
    pub transmit_dropped: u32,
    /// Times a node restarted (its heartbeat said Boot or its sequence went back); a drive
    /// that did is refused, a fault (RobotError) that halts the trials.
    pub node_restarts: u32,
    /// Frames the driver lost on receive (SocketCAN: the kernel's drops of a full socket);
    /// the controller's heartbeat carries it too.
    pub receive_lost: u32,
    /// Frames that waited in the transmit queue because the socket was full (`ENOBUFS`: the
    /// interface's `txqueuelen` frames were queued).
    pub transmit_queued: u32,
    /// Frames still queued when their cycle ended: never sent.
    pub transmit_late: u32,
    /// Cycles with such frames; three in a row latch `RobotError`.
    pub late_cycles: u32,
    /// The most frames the transmit queue held at once.
    pub transmit_queue_high_water: u32,
    /// `CLEAR` frames from a node other than the tool: ignored.
    pub clears_ignored: u32,
}

impl From<&BusStats> for BusReport {
    fn from(s: &BusStats) -> Self {
        BusReport {
            frames_received: s.frames_received,
            frames_sent: s.frames_sent,
            malformed: s.malformed,
            receive_errors: s.receive_errors,
            transmit_dropped: s.transmit_dropped,
            node_restarts: s.node_restarts,
            receive_lost: s.receive_lost,
            transmit_queued: 0,
            transmit_late: s.transmit_late,
            late_cycles: s.late_cycles,
            transmit_queue_high_water: 0,
            clears_ignored: s.clears_ignored,
        }
    }
}

/// What a run did (`report.json` of `footfall-controller --out`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunReport {
    /// "deadlines" or "lockstep".
    pub pacing: &'static str,
    /// The loop's period, µs.
    pub period_us: u64,
    /// Control cycles run.
    pub cycles: u64,
    /// Wake-up lateness (deadline pacing only).
    pub jitter: Option<JitterReport>,
    /// Lockstep cycles after start-up whose answers did not all come within the timeout.
    pub feedback_timeouts: u64,
    /// COMMANDs with torques.
    pub torque_commands: u64,
    /// COMMANDs with torque off.
    pub torque_off_commands: u64,
    /// COMMANDs the bus client refused to send or sent as torque-off (an error).
    pub command_errors: u64,
    /// Cycles before every node had answered.
    pub startup_cycles: u64,
    /// Steps over all trials.
    pub total_steps: u64,
    /// The trials (at most [`RunnerConfig::max_trial_records`]).
    pub trials: Vec<TrialRecord>,
    /// Trials that ended (stored or not).
    pub trials_ended: u32,
    /// The sections (at most [`RunnerConfig::max_section_records`]).
    pub sections: Vec<SectionRecord>,
    /// Sections crossed (stored or not).
    pub sections_total: u64,
    /// Blobs received over the bus.
    pub blobs: Vec<BlobRecord>,
    /// `CLEAR` frames from the tool (an operator's clear), whether they found anything
    /// latched or not.
    pub clears: u32,
    /// The flight recorder's records dropped because its queue was full (`None`: no log).
    pub log_dropped: Option<u64>,
    /// The fault latched at the end (`FaultCode` number).
    pub fault: Option<u8>,
    /// Whether trials were halted by a fault that is not the gait's.
    pub halted: bool,
    /// Whether an e-stop is latched.
    pub emergency_stop: bool,
    /// The bus client's counters.
    pub bus: BusReport,
    /// Why the run ended.
    pub stopped_by: Option<StopReason>,
}
