//! Timing adaptation (Sections II-B and IV-B): `footfall-sim timing`.
//!
//! The oscillator's phase φ drives the walking pattern; with a fixed ω̂ it runs at its own pace
//! whatever the robot does, with the adaptation it follows the robot's steps:
//!
//! - eqs. (1)–(2): ω* = π/T from the measured half period, ω̂ₙ₊₁ = ω̂ₙ + K_ω(ω* − ω̂ₙ);
//! - eqs. (3)–(4): at a touchdown, φ is reset towards the leg's average touchdown phase φ̄.
//!
//! The paper's six walks and two more, each up to 60 s:
//!
//! | robot | slope | ω̂ | the paper |
//! |---|---|---|---|
//! | 3-link, sinusoid a = 10°, k = 5.0, b = 0.1 (eqs. 5–6) | 1° | fixed 10 rad/s | walks (Fig. 3 top) |
//! | 3-link | 4° | fixed | falls (Fig. 3 bottom) |
//! | 3-link | 1°, 4° | adapted, K_ω = K_φ = 0.3, φ̄ = 1.0 (right), π + 1.0 (left) | walks (Fig. 4) |
//! | 5-link, learned policy (Section IV-A) | 1° | fixed 8 rad/s | falls (Fig. 12 top) |
//! | 5-link, learned policy | 1° | adapted | walks (Fig. 12 bottom) |
//! | 5-link, learned policy | 4° | fixed, adapted | not run (the 3-link robot's steeper slope) |
//!
//! The last two are not in the paper: this project's learned controller walks on 1° at a fixed
//! ω̂ too, and they show where Section IV-B's finding appears on this plant (docs/choices.md).
//!
//! The 3-link robot runs the paper's servo (k = 5, b = 0.1; `--servo-gain-scale` for others)
//! and starts at φ = φ̄_right = 1.0 with both feet down 0.125 rad apart, rolling at the paper's
//! 0.2 m/s (the start sweep: docs/choices.md, "The 3-link start"); its straight swing leg clears
//! the ground by the simulator's compass-gait rule (`ground_sim` sets it). The 5-link robot
//! starts from the learning runs' initial step.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;
use footfall_firmware::controller::{Controller, ControllerConfig, FixedPlacement, Outcome};
use footfall_firmware::learner::{FootPlacement, Policy, PolicyOnly};
use footfall_firmware::oscillator::OscillatorConfig;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use super::files::{existing_learner_path, warn_if_old_learner_name, write_atomic};
use super::learn::SeedRun;
use super::plots::{self, TimePlot};
use super::records::{FRAME_INTERVAL_TICKS, FrameSample, LearnConfig};
use super::walk::{InitialStep, Sensing, Touchdown, TrialError, ground_sim, run_trial};
use crate::contact::ContactParams;
use crate::model::RobotModel;
use crate::robot::SimRobot;

/// The version of `timing.json`.
pub const TIMING_FORMAT: u32 = 2;
/// The paper's initial body velocity of the 3-link robot, m/s (Section II-B).
pub const THREE_LINK_START_VELOCITY_M_S: f64 = 0.2;
/// How much of a walk the stick figures show, s: a few steps (T = 0.63 s on the 3-link robot).
pub const FIGURE_WINDOW_S: f64 = 3.0;

/// Which robot and controller walks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Walker {
    /// The 3-link robot with the sinusoidal pattern (Section II-B).
    ThreeLink,
    /// The 5-link robot with a learned foot-placement policy (Section IV-B).
    LearnedFiveLink,
}

/// One walk of the comparison.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingCase {
    /// The robot and controller.
    pub walker: Walker,
    /// Downhill slope, degrees.
    pub slope_deg: f64,
    /// Timing adaptation (eqs. 1–4) on.
    pub adaptive: bool,
    /// Whether the paper reports that it walks (no fall); `None` for a walk it does not run.
    pub paper_walks: Option<bool>,
    /// The paper's figure, for file names and titles.
    pub figure: &'static str,
}

/// The paper's six walks (Figs. 3, 4 and 12), then the learned controller on the 3-link
/// robot's 4°.
pub const CASES: [TimingCase; 8] = [
    TimingCase {
        walker: Walker::ThreeLink,
        slope_deg: 1.0,
        adaptive: false,
        paper_walks: Some(true),
        figure: "fig3-fixed-1deg",
    },
    TimingCase {
        walker: Walker::ThreeLink,
        slope_deg: 4.0,
        adaptive: false,
        paper_walks: Some(false),
        figure: "fig3-fixed-4deg",
    },
    TimingCase {
        walker: Walker::ThreeLink,
        slope_deg: 1.0,
        adaptive: true,
        paper_walks: Some(true),
        figure: "fig4-adaptive-1deg",
    },
    TimingCase {
        walker: Walker::ThreeLink,
        slope_deg: 4.0,
        adaptive: true,
        paper_walks: Some(true),
        figure: "fig4-adaptive-4deg",
    },
    TimingCase {
        walker: Walker::LearnedFiveLink,
        slope_deg: 1.0,
        adaptive: false,
        paper_walks: Some(false),
        figure: "fig12-fixed-1deg",
    },
    TimingCase {
        walker: Walker::LearnedFiveLink,
        slope_deg: 1.0,
        adaptive: true,
        paper_walks: Some(true),
        figure: "fig12-adaptive-1deg",
    },
    TimingCase {
        walker: Walker::LearnedFiveLink,
        slope_deg: 4.0,
        adaptive: false,
        paper_walks: None,
        figure: "fig12-fixed-4deg",
    },
    TimingCase {
        walker: Walker::LearnedFiveLink,
        slope_deg: 4.0,
        adaptive: true,
        paper_walks: None,
        figure: "fig12-adaptive-4deg",
    },
];

impl TimingCase {
    /// A short name: robot, slope, ω̂.
    pub fn name(&self) -> String {
        let robot = match self.walker {
            Walker::ThreeLink => "3-link sinusoid",
            Walker::LearnedFiveLink => "5-link learned",
        };
        let timing = if self.adaptive {
            "adaptive ω̂"
        } else {
            "fixed ω̂"
        };
        format!("{robot}, {:.1}° downhill, {timing}", self.slope_deg)
    }
}

/// The outcome of one walk, as `timing.json` holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingResult {
    /// [`TimingCase::name`].
    pub name: String,
    /// The robot and controller.
    pub walker: Walker,
    /// Downhill slope, degrees.
    pub slope_deg: f64,
    /// Timing adaptation on.
    pub adaptive: bool,
    /// Steps (touchdowns) before the fall or the end.
    pub steps: u32,
    /// Simulated time at the fall, s; `None` if it walked to the end.
    pub fell_at_s: Option<f64>,
    /// How the walk ended: "walked", "stalled, N steps", "marched on the spot", "fell", "fault: …".
    pub outcome: String,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// Mean time from one touchdown to the next, s (the paper's T is twice it).
    pub mean_step_period_s: Option<f64>,
    /// ω̂ at the end, rad/s.
    pub final_omega_rad_s: f32,
    /// Forward travel of the hip, m.
    pub distance_m: f64,
    /// Whether it walked: no fall, at least [`MIN_WALK_STEPS`] steps (a robot that stalls on
    /// its feet does not walk), and at least [`MIN_ADVANCE_PER_STEP_M`] forward per step on
    /// average (nor does one marching on the spot).
    #[serde(default)]
    pub walked: bool,
    /// Whether the paper reports a walk without a fall; `None` for a walk it does not run.
    pub paper_walks: Option<bool>,
    /// Whether this run agrees with the paper; `None` for a walk it does not run.
    pub agrees_with_paper: Option<bool>,
}

/// One walk: its result and what the figures need.
pub struct TimingRun {
    /// The result.
    pub result: TimingResult,
    /// Every [`FRAME_INTERVAL_TICKS`] ms.
    pub frames: Vec<FrameSample>,
    /// (t in s, ω̂ in rad/s) every [`FRAME_INTERVAL_TICKS`] ms.
    pub omega: Vec<(f64, f64)>,
    /// Every touchdown, with the oscillator's phase and ω̂ after it.
    pub touchdowns: Vec<Touchdown>,
}

/// The 3-link controller of Section II-B: the sinusoid, fixed ω̂ = 10 rad/s or the adaptation,
/// no step limit, the paper's servo k = 5, b = 0.1 with both × `gain_scale` (damping by its
/// square root; 1: the paper's), saturating at the 3-link robot's motors.
pub fn three_link_controller(adaptive: bool, gain_scale: f32) -> ControllerConfig {
    let mut config = ControllerConfig::three_link();
    // × 1 leaves every gain as it is.
    config.servo = config.servo.with_gains_scaled(gain_scale);
    config.servo.torque_limit_nm = RobotModel::three_link().torque_limits_nm();
    if adaptive {
        config.oscillator = OscillatorConfig::three_link_adaptive();
    }
    config.gait.steps_per_trial = None;
    config
}

/// The legs' angle apart at the 3-link start, rad: the middle of the starts from which all four
/// of II-B's walks go at the paper's gains (0.05–0.175 rad at φ₀ = 1.0; docs/choices.md,
/// "The 3-link start").
pub const THREE_LINK_START_INTER_LEG_RAD: f64 = 0.125;

/// The 3-link start: both feet down [`THREE_LINK_START_INTER_LEG_RAD`] apart, rolling forward at
/// the paper's 0.2 m/s, the oscillator at φ = φ̄_right (just after the right touchdown).
pub fn three_link_start(config: &ControllerConfig) -> InitialStep {
    InitialStep {
        inter_leg_angle_rad: THREE_LINK_START_INTER_LEG_RAD,
        forward_velocity_m_s: THREE_LINK_START_VELOCITY_M_S,
        phase_rad: config.oscillator.phi_bar_init_rad[1],
        theta_act_rad: [0.0, 0.0],
    }
}

/// The 3-link robot of Table I walking the sinusoid on `slope_rad` for up to `max_duration_s`, its
/// servo gains × `gain_scale` ([`three_link_controller`]).
pub fn walk_three_link(
    slope_rad: f64,
    adaptive: bool,
    gain_scale: f32,
    max_duration_s: f64,
) -> Result<TimingRun, TrialError> {
    let config = three_link_controller(adaptive, gain_scale);
    let start = three_link_start(&config);
    walk_three_link_with(config, &start, slope_rad, max_duration_s)
}

/// The 3-link robot of Table I under `config` from `start` (for probing other gains or starts).
pub fn walk_three_link_with(
    config: ControllerConfig,
    start: &InitialStep,
    slope_rad: f64,
    max_duration_s: f64,
) -> Result<TimingRun, TrialError> {
    walk_three_link_on(config, start, slope_rad, None, max_duration_s)
}

/// [`walk_three_link_with`] on the default ground or one of `contact` (for probing grounds).
pub fn walk_three_link_on(
    config: ControllerConfig,
    start: &InitialStep,
    slope_rad: f64,
    contact: Option<ContactParams>,
    max_duration_s: f64,
) -> Result<TimingRun, TrialError> {
    walk_on(
        RobotModel::three_link(),
        slope_rad,
        contact,
        config,
        FixedPlacement { theta_act_rad: 0.0 },
        start,
        max_duration_s,
    )
}

/// The 5-link controller running a learned policy: the learning configuration with no step
/// limit, and with the adaptation of Section IV-B if `adaptive`.
pub fn learned_controller(base: &ControllerConfig, adaptive: bool) -> ControllerConfig {
    let mut config = *base;
    if adaptive {
        config.oscillator = OscillatorConfig::five_link_adaptive();
    }
    config.gait.steps_per_trial = None;
    config
}

/// The 5-link robot walking `policy` (no exploration) on `slope_rad` from the learning runs'
/// initial step, for up to `max_duration_s`.
pub fn walk_learned(
    learn: &LearnConfig,
    policy: &Policy,
    slope_rad: f64,
    adaptive: bool,
    max_duration_s: f64,
) -> Result<TimingRun, TrialError> {
    let config = learned_controller(&learn.controller, adaptive);
    walk_learned_with(learn, config, policy, slope_rad, None, max_duration_s)
}

/// The 5-link robot walking `policy` under `config`, on the default ground or one of `contact`
/// (for probing other oscillator settings and contact parameters).
pub fn walk_learned_with(
    learn: &LearnConfig,
    config: ControllerConfig,
    policy: &Policy,
    slope_rad: f64,
    contact: Option<ContactParams>,
    max_duration_s: f64,
) -> Result<TimingRun, TrialError> {
    walk_on(
        learn.model.clone(),
        slope_rad,
        contact,
        config,
        PolicyOnly::new(policy, learn.learner.action_range_rad()),
        &learn.initial_step,
        max_duration_s,
    )
}

// One walk on `slope_rad`, on the default ground or one of `contact`.
fn walk_on<P: FootPlacement>(
    model: RobotModel,
    slope_rad: f64,
    contact: Option<ContactParams>,
    config: ControllerConfig,
    placement: P,
    start: &InitialStep,
    max_duration_s: f64,
) -> Result<TimingRun, TrialError> {
    let initial = start.state(&model, slope_rad);
    let mut sim = ground_sim(model, slope_rad, initial);
    if let Some(contact) = contact {
        // A stiffer contact is integrated with proportionally shorter sub-steps: ω h of the
        // foot's contact spring stays that of the default ground.
        let stiffer = contact.stiffness_n_per_m / sim.world.contact.stiffness_n_per_m;
        sim.world.substeps = (sim.world.substeps as f64 * stiffer.sqrt()).ceil().max(1.0) as u32;
        sim.world.contact = contact;
    }
    let mut robot = SimRobot::new(sim)?;
    let x0_m = robot.world().state().q[0];
    let mut controller = Controller::new(config, placement);
    let sample = FrameSample::of;
    let mut frames = vec![sample(&robot, 0)];
    let mut omega = vec![(0.0, f64::from(config.oscillator.omega_init_rad_s))];
    let mut tick = 0u32;
    let record = run_trial(
        &mut robot,
        &mut controller,
        start.trial_start(),
        max_duration_s,
        |view| {
            tick += 1;
            if tick.is_multiple_of(FRAME_INTERVAL_TICKS) {
                frames.push(sample(view.robot, tick));
                omega.push((f64::from(tick) * 1e-3, f64::from(view.omega_hat_rad_s)));
            }
        },
    )?;
    let intervals: Vec<f64> = record
        .touchdowns
        .windows(2)
        .map(|w| w[1].time_s - w[0].time_s)
        .collect();
    let duration_s = (record.duration_s * 1000.0).round() / 1000.0;
    let (outcome, fell_at_s) = match record.outcome {
        Some(Outcome::Fell) => ("fell".to_string(), Some(duration_s)),
        Some(Outcome::Fault(code)) => (format!("fault: {code}"), Some(duration_s)),
        Some(Outcome::Success) | Some(Outcome::Stopped) | None => ("walked".to_string(), None),
    };
    let result = TimingResult {
        name: String::new(),
        walker: Walker::ThreeLink,
        slope_deg: slope_rad.to_degrees(),
        adaptive: config.oscillator.adapt_frequency,
        steps: record.steps,
        fell_at_s,
        outcome,
        duration_s,
        mean_step_period_s: (!intervals.is_empty())
            .then(|| intervals.iter().sum::<f64>() / intervals.len() as f64),
        final_omega_rad_s: controller.oscillator().omega_hat_rad_s(),
        distance_m: robot.world().state().q[0] - x0_m,
        walked: false,
        paper_walks: None,
        agrees_with_paper: None,
    };
    Ok(TimingRun {
        result,
        frames,
        omega,
        touchdowns: record.touchdowns,
    })
}

/// The least mean forward travel per step, m, of a walk. A step of these robots is 0.1–0.2 m;
/// at stiff gains and a fast ω̂ the 5-link robot can instead march on the spot, with its feet
/// coming down every 0.2 s but the hip advancing millimetres a step.
pub const MIN_ADVANCE_PER_STEP_M: f64 = 0.05;

/// The fewest steps of a walk: the paper's successful trial.
pub const MIN_WALK_STEPS: u32 = 50;

/// Runs one of [`CASES`] (`policy` for the learned 5-link cases).
pub fn run_case(
    case: &TimingCase,
    learn: &LearnConfig,
    policy: &Policy,
    three_link_gain_scale: f32,
    max_duration_s: f64,
) -> Result<TimingRun, TrialError> {
    let slope_rad = case.slope_deg.to_radians();
    let mut run = match case.walker {
        Walker::ThreeLink => walk_three_link(
            slope_rad,
            case.adaptive,
            three_link_gain_scale,
            max_duration_s,
        )?,
        Walker::LearnedFiveLink => {
            walk_learned(learn, policy, slope_rad, case.adaptive, max_duration_s)?
        }
    };
    let r = &mut run.result;
    r.name = case.name();
    r.walker = case.walker;
    r.paper_walks = case.paper_walks;
    let advanced = r.distance_m >= MIN_ADVANCE_PER_STEP_M * f64::from(r.steps);
    r.walked = r.fell_at_s.is_none() && r.steps >= MIN_WALK_STEPS && advanced;
    if r.fell_at_s.is_none() && !r.walked {
        r.outcome = if advanced {
            format!("stalled, {} steps", r.steps)
        } else {
            "marched on the spot".into()
        };
    }
    r.agrees_with_paper = case.paper_walks.map(|walks| r.walked == walks);
    Ok(run)
}

/// `timing.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingSummary {
    /// [`TIMING_FORMAT`].
    pub format: u32,
    /// "timing".
    pub experiment: String,
    /// The longest walk, s.
    pub max_duration_s: f64,
    /// The learned policy's file.
    pub policy: String,
    /// The walks, in the order of [`CASES`].
    pub cases: Vec<TimingResult>,
}

/// The table `timing` prints.
pub fn table(results: &[TimingResult]) -> String {
    let mut out = format!(
        "{:<44} {:>6} {:>19} {:>13} {:>12} {:>10} {:>7}\n",
        "walk", "steps", "outcome", "mean step s", "final ω̂", "distance", "paper"
    );
    for r in results {
        let outcome = match r.fell_at_s {
            Some(t) => format!("{} at {t:.1} s", r.outcome),
            None if !r.walked => r.outcome.clone(),
            None => format!("walked {:.0} s", r.duration_s),
        };
        let paper = match (r.paper_walks, r.agrees_with_paper) {
            (Some(true), Some(true)) => "walks ✓",
            (Some(false), Some(true)) => "falls ✓",
            (Some(true), _) => "walks ✗",
            (Some(false), _) => "falls ✗",
            (None, _) => "—",
        };
        out.push_str(&format!(
            "{:<44} {:>6} {:>19} {:>13} {:>12} {:>10} {:>7}\n",
            r.name,
            r.steps,
            outcome,
            r.mean_step_period_s
                .map_or("—".into(), |t| format!("{t:.3}")),
            format!("{:.2} rad/s", r.final_omega_rad_s),
            format!("{:.2} m", r.distance_m),
            paper
        ));
    }
    out
}

/// `footfall-sim timing`: Sections II-B and IV-B.
#[derive(Debug, clap::Args)]
pub struct TimingArgs {
    /// The learned 5-link policy (a blob written by `learn`) [default: DIR/learner-1.bin,
    /// learned first with seed 1 and 150 trials if absent].
    #[arg(long, value_name = "FILE")]
    pub policy: Option<PathBuf>,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "out/timing")]
    pub out: PathBuf,
    /// The longest walk, s.
    #[arg(long, value_name = "S", default_value_t = 60.0)]
    pub duration: f64,
    /// Write timing.json but no figures.
    #[arg(long)]
    pub no_plots: bool,
    /// The 3-link robot's servo gains × this (damping by its square root) [default: 1, the
    /// paper's k = 5, b = 0.1]. The learned 5-link walks keep their profile's gains.
    #[arg(long, default_value_t = 1.0)]
    pub servo_gain_scale: f32,
}

fn steps(n: u32) -> String {
    if n == 1 {
        "1 step".into()
    } else {
        format!("{n} steps")
    }
}

// The default policy: seed 1, the paper's 150 trials.
const DEFAULT_SEED: u64 = 1;
const DEFAULT_TRIALS: u32 = 150;

/// Loads the policy in the file `path` for `learn`'s configuration ([`Profile::load_policy`]),
/// an error naming the file.
///
/// [`Profile::load_policy`]: footfall_firmware::profile::Profile::load_policy
pub fn load_policy(path: &Path, learn: &LearnConfig) -> anyhow::Result<Box<Policy>> {
    let blob =
        std::fs::read(path).with_context(|| format!("cannot read policy {}", path.display()))?;
    crate::experiments::policy::load_policy(learn, &blob)
        .with_context(|| format!("policy {}", path.display()))
}

// Learns the default policy into `path` with a progress bar.
fn learn_default_policy(path: &Path, learn: &LearnConfig) -> anyhow::Result<()> {
    eprintln!(
        "footfall-sim: no --policy given and {} absent: learning one (seed {DEFAULT_SEED}, {DEFAULT_TRIALS} trials)",
        path.display()
    );
    let bar = ProgressBar::new(u64::from(DEFAULT_TRIALS));
    bar.set_style(
        ProgressStyle::with_template("{prefix:>8} [{bar:30.cyan/blue}] {pos:>4}/{len} {msg}")
            .expect("the template is valid")
            .progress_chars("=> "),
    );
    bar.set_prefix(format!("seed {DEFAULT_SEED}"));
    let mut run = SeedRun::new(learn, DEFAULT_SEED)?;
    for _ in 0..DEFAULT_TRIALS {
        let t = run.run_trial()?;
        bar.set_message(format!("{} steps", t.steps));
        bar.inc(1);
    }
    bar.finish();
    let blob = run.encode().map_err(|e| anyhow::anyhow!("{e}"))?;
    write_atomic(path, &blob)?;
    Ok(())
}

/// Runs `footfall-sim timing`.
pub fn run(args: &TimingArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    if !(args.duration.is_finite() && args.duration > 0.0 && args.duration <= 3600.0) {
        anyhow::bail!(
            "--duration {}: must be a number of seconds in (0, 3600]",
            args.duration
        );
    }
    if !(args.servo_gain_scale.is_finite() && (0.01..=100.0).contains(&args.servo_gain_scale)) {
        anyhow::bail!(
            "--servo-gain-scale {}: must be a number in [0.01, 100] (1: the paper's k = 5, b = 0.1)",
            args.servo_gain_scale
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    // The policy learned when none is given is `learn`'s seed 1 with its defaults (through the
    // bus's sensing): the board's default policy. The walks below read the simulator's state
    // (ideal sensing), as Section II-B's and IV-B's comparisons of timing need.
    let learned = LearnConfig::section_iv_a();
    let learn = LearnConfig {
        sensing: Sensing::Ideal,
        ..learned.clone()
    };
    let policy_path = match &args.policy {
        Some(path) => {
            warn_if_old_learner_name(path);
            path.clone()
        }
        None => {
            let path = existing_learner_path(&args.out, DEFAULT_SEED);
            if !path.exists() {
                learn_default_policy(&path, &learned)?;
            }
            path
        }
    };
    let policy = load_policy(&policy_path, &learn)?;

    let mut runs = Vec::new();
    for case in &CASES {
        let run = run_case(case, &learn, &policy, args.servo_gain_scale, args.duration)
            .with_context(|| format!("walk `{}`", case.name()))?;
        runs.push((case, run));
    }
    let results: Vec<TimingResult> = runs.iter().map(|(_, r)| r.result.clone()).collect();
    let summary = TimingSummary {
        format: TIMING_FORMAT,
        experiment: "timing".into(),
        max_duration_s: args.duration,
        policy: policy_path.display().to_string(),
        cases: results.clone(),
    };
    let json = serde_json::to_vec_pretty(&summary).context("timing.json")?;
    write_atomic(&args.out.join("timing.json"), &json)?;

    let mut written = 1;
    if !args.no_plots {
        for (case, run) in &runs {
            let end_s = run.result.duration_s;
            // A walk: its first steps; a fall: the steps that led to it.
            let window = match run.result.fell_at_s {
                Some(t) => ((t - FIGURE_WINDOW_S).max(0.0), t),
                None => (0.0, end_s.min(FIGURE_WINDOW_S)),
            };
            let model = match case.walker {
                Walker::ThreeLink => RobotModel::three_link(),
                Walker::LearnedFiveLink => learn.model.clone(),
            };
            let what = match run.result.fell_at_s {
                Some(t) => format!("fell after {} at {t:.1} s", steps(run.result.steps)),
                None => format!("{} in {:.0} s", steps(run.result.steps), end_s),
            };
            written += plots::stick_figures(
                &args.out.join(case.figure),
                &model,
                case.slope_deg,
                &run.frames,
                window,
                0.1,
                format!(
                    "{}: {what}; t = {:.1}–{:.1} s",
                    case.name(),
                    window.0,
                    window.1
                ),
            )?
            .len();
        }
        let series: Vec<(String, Vec<(f64, f64)>)> = runs
            .iter()
            .filter(|(case, _)| case.adaptive)
            .map(|(case, run)| (case.name(), run.omega.clone()))
            .collect();
        written += plots::save_time_plot(
            &TimePlot {
                series: &series,
                title: "Estimated walking frequency with timing adaptation (Fig. 5)".into(),
                y_desc: "estimated ω (rad/s)".into(),
            },
            &args.out.join("fig5-omega"),
        )?
        .len();
    }
    print!("{}", table(&results));
    let servo = three_link_controller(false, args.servo_gain_scale)
        .servo
        .hip;
    let agree = |walker: Walker| {
        let of = results
            .iter()
            .zip(&CASES)
            .filter(|(r, c)| c.walker == walker && r.agrees_with_paper.is_some());
        let n = of.clone().count();
        (
            of.filter(|(r, _)| r.agrees_with_paper == Some(true))
                .count(),
            n,
        )
    };
    let (three, three_of) = agree(Walker::ThreeLink);
    let (five, five_of) = agree(Walker::LearnedFiveLink);
    println!(
        "as the paper: {three} of II-B's {three_of} (3-link, k = {:.2}, b = {:.3}, the default ground), {five} of IV-B's {five_of} (5-link, the policy's profile)",
        servo.k_nm_per_rad, servo.b_nm_s_per_rad
    );
    eprintln!(
        "footfall-sim: {} walks of up to {:.0} s in {:.1} s; wrote timing.json and {} figure files to {}",
        CASES.len(),
        args.duration,
        started.elapsed().as_secs_f64(),
        written - 1,
        args.out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_three_link_walks_run_at_the_papers_gains_from_the_papers_speed() {
        let config = three_link_controller(true, 1.0);
        let paper = ControllerConfig::three_link().servo;
        assert_eq!(config.servo.hip, paper.hip);
        assert_eq!(
            (paper.hip.k_nm_per_rad, paper.hip.b_nm_s_per_rad),
            (5.0, 0.1)
        );
        let start = three_link_start(&config);
        // At φ̄_right = 1.0, rolling at 0.2 m/s.
        assert!((f64::from(start.phase_rad) - 1.0).abs() < 1e-6);
        assert!((start.forward_velocity_m_s - 0.2).abs() < 1e-12);
        assert!(config.oscillator.adapt_frequency && config.oscillator.reset_phase);
        assert!(!three_link_controller(false, 1.0).oscillator.adapt_frequency);
        assert_eq!(config.gait.steps_per_trial, None);
    }

    #[test]
    fn a_case_agrees_with_the_paper_when_its_fall_matches() {
        // Every case the paper lists: four walk, two fall; two more it does not run.
        let count = |p: Option<bool>| CASES.iter().filter(|c| c.paper_walks == p).count();
        assert_eq!(
            (count(Some(true)), count(Some(false)), count(None)),
            (4, 2, 2)
        );
        let names: std::collections::HashSet<_> = CASES.iter().map(|c| c.figure).collect();
        assert_eq!(names.len(), CASES.len(), "one file name per case");
    }
}
