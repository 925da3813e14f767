//! `footfall-controller`: the runner's command line.
//!
//! ```text
//! footfall-controller --iface can0 --policy policy.bin [--learn] [--out DIR]
//!                     [--rt-priority N] [--lock-memory] [--cycles N | --steps N] [--trials N]
//!                     [--robot five-link|three-link] [--lockstep] [--rest-ms 500] …
//! ```
//!
//! SIGINT and SIGTERM set a flag (signal-hook); the loop sees it within a cycle, sends
//! torque-off and returns, and the report is printed (and written to `DIR/report.json`). With
//! `--learn`, the learned state (policy, value, map: `footfall-sim learn`'s format, so it can be
//! given back with `--policy` to go on) is saved to `DIR/policy.bin` after every trial, by a
//! writer thread, as a temporary file renamed over the old one: a crash never leaves half a file.

// A no_std crate: this std module names its prelude and macros itself.
#[allow(unused_imports)]
use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::sync::mpsc;
use std::thread;
use std::time::Duration;

use clap::{Args, Parser, Subcommand};
use footfall_hal::drives::description::{Drive, JointDemand, joint_key};
use footfall_hal::drives::file::RobotBusDescription;
use footfall_hal::drives::load::loads;
use footfall_hal::drives::routed::Routed;
use footfall_hal::protocol::ids::{BLOB_STATUS, EMERGENCY_STOP, Filter, Role};
use footfall_hal::protocol::schedule::LOAD_BUDGET;
use footfall_hal::socketcan::{SocketBus, SocketError};
use footfall_hal::tx::Queued;
use footfall_hal::types::{Instant, Joint, Topology};

use super::check::{
    Check, Direction, MISSING_AFTER_US, MOVED_RAD, Missing, direction, pose_words, zero_offset,
};
use super::realtime::{lock_memory, set_fifo_priority};
use super::recorder::{self, Recorder};
use super::runner::{Limits, Pacing, Placement, RunReport, Runner, RunnerConfig, TrialRecord};
use footfall_firmware::controller::{Controller, ControllerConfig};
use footfall_firmware::params::{self, Contents, Snapshot};
use footfall_firmware::profile::{Profile, ProfileName, UnknownProfile};

/// The boxed error of the command line.
pub type CliError = Box<dyn std::error::Error + Send + Sync>;

/// The firmware controller on a CAN bus, at 1 kHz.
#[derive(Debug, Clone, Parser)]
#[command(name = "footfall-controller", version, about, long_about = None)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Cli {
    /// A bring-up tool instead of the controller.
    #[command(subcommand)]
    pub tool: Option<Tool>,
    /// What to run.
    #[command(flatten)]
    pub args: ControllerArgs,
}

/// The bring-up tools of a new robot (`check`, then `zero`, then the controller).
#[derive(Debug, Clone, Subcommand)]
pub enum Tool {
    /// Finds every node, prints each joint's angle, the foot switches and the hip live, torque
    /// off, and walks you through each joint's direction and zero.
    Check(CheckArgs),
    /// Sets a joint's zero where its drive can (MIT), or prints the zero_offset_rad to write.
    Zero(ZeroArgs),
    /// Sends the emergency stop as the tool node, at once and every 100 ms, until Ctrl-C. Every
    /// controller and drive on the bus latches it until `footfall-controller clear` (or a
    /// restart of the controller, a reset of the board).
    Estop(BusArgs),
    /// Clears a latched e-stop or fault on the controller running on the bus (the runner or the
    /// board), as the tool node, and says from its heartbeat whether it went back to rest. Torque
    /// stays off: the controller rests, then starts its next trial.
    Clear(BusArgs),
    /// Decodes the live bus through the DBCs of the robot's description: each node's latest
    /// messages and the bus load, every second; the frames to candump's log format or MCAP.
    Monitor(MonitorArgs),
    /// Sends a policy (.fflp) to the controller running on the bus (the runner or the board)
    /// and says whether it arrived whole or why not; the controller loads it at its next trial.
    SendPolicy(SendPolicyArgs),
}

/// The bus of a tool: Footfall's robot on an interface, or a bus description.
#[derive(Debug, Clone, Args)]
pub struct BusArgs {
    /// The robot's bus description [default: Footfall's robot on --iface].
    #[arg(long, value_name = "FILE")]
    pub bus: Option<PathBuf>,
    /// The interface of Footfall's own robot, without --bus.
    #[arg(long, default_value = "can0", conflicts_with = "bus")]
    pub iface: String,
}

/// `footfall-controller monitor`'s arguments.
#[derive(Debug, Clone, Args)]
pub struct MonitorArgs {
    /// The robot's bus description: every bus it has is watched, its drives decoded on their
    /// identifiers [default: Footfall's robot on --iface].
    #[arg(long, value_name = "FILE")]
    pub bus: Option<PathBuf>,
    /// The interface of Footfall's own robot, without --bus.
    #[arg(long, default_value = "can0", conflicts_with = "bus")]
    pub iface: String,
    /// More DBC files to decode with (their messages on their own identifiers).
    #[arg(long, value_name = "FILE.dbc")]
    pub dbc: Vec<PathBuf>,
    /// Write every frame in candump's log format (`candump -L`; `canplayer -I FILE` replays it).
    #[arg(long, value_name = "FILE.log")]
    pub candump: Option<PathBuf>,
    /// Write every frame, decoded, to an MCAP log (`/can`; Foxglove, PlotJuggler).
    #[arg(long, value_name = "FILE.mcap")]
    pub log: Option<PathBuf>,
    /// Print the table this often: seconds, "1s" or "500ms".
    #[arg(long, default_value = "1s", value_parser = parse_seconds)]
    pub every: f64,
    /// Stop after this many frames [default: at Ctrl-C].
    #[arg(long)]
    pub frames: Option<u64>,
    /// Print every frame decoded, one line each, as it comes.
    #[arg(long)]
    pub each: bool,
}

// "1", "1s" or "500ms" as seconds.
fn parse_seconds(text: &str) -> Result<f64, String> {
    let (number, scale) = if let Some(ms) = text.strip_suffix("ms") {
        (ms, 1e-3)
    } else {
        (text.strip_suffix('s').unwrap_or(text), 1.0)
    };
    match number.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v * scale),
        _ => Err(format!("`{text}`: a positive time, as \"1s\" or \"500ms\"")),
    }
}

/// `footfall-controller send-policy`'s arguments.
#[derive(Debug, Clone, Args)]
pub struct SendPolicyArgs {
    /// The policy: a .fflp that `footfall-sim learn` wrote.
    pub policy: PathBuf,
    /// The bus the controller is on.
    #[command(flatten)]
    pub bus: BusArgs,
}

/// `footfall-controller check`'s arguments.
#[derive(Debug, Clone, Args)]
pub struct CheckArgs {
    /// The robot's bus description [default: Footfall's robot on --iface].
    #[arg(long, value_name = "FILE")]
    pub bus: Option<PathBuf>,
    /// The interface of Footfall's own robot, without --bus.
    #[arg(long, default_value = "can0", conflicts_with = "bus")]
    pub iface: String,
    /// Only print the readings and the missing nodes for this long, s (no questions; for
    /// scripts) [default: the guided check, on a terminal].
    #[arg(long, value_name = "S")]
    pub duration_s: Option<f64>,
}

/// `footfall-controller zero`'s arguments.
#[derive(Debug, Clone, Args)]
pub struct ZeroArgs {
    /// The joint: hip_l, knee_l, hip_r or knee_r. Hold it at its zero (Table III: the thigh
    /// straight down, the knee straight) while this runs.
    pub joint: String,
    /// The robot's bus description.
    #[arg(long, value_name = "FILE")]
    pub bus: PathBuf,
}

/// `footfall-controller`'s arguments.
#[derive(Debug, Clone, Args)]
pub struct ControllerArgs {
    /// The SocketCAN interface: can0 on the robot (`ip link set can0 type can bitrate 1000000 &&
    /// ip link set up can0`), vcan0 against `footfall-sim can-node`.
    #[arg(long, default_value = "can0", conflicts_with = "bus")]
    pub iface: String,
    /// The robot's bus description (`robot-bus.toml`: its drives, ODrive, MIT or Footfall's,
    /// and its interfaces, one or two; docs/robot-bus/): instead of --iface and --robot, for a
    /// robot whose drives are not Footfall's own [default: Footfall's robot on --iface].
    #[arg(long, value_name = "FILE")]
    pub bus: Option<PathBuf>,
    /// A policy blob (`footfall-sim learn`'s policy-N.bin, or this runner's policy.bin) to walk
    /// with, or to go on learning from with --learn.
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Learn on the bus (Section III, the simulator's learner) instead of only walking.
    #[arg(long)]
    pub learn: bool,
    /// Where to write report.json (and, with --learn, policy.bin after every trial).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The flight recorder: every tick, section, event and the bus at 10 Hz in an MCAP log
    /// (Foxglove, PlotJuggler) [default: <out>/run.mcap with --out, else none].
    #[arg(long, value_name = "FILE.mcap", conflicts_with = "no_log")]
    pub log: Option<PathBuf>,
    /// No flight recorder log, even with --out.
    #[arg(long)]
    pub no_log: bool,
    /// The log is finished and the next file begun past this size, MiB.
    #[arg(long, default_value_t = 1024)]
    pub log_max_mib: u64,
    /// The robot: five-link or three-link (with --bus, the file says).
    #[arg(long, default_value = "five-link", conflicts_with = "bus")]
    pub robot: String,
    /// Run the loop under SCHED_FIFO at this priority (1-99; needs root or CAP_SYS_NICE).
    #[arg(long)]
    pub rt_priority: Option<i32>,
    /// Lock all memory (mlockall), so no page fault reaches the loop.
    #[arg(long)]
    pub lock_memory: bool,
    /// Stop after this many control cycles.
    #[arg(long, conflicts_with = "steps")]
    pub cycles: Option<u64>,
    /// Stop after this many steps, over all trials.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Stop after this many trials.
    #[arg(long)]
    pub trials: Option<u32>,
    /// Steps after which a trial succeeds (the paper: 50); 0 walks on.
    #[arg(long, default_value_t = 50)]
    pub steps_per_trial: u32,
    /// Stop a trial that has neither fallen nor reached --steps-per-trial after this long, s,
    /// and start the next (`footfall-sim learn`'s limit); 0: never [default: 60, none with
    /// --steps-per-trial 0].
    #[arg(long, value_name = "S")]
    pub trial_time_limit_s: Option<f32>,
    /// Torque-off time before the first trial and between trials, ms (the simulator node puts the
    /// robot back after 100 ms of it; on the real robot, the operator's time).
    #[arg(long, default_value_t = 500)]
    pub rest_ms: u32,
    /// Lockstep with a simulator node (`footfall-sim can-node --lockstep`): each tick waits for
    /// the answers to the last COMMAND; deterministic, no deadlines.
    #[arg(long)]
    pub lockstep: bool,
    /// Lockstep: the longest wait for one cycle's answers, ms.
    #[arg(long, default_value_t = 100)]
    pub feedback_timeout_ms: u64,
    /// The learning run's seed, as `footfall-sim learn`'s seeds are numbered: with the same
    /// seed and configuration, on a simulator node in lockstep, --learn runs the trials `learn
    /// --sensing bus` runs (LearnerConfig::with_run_seed mixes it, for both).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The configuration the policy was learned with (`firmware/src/profile.rs`): `learning`
    /// (the default, what `footfall-sim learn` uses) or `as-printed` (`learn --as-printed`). It
    /// sets the servo, the exploration and the learner's priors, with and without --learn; a
    /// blob of another profile is refused, saying which it was learned with.
    #[arg(long, default_value = "learning")]
    pub profile: String,
    /// Multiply every servo stiffness of the paper's gains by this and every damping by its
    /// square root, instead of the profile's scale (`learning`: 5.25, `as-printed`: 1;
    /// docs/choices.md, "Learning on this plant"). A blob learned at another scale is refused.
    #[arg(long)]
    pub servo_gain_scale: Option<f32>,
    /// The torque your drives deliver, N·m, at every joint: the servo saturates there, so that
    /// no drive clips a command the controller does not know about [default: the built-in boom
    /// robot's 5 N·m, what `footfall-sim can-node` simulates]. Part of the blob's fingerprint:
    /// learn with the robot's limits (a robot file's `hip_torque_limit_nm`, `knee_torque_limit_nm`).
    #[arg(long, value_name = "NM")]
    pub torque_limit_nm: Option<f32>,
}

impl ControllerArgs {
    /// Where the flight recorder logs: `--log`, else `<out>/run.mcap`, unless `--no-log`.
    pub fn log_path(&self) -> Option<PathBuf> {
        if self.no_log {
            return None;
        }
        self.log
            .clone()
            .or_else(|| self.out.as_ref().map(|dir| dir.join("run.mcap")))
    }

    /// The profile these arguments select: `--profile`, on `--robot`, at `--servo-gain-scale`.
    pub fn profile(&self) -> Result<Profile, CliError> {
        let name = ProfileName::parse(&self.profile)
            .ok_or_else(|| format!("--profile {}: {}", self.profile, UnknownProfile))?;
        let mut profile = Profile::named(name);
        let robot = match &self.bus {
            Some(_) => match self.robot_bus()?.robot.topology {
                Topology::HipsAndKnees => "five-link",
                Topology::HipsOnly => "three-link",
            },
            None => self.robot.as_str(),
        };
        match robot {
            "five-link" => {}
            "three-link" => {
                let scale = profile.servo_gain_scale;
                profile.controller = ControllerConfig::three_link();
                profile = profile.with_servo_gain_scale(scale);
            }
            other => return Err(format!("--robot {other}: five-link or three-link").into()),
        }
        if let Some(scale) = self.servo_gain_scale {
            if !(scale.is_finite() && scale > 0.0) {
                return Err(format!("--servo-gain-scale {scale}: must be > 0").into());
            }
            profile = profile.with_servo_gain_scale(scale);
        }
        if let Some(limit) = self.torque_limit_nm {
            if !(limit.is_finite() && limit > 0.0) {
                return Err(format!(
                    "--torque-limit-nm {limit}: give the torque your drives deliver, N·m (> 0)"
                )
                .into());
            }
            profile = profile.with_torque_limits([limit; 4]);
        }
        Ok(profile)
    }

    /// The robot's bus: `--bus`'s file, or Footfall's own robot on `--iface`.
    pub fn robot_bus(&self) -> Result<RobotBusDescription, CliError> {
        match &self.bus {
            Some(path) => Ok(RobotBusDescription::read(path)
                .map_err(|e| format!("--bus {}: {e}", path.display()))?),
            None => {
                let topology = match self.robot.as_str() {
                    "three-link" => Topology::HipsOnly,
                    _ => Topology::HipsAndKnees,
                };
                Ok(RobotBusDescription::builtin(topology, &self.iface))
            }
        }
    }

    /// The runner's configuration for these arguments.
    pub fn config(&self) -> Result<RunnerConfig, CliError> {
        let mut config = RunnerConfig::of_profile(self.profile()?);
        config.controller.gait.steps_per_trial =
            (self.steps_per_trial > 0).then_some(self.steps_per_trial);
        config.learner = config.learner.with_run_seed(self.seed);
        config.max_trial_cycles = match self.trial_time_limit_s {
            Some(s) if !(s.is_finite() && s >= 0.0) => {
                return Err(format!("--trial-time-limit-s {s}: must be a number of s ≥ 0").into());
            }
            Some(s) => (s > 0.0).then(|| config.cycles_of_s(s)),
            None => config.max_trial_cycles.filter(|_| self.steps_per_trial > 0),
        };
        let period_ms = config.period_us() as f64 / 1000.0;
        config.rest_cycles = (f64::from(self.rest_ms) / period_ms).round() as u32;
        config.pacing = if self.lockstep {
            Pacing::Lockstep {
                feedback_timeout: Duration::from_millis(self.feedback_timeout_ms.max(1)),
            }
        } else {
            Pacing::Deadlines
        };
        config.limits = Limits {
            cycles: self.cycles,
            trials: self.trials,
            steps: self.steps,
        };
        Ok(config)
    }

    /// The foot placement: a learner or a policy, loaded from `--policy` if given.
    pub fn placement(&self, config: &RunnerConfig) -> Result<Placement, CliError> {
        let mut placement = if self.learn {
            Placement::learner(config.learner)
        } else {
            Placement::policy_only(&config.learner)
        }
        .map_err(|e| format!("the learner's grids: {e:?}"))?;
        match &self.policy {
            Some(path) => {
                let blob = fs::read(path)
                    .map_err(|e| format!("cannot read policy {}: {e}", path.display()))?;
                placement
                    .load(&blob, config.fingerprint())
                    .map_err(|e| match e {
                        params::ParamsError::FingerprintMismatch { blob, .. } => format!(
                            "policy {}: blob learned for another configuration: {}",
                            path.display(),
                            config.as_profile().explain_fingerprint(blob)
                        ),
                        e => format!("policy {}: {e}", path.display()),
                    })?;
            }
            // The 3-link robot places no feet: its controller needs no policy.
            None if !self.learn
                && config
                    .controller
                    .topology
                    .has(footfall_hal::types::Joint::KneeL) =>
            {
                return Err("give --policy FILE to walk a policy, or --learn to learn".into());
            }
            None => {}
        }
        Ok(placement)
    }
}

/// Opens `iface` for the controller, saying what to do when that fails; behind a transmit queue
/// (a full socket is back-pressure: the runner sends what waits as the interface drains).
pub fn open(iface: &str) -> Result<Queued<SocketBus>, CliError> {
    open_with_filters(iface, Role::Controller.filters()).map(Queued::new)
}

/// Opens every interface of `bus` for the controller, with the filters of its drives, each behind
/// a transmit queue, as one routed driver; and checks that the drives can give the torque the servo may ask
/// (`torque_limit_nm`: the servo's saturation, per joint).
pub fn open_bus(
    bus: &RobotBusDescription,
    torque_limit_nm: [f32; 4],
) -> Result<Routed<Queued<SocketBus>>, CliError> {
    check_torque_limits(bus, torque_limit_nm)?;
    let mut sockets = Vec::with_capacity(bus.buses.len());
    for (i, b) in bus.buses.iter().enumerate() {
        let filters = bus.robot.filters(Role::Controller, i as u8);
        sockets.push(Queued::new(open_with_filters(&b.interface, &filters)?));
    }
    Routed::new(sockets, bus.robot, Role::Controller)
        .ok_or_else(|| "the description's bus count and its [[bus]] tables differ".into())
}

/// Says so when a bus of `bus` would carry more than the protocol's 60 % worst case at 1 kHz
/// (`drives::load`): it may still run (the nominal load is lower), without the margin the budget
/// keeps for retransmissions and a transfer.
pub fn warn_bus_load(bus: &RobotBusDescription) {
    let example = if bus
        .robot
        .present()
        .any(|(_, d)| matches!(d.drive, Drive::Mit { .. }))
    {
        "docs/robot-bus/mit-two-buses.toml"
    } else {
        "docs/robot-bus/odrive-two-buses.toml"
    };
    for (i, l) in loads(&bus.robot).iter().enumerate() {
        if l.worst_case > LOAD_BUDGET {
            // Past the whole bit rate a cycle's frames do not fit its millisecond: the last
            // replies come late every cycle and the readings go stale.
            let outcome = if l.worst_case > 1.0 {
                "more than the wire carries in a cycle, so its readings will go stale".to_string()
            } else {
                format!("over the {:.0} % budget", 100.0 * LOAD_BUDGET)
            };
            eprintln!(
                "footfall-controller: warning: {} carries {:.1} % of its bit rate at worst \
                 ({:.1} % nominal), {outcome}: put each leg on a bus of its own ({example})",
                bus.buses.get(i).map_or("a bus", |b| b.interface.as_str()),
                100.0 * l.worst_case,
                100.0 * l.nominal,
            );
        }
    }
}

/// Refuses a description whose drives deliver less than the servo may command: the drive would
/// clip a torque the controller does not know about (docs/architecture.md: the robot's limits
/// are the controller's).
pub fn check_torque_limits(
    bus: &RobotBusDescription,
    torque_limit_nm: [f32; 4],
) -> Result<(), CliError> {
    for (joint, d) in bus.robot.present() {
        let servo = torque_limit_nm[joint.index()];
        if d.torque_limit_nm < servo {
            return Err(format!(
                "joints.{}.torque_limit_nm = {} N·m, but the servo may ask {servo} N·m: give \
                 --torque-limit-nm {} (and a policy learned with it), or a drive that gives {servo}",
                joint_key(joint),
                d.torque_limit_nm,
                d.torque_limit_nm
            )
            .into());
        }
    }
    Ok(())
}

/// What `controller` may ask of each joint: its mechanical limits (the safety gate's) and the
/// largest gains of eq. (8) there (a knee's, stance or swing).
pub fn joint_demands(controller: &ControllerConfig) -> [JointDemand; 4] {
    let (safety, servo) = (&controller.safety, &controller.servo);
    Joint::ALL.map(|joint| {
        let (limit, gains) = if joint.is_knee() {
            (safety.knee_limit_rad, [servo.swing_knee, servo.stance_knee])
        } else {
            (safety.hip_limit_rad, [servo.hip, servo.hip])
        };
        JointDemand {
            angle_min_rad: limit.min,
            angle_max_rad: limit.max,
            k_max_nm_per_rad: gains[0].k_nm_per_rad.max(gains[1].k_nm_per_rad),
            b_max_nm_s_per_rad: gains[0].b_nm_s_per_rad.max(gains[1].b_nm_s_per_rad),
        }
    })
}

/// Refuses a description whose MIT drives cannot carry what `controller` asks: a P_MAX short of
/// a joint's limits at the motor, or, where the drive runs the servo, a gain at the motor beyond
/// its KP_MAX or KD_MAX (`RobotBus::check_mit_demands`; the message names the fix).
pub fn check_mit_demands(
    bus: &RobotBusDescription,
    controller: &ControllerConfig,
) -> Result<(), CliError> {
    bus.robot
        .check_mit_demands(&joint_demands(controller))
        .map_err(|e| format!("robot bus description: {e}").into())
}

fn open_with_filters(iface: &str, filters: &[Filter]) -> Result<SocketBus, CliError> {
    SocketBus::open_with_filters(iface, filters).map_err(|e| -> CliError {
        match &e {
            SocketError::Io(io) if io.raw_os_error() == Some(libc::ENODEV) => format!(
                "no CAN interface `{iface}` ({io}): on the robot `ip link set {iface} type can bitrate 1000000 && ip link set up {iface}`; for tests `ip link add dev {iface} type vcan && ip link set up {iface}`"
            )
            .into(),
            SocketError::Io(io) if io.raw_os_error() == Some(libc::EAFNOSUPPORT) => format!(
                "this kernel has no SocketCAN ({io}); the vcan tests run in a VM: bash .ci/vm/hil.sh"
            )
            .into(),
            _ => format!("cannot open CAN interface `{iface}`: {e}").into(),
        }
    })
}

/// The stop flag, set by SIGINT and SIGTERM.
pub fn stop_on_signals() -> io::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))?;
    }
    Ok(stop)
}

/// Writes `bytes` to `path` whole or not at all ([`atomic_write_file`]: a temporary file in the
/// same folder, synced, renamed over `path`, the folder synced).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let mut file = atomic_write_file::AtomicWriteFile::open(path)?;
    file.write_all(bytes)?;
    file.commit()
}

/// Saves the learned state after each trial: encoded in the loop into a buffer taken from a
/// pool of two, written by a thread, so the 1 kHz loop never waits on the disk. With both
/// buffers at the writer a save is skipped (the next one carries it), and [`PolicySaver::finish`]
/// writes the final state itself if the last save was skipped: what is on disk at the end is
/// always the state after the last trial.
pub struct PolicySaver {
    full: Option<mpsc::SyncSender<Vec<u8>>>,
    empty: mpsc::Receiver<Vec<u8>>,
    writer: Option<thread::JoinHandle<io::Result<u32>>>,
    path: PathBuf,
    fingerprint: u32,
    /// Saves skipped because the writer was behind.
    pub skipped: u32,
    /// The last save was skipped: the file is behind the controller.
    behind: bool,
}

impl PolicySaver {
    /// A saver writing `dir/policy.bin` for blobs with `fingerprint`.
    pub fn new(dir: &Path, fingerprint: u32) -> PolicySaver {
        let path = dir.join("policy.bin");
        let (full_tx, full_rx) = mpsc::sync_channel::<Vec<u8>>(2);
        let (empty_tx, empty_rx) = mpsc::sync_channel::<Vec<u8>>(2);
        for _ in 0..2 {
            let _ = empty_tx.send(vec![0u8; params::max_encoded_len(Contents::ALL)]);
        }
        let writer_path = path.clone();
        let writer = thread::spawn(move || {
            let mut written = 0;
            for blob in full_rx {
                write_atomic(&writer_path, &blob)?;
                written += 1;
                // The loop may be gone; then the buffer is simply dropped.
                let _ = empty_tx.send(blob);
            }
            Ok(written)
        });
        PolicySaver {
            full: Some(full_tx),
            empty: empty_rx,
            writer: Some(writer),
            path,
            fingerprint,
            skipped: 0,
            behind: false,
        }
    }

    /// Encodes what `controller` has learned into `buffer`; `None` for a controller that does
    /// not learn or a buffer too small.
    fn encode(&self, controller: &Controller<Placement>, buffer: &mut Vec<u8>) -> Option<()> {
        let models = controller.placement().models()?;
        buffer.resize(params::max_encoded_len(Contents::ALL), 0);
        let snapshot = Snapshot {
            models,
            contents: Contents::ALL,
            oscillator: controller.oscillator().state(),
            trials: controller.placement().trials(),
            fingerprint: self.fingerprint,
        };
        let len = params::encode(&snapshot, buffer).ok()?;
        buffer.truncate(len);
        Some(())
    }

    /// Encodes what `controller` has learned and hands it to the writer, or skips the save if
    /// the writer still holds both buffers.
    pub fn save(&mut self, controller: &Controller<Placement>) {
        if controller.placement().models().is_none() {
            return;
        }
        let Ok(mut buffer) = self.empty.try_recv() else {
            self.skipped += 1;
            self.behind = true;
            return;
        };
        match self.encode(controller, &mut buffer) {
            Some(()) => {
                self.behind = false;
                if let Some(full) = &self.full {
                    let _ = full.send(buffer);
                }
            }
            None => {
                self.skipped += 1;
                self.behind = true;
            }
        }
    }

    /// Waits for the writer and, if the last save was skipped, writes `controller`'s state
    /// now (the loop is over, so waiting on the disk costs nothing). Returns how many blobs
    /// were written in all.
    pub fn finish(mut self, controller: &Controller<Placement>) -> io::Result<u32> {
        self.full = None;
        let mut written = match self.writer.take().map(thread::JoinHandle::join) {
            Some(Ok(result)) => result?,
            Some(Err(_)) => return Err(io::Error::other("the policy writer panicked")),
            None => 0,
        };
        if self.behind {
            let mut buffer = Vec::new();
            self.encode(controller, &mut buffer)
                .ok_or_else(|| io::Error::other("the learned state does not encode"))?;
            write_atomic(&self.path, &buffer)?;
            written += 1;
        }
        Ok(written)
    }
}

/// Runs the controller as `args` say until `stop` is set or a limit is reached.
pub fn run(args: &ControllerArgs, stop: &AtomicBool) -> Result<RunReport, CliError> {
    let config = args.config()?;
    let placement = args.placement(&config)?;
    if let Some(dir) = &args.out {
        fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    }
    let bus = args.robot_bus()?;
    warn_bus_load(&bus);
    check_mit_demands(&bus, &config.controller)?;
    let can = open_bus(&bus, config.controller.servo.torque_limit_nm)?;
    if args.lock_memory {
        lock_memory().map_err(|e| format!("--lock-memory: mlockall failed: {e}"))?;
    }
    if let Some(priority) = args.rt_priority {
        set_fifo_priority(priority)
            .map_err(|e| format!("--rt-priority {priority}: SCHED_FIFO refused: {e}"))?;
    }
    let mut saver = match (&args.out, args.learn) {
        (Some(dir), true) => Some(PolicySaver::new(dir, config.fingerprint())),
        _ => None,
    };
    let mut runner = Runner::with_robot_bus(can, config, placement, bus.robot);
    if let Some(path) = args.log_path() {
        let limits = recorder::Limits {
            max_bytes: args.log_max_mib.saturating_mul(1 << 20),
        };
        let recorder =
            Recorder::start(&path, limits).map_err(|e| format!("--log {}: {e}", path.display()))?;
        eprintln!("logging every tick to {}", path.display());
        runner = runner.with_recorder(recorder);
    }
    let report = runner.run(stop, |_: &TrialRecord, controller| {
        if let Some(saver) = saver.as_mut() {
            saver.save(controller);
        }
    })?;
    if let Some(saver) = saver {
        saver
            .finish(runner.controller())
            .map_err(|e| format!("saving the policy: {e}"))?;
    }
    if let Some(log) = runner.finish_log() {
        let log = log.map_err(|e| format!("finishing the log: {e}"))?;
        eprintln!(
            "log: {} tick, {} section, {} event messages in {} ({} records dropped)",
            log.messages[0],
            log.messages[1],
            log.messages[3],
            log.files
                .iter()
                .map(|f| f.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
            log.dropped
        );
    }
    if let Some(dir) = &args.out {
        let json = serde_json::to_vec_pretty(&report)?;
        write_atomic(&dir.join("report.json"), &json)
            .map_err(|e| format!("writing {}: {e}", dir.join("report.json").display()))?;
    }
    Ok(report)
}

/// The report in a few lines, for the terminal.
pub fn summary(report: &RunReport) -> String {
    let mut s = format!(
        "{} cycles ({}), {} trials, {} steps; bus: {} frames in, {} out, {} malformed",
        report.cycles,
        report.pacing,
        report.trials_ended,
        report.total_steps,
        report.bus.frames_received,
        report.bus.frames_sent,
        report.bus.malformed
    );
    if let Some(j) = &report.jitter {
        let us = |v: Option<u64>| v.map_or("-".to_string(), |v| format!("{v} µs"));
        s.push_str(&format!(
            "\nloop jitter: p50 {}, p99 {}, max {}; {} overruns in {} ticks",
            us(j.p50_us),
            us(j.p99_us),
            us(j.max_us),
            j.overruns,
            j.ticks
        ));
    }
    if let Some(code) = report.fault {
        s.push_str(&format!("\nfault latched: code {code}"));
    }
    if report.emergency_stop {
        s.push_str("\nemergency stop latched");
    }
    s
}

mod commands;
pub use commands::{
    MONITOR_RCVBUF_BYTES, run_check, run_clear, run_estop, run_monitor, run_send_policy, run_zero,
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_atomic_write_replaces_the_whole_file_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("footfall-cli-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let path = dir.join("policy.bin");
        write_atomic(&path, &[1; 100]).unwrap();
        write_atomic(&path, &[2; 10]).unwrap();
        assert_eq!(fs::read(&path).unwrap(), [2; 10]);
        assert!(!dir.join("policy.bin.tmp").exists());
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_command_line_is_consistent_and_walking_needs_a_policy() {
        use clap::CommandFactory;
        Cli::command().debug_assert();
        let cli = Cli::parse_from(["footfall-controller", "--iface", "vcan0"]);
        let config = cli.args.config().unwrap();
        assert_eq!(config.rest_cycles, 500);
        assert!(cli.args.placement(&config).is_err());
        let three = Cli::parse_from(["footfall-controller", "--robot", "three-link"]);
        let config = three.args.config().unwrap();
        assert!(three.args.placement(&config).is_ok());
        let bad = Cli::parse_from(["footfall-controller", "--robot", "seven-link"]);
        assert!(bad.args.config().is_err());
    }

    fn mit_description(model: &str, extra: &str) -> RobotBusDescription {
        let joint = |name: &str, id: u16| {
            format!(
                "[joints.{name}]\nkind = \"mit\"\ndrive_id = {id}\nreply_id = {}\n\
                 model = \"{model}\"\nvelocity_limit_rad_s = 5.0\n{extra}",
                0x0F0 + id
            )
        };
        let text = format!(
            "robot = \"five-link\"\nfoot_switches = \"boom\"\n[[bus]]\ninterface = \"can0\"\n{}{}{}{}",
            joint("hip_l", 2),
            joint("knee_l", 3),
            joint("hip_r", 4),
            joint("knee_r", 5)
        );
        RobotBusDescription::from_toml_str(&text).unwrap()
    }

    #[test]
    fn mit_drives_must_carry_the_joint_limits_and_the_servo_gains() {
        let learning = Profile::learning().controller;
        // The examples' AK80-9s, direct and servoing: 130° = 2.27 rad ≪ 12.5; the learning
        // gains (k 8 × 5.25 = 42 at most) ≪ 500.
        assert!(
            check_mit_demands(&mit_description("AK80-9", "servo = \"drive\"\n"), &learning).is_ok()
        );
        // Through a 6:1 gear the knee's 130° is 13.6 rad at the motor: over P_MAX.
        let geared = mit_description("AK80-9", "gear_ratio = 6.0\n");
        let e = check_mit_demands(&geared, &learning)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("P_MAX = 12.5") && e.contains("zero_offset_rad"),
            "{e}"
        );
        // The knee at 6:1 is refused (the hips' ±70° is 7.3 rad, within): the knee's limit is
        // the one named.
        let demands = joint_demands(&learning);
        let knee = demands[Joint::KneeL.index()];
        assert!((knee.angle_max_rad - 130f32.to_radians()).abs() < 1e-6);
        assert!(6.0 * 70f32.to_radians() < 12.5 && 6.0 * knee.angle_max_rad > 12.5);
        assert!(e.contains("joints.knee_l:"), "{e}");
        // Gains the drive cannot encode: a servo gain scale of 100 puts the stance knee's k at
        // 800 N·m/rad, over KP_MAX 500 with the drive servoing.
        let stiff = Profile::learning().with_servo_gain_scale(100.0).controller;
        let servoing = mit_description("AK80-9", "servo = \"drive\"\n");
        let e = check_mit_demands(&servoing, &stiff)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("k = 800")
                && e.contains("kp_max = 500")
                && e.contains("servo = \"controller\""),
            "{e}"
        );
        // The same gains with the controller servoing never reach the drive.
        assert!(check_mit_demands(&mit_description("AK80-9", ""), &stiff).is_ok());
    }
}
