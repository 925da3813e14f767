//! `footfall-sim`: the simulator's command line.
//!
//! ```text
//! footfall-sim simulate SCENARIO.toml --out traj.csv     run a scenario, write the CSV trace
//! footfall-sim render traj.csv --out walk.svg            draw it as stick figures (.svg or .png)
//! footfall-sim can-node --iface vcan0 --robot five-link  the robot as CAN nodes (feature socketcan)
//! ```
//!
//! Each subcommand is one function taking its parsed arguments; a new subcommand is a variant
//! of [`Command`], an `Args` struct and a function. Errors end the program with exit code 1 and
//! one line on stderr: `footfall-sim: error: <what>: <why>`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};

use footfall_hal::types::Topology;
use footfall_sim::log_plot;
use footfall_sim::model::{RobotModel, load_robot};
use footfall_sim::render::{self, RenderOptions};
use footfall_sim::scenario::{ModeSpec, Scenario};
use footfall_sim::trace::{META_FORMAT, Trace, TraceMeta, TraceWriter};

const TRACE_HELP: &str = "\
The trace (CSV, one header row, one row per 1 ms control tick), SI units:
  t                                 s      time at the start of the tick
  x, z                              m      hip position, world frame (forward, up)
  hip_l, knee_l, hip_r, knee_r      rad    joint angles (Table III; no knees on the 3-link robot)
  x_dot, z_dot                      m/s    hip velocity
  hip_l_dot, ..., knee_r_dot        rad/s  joint velocities
  tau_hip_l, ..., tau_knee_r        N·m    torque applied over the tick, after the motor limits
  contact_l, contact_r              0/1    foot switch closed at t
Next to it, <out>.meta.toml records the robot and the slope for `render`.";

/// The simulator of the paper's 3-link and 5-link bipeds (Morimoto et al. 2004).
#[derive(Debug, Parser)]
#[command(name = "footfall-sim", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a scenario file and write its trajectory as CSV.
    #[command(after_long_help = TRACE_HELP)]
    Simulate(SimulateArgs),
    /// Draw a trajectory as stick figures on the slope (the paper's Figs. 3, 4, 8, 12).
    Render(RenderArgs),
    /// Draw channels of a flight-recorder log (from footfall-controller, `simulate --log` or
    /// `learn --log-trials`) over time.
    Plot(PlotArgs),
    /// Learn to walk (Section IV-A): seeds in parallel, summary.json, policies, Figs. 8-11, 13.
    Learn(footfall_sim::experiments::learn::LearnArgs),
    /// Join the parts of a sweep learned by `learn --shard K/N` into the directory one `learn`
    /// of every seed writes: summary.json and each seed's files; with --robustness, the parts
    /// of `robustness --shard K/N` into one robustness.json and heat map (docs/cluster/).
    Merge(footfall_sim::experiments::learn::MergeArgs),
    /// Fixed against adapted walking frequency on slopes (Sections II-B, IV-B; Figs. 3-5, 12).
    Timing(footfall_sim::experiments::timing::TimingArgs),
    /// The learned cycle's fixed point, its Jacobian (eq. 21) and eigenvalues (Section IV-C).
    Stability(footfall_sim::experiments::stability::StabilityArgs),
    /// The policies `learn` wrote, walked on a grid of robots other than the one they learned
    /// on: sensing (coarser encoders, velocity noise, older readings) × plant (link masses
    /// ±20 %, ground stiffness and damping ±50 %, friction −50 %) × slope (0°, 1°, 3°); a table,
    /// robustness.json and a heat map (robustness.svg, .png) in the directory; `--shard K/N`
    /// walks part K of N of the cells, for `merge --robustness`.
    Robustness(footfall_sim::experiments::robustness::RobustnessArgs),
    /// The controller's state estimate against the simulator's true state, per sensing and
    /// estimator, for the policies `learn` wrote.
    Estimation(footfall_sim::experiments::estimation::EstimationArgs),
    /// The simulated robot as the drives and boom board on a CAN bus (docs/protocol.md), until
    /// SIGINT or SIGTERM.
    #[cfg(all(feature = "socketcan", target_os = "linux"))]
    CanNode(footfall_sim::can_node::cli::CanNodeArgs),
}

#[derive(Debug, Args)]
struct SimulateArgs {
    /// The scenario file (TOML; see host-sim/scenarios/ and the `scenario` module docs).
    scenario: PathBuf,
    /// Where to write the CSV trace; `<out>.meta.toml` is written next to it.
    #[arg(long, short)]
    out: PathBuf,
    /// Run this long instead of the scenario's `duration_s`: seconds, "2s" or "500ms".
    #[arg(long, value_parser = parse_duration_s)]
    duration: Option<f64>,
    /// Also log every tick to this MCAP file (the flight recorder's channels, with the
    /// simulator's true state): `footfall-sim plot` and `render` read it, as do Foxglove and
    /// PlotJuggler.
    #[arg(long, value_name = "FILE.mcap")]
    log: Option<PathBuf>,
}

#[derive(Debug, Args)]
struct PlotArgs {
    /// The log (.mcap).
    log: PathBuf,
    /// One panel: channels separated by commas, each a topic and a path into its message
    /// (`/tick.phase_rad`, `/section.x.0`; without a topic, `/tick`'s: `omega_hat_rad_s`,
    /// `torque_nm.knee_l`, `estimate.hip_r.0,truth.joints.hip_r.0`). A path to an array draws
    /// each element. Repeat for more panels.
    #[arg(long, short, required = true, value_name = "CHANNEL[,CHANNEL…]")]
    channels: Vec<String>,
    /// The image to write: .svg or .png.
    #[arg(long, short)]
    out: PathBuf,
    /// First time to draw, s of the log's clock: "2", "2s" or "2000ms" [default: the start].
    #[arg(long, value_parser = parse_duration_s)]
    from: Option<f64>,
    /// Last time to draw [default: the end].
    #[arg(long, value_parser = parse_duration_s)]
    to: Option<f64>,
    /// Image width, px; each panel is 220 px high.
    #[arg(long, default_value_t = 1000)]
    width: u32,
    /// A title above the panels [default: the log's file name and robot].
    #[arg(long)]
    title: Option<String>,
}

#[derive(Debug, Args)]
struct RenderArgs {
    /// The CSV trace written by `simulate`, or a flight-recorder log (.mcap) of the simulator
    /// or a robot.
    trace: PathBuf,
    /// The image to write: .svg or .png.
    #[arg(long, short)]
    out: PathBuf,
    /// The robot: "three-link", "five-link" or a robot file [default: from <trace>.meta.toml,
    /// else the built-in robot with the trace's joints].
    #[arg(long)]
    robot: Option<String>,
    /// Time between figures: seconds, "0.1s" or "100ms".
    #[arg(long, default_value = "0.1s", value_parser = parse_duration_s)]
    every: f64,
    /// First time to draw: seconds, "2s" or "2000ms" [default: the trace's start].
    #[arg(long, value_parser = parse_duration_s)]
    from: Option<f64>,
    /// Last time to draw [default: the trace's end].
    #[arg(long, value_parser = parse_duration_s)]
    to: Option<f64>,
    /// Ground slope, degrees, positive = downhill [default: from <trace>.meta.toml, else 0].
    #[arg(long, allow_negative_numbers = true)]
    slope_deg: Option<f64>,
    /// Image width, px; the height keeps the world's aspect ratio.
    #[arg(long, default_value_t = 1200)]
    width: u32,
    /// A title above the figures [default: robot, slope and time window].
    #[arg(long)]
    title: Option<String>,
    /// Draw no title.
    #[arg(long, conflicts_with = "title")]
    no_title: bool,
    /// Shift each figure this many metres further along x than the one before: a film strip of a
    /// stand-mode trace, whose hip does not move.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    spread_m: f64,
}

/// Parses "0.1", "0.1s" or "100ms" into seconds.
fn parse_duration_s(text: &str) -> Result<f64, String> {
    let text = text.trim();
    let (number, scale) = if let Some(ms) = text.strip_suffix("ms") {
        (ms, 1e-3)
    } else if let Some(s) = text.strip_suffix('s') {
        (s, 1.0)
    } else {
        (text, 1.0)
    };
    match number.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v * scale),
        _ => Err(format!(
            "`{text}` is not a duration: give seconds (0.1, 0.1s) or milliseconds (100ms)"
        )),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Simulate(args) => simulate(args),
        Command::Render(args) => render_command(args),
        Command::Plot(args) => plot_command(args),
        Command::Learn(args) => footfall_sim::experiments::learn::run(args),
        Command::Merge(args) => footfall_sim::experiments::learn::merge(args),
        Command::Timing(args) => footfall_sim::experiments::timing::run(args),
        Command::Stability(args) => footfall_sim::experiments::stability::run(args),
        Command::Robustness(args) => footfall_sim::experiments::robustness::main(args),
        Command::Estimation(args) => footfall_sim::experiments::estimation::main(args),
        #[cfg(all(feature = "socketcan", target_os = "linux"))]
        Command::CanNode(args) => can_node(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            // `{:#}` joins the context chain on one line.
            eprintln!("footfall-sim: error: {err:#}");
            ExitCode::FAILURE
        }
    }
}

/// `can-node`: serves until a signal, then says what it did.
#[cfg(all(feature = "socketcan", target_os = "linux"))]
fn can_node(args: &footfall_sim::can_node::cli::CanNodeArgs) -> Result<()> {
    use footfall_sim::can_node::cli;
    let stop = cli::stop_on_signals()?;
    let on = match &args.bus {
        Some(path) => format!("the drives of {}", path.display()),
        None => args.iface.clone(),
    };
    eprintln!(
        "footfall-sim: {} on {on} ({}), Ctrl-C to stop",
        args.robot,
        if args.realtime {
            "real time"
        } else {
            "lockstep"
        }
    );
    let node = cli::prepare(args)?;
    eprintln!("footfall-sim: playing {}", node.describe());
    let report = node.serve(&stop)?;
    let s = report.stats;
    eprintln!(
        "footfall-sim: {} COMMANDs, {} periods ({:.3} s), {} frames sent, {} malformed received, {} resets, {} overruns",
        s.commands,
        s.periods,
        s.periods as f64 * 1e-3,
        s.frames_sent,
        s.malformed,
        s.resets,
        report.overruns
    );
    Ok(())
}

/// `simulate`: runs the scenario and writes the trace and its metadata.
fn simulate(args: &SimulateArgs) -> Result<()> {
    let mut scenario = Scenario::from_path(&args.scenario)?;
    if let Some(duration_s) = args.duration {
        scenario.duration_s = duration_s;
        scenario
            .validate()
            .context("--duration overrides `duration_s`")?;
    }
    let model = scenario.robot_model()?;
    let file = std::fs::File::create(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut writer = TraceWriter::new(std::io::BufWriter::new(file), model.topology())
        .with_context(|| format!("writing {}", args.out.display()))?;
    let recorder = args
        .log
        .as_ref()
        .map(|path| {
            footfall_log::Recorder::start_with(
                path,
                footfall_log::Limits::default(),
                footfall_log::Backpressure::Wait,
            )
            .with_context(|| format!("--log {}", path.display()))
        })
        .transpose()?;
    let summary = scenario
        .run_logged(|row| writer.write_row(row), recorder.as_ref())
        .with_context(|| format!("running {}", args.scenario.display()))?;
    if let (Some(recorder), Some(path)) = (recorder, &args.log) {
        let log = recorder
            .finish()
            .with_context(|| format!("--log {}", path.display()))?;
        eprintln!(
            "footfall-sim: {} ticks logged to {}",
            log.messages[0],
            path.display()
        );
    }
    writer
        .finish()
        .with_context(|| format!("writing {}", args.out.display()))?;
    let meta = TraceMeta {
        format: META_FORMAT,
        robot: scenario.robot_reference(),
        mode: match scenario.mode {
            ModeSpec::Ground { .. } => "ground".into(),
            ModeSpec::Stand { .. } => "stand".into(),
        },
        slope_deg: scenario.slope_deg(),
        scenario: Some(args.scenario.display().to_string()),
    };
    let meta_path = meta.write_next_to(&args.out)?;
    let fell = summary
        .fell_at_s
        .map(|t| format!("; the robot fell at t = {t:.3} s"))
        .unwrap_or_default();
    eprintln!(
        "footfall-sim: {} ticks of {} written to {} (metadata {}){fell}",
        summary.ticks,
        model.name,
        args.out.display(),
        meta_path.display()
    );
    Ok(())
}

/// `plot`: draws channels of a log over time.
fn plot_command(args: &PlotArgs) -> Result<()> {
    let panels: Vec<Vec<String>> = args
        .channels
        .iter()
        .map(|p| p.split(',').map(str::to_string).collect())
        .collect();
    let context = || format!("plotting {}", args.log.display());
    let (series, ends_early) =
        log_plot::extract(&args.log, &panels, args.from, args.to).with_context(context)?;
    if let Some(why) = &ends_early {
        eprintln!(
            "footfall-sim: warning: {} ends early ({why}); drawing what is complete",
            args.log.display()
        );
    }
    let title = args.title.clone().unwrap_or_else(|| {
        args.log
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
    });
    log_plot::draw(&series, &args.out, args.width, Some(&title)).with_context(context)?;
    let points: usize = series.iter().flatten().map(|s| s.points().count()).sum();
    eprintln!(
        "footfall-sim: {} series, {points} points drawn to {}",
        series.iter().map(Vec::len).sum::<usize>(),
        args.out.display()
    );
    Ok(())
}

// A trace and its metadata from a CSV trace, or from a flight-recorder log (`.mcap`).
fn read_trace(path: &std::path::Path) -> Result<(Trace, Option<TraceMeta>)> {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
    {
        let log = footfall_log::Log::read(path)
            .with_context(|| format!("reading log {}", path.display()))?;
        if let Some(why) = &log.ends_early {
            eprintln!(
                "footfall-sim: warning: {} ends early ({why}); drawing what is complete",
                path.display()
            );
        }
        let trace = log_plot::trace(&log).with_context(|| format!("{}", path.display()))?;
        let meta = log.run.map(|run| TraceMeta {
            format: META_FORMAT,
            robot: run.robot,
            mode: "ground".into(),
            slope_deg: run.slope_deg,
            scenario: None,
        });
        return Ok((trace, meta));
    }
    let trace =
        Trace::read_path(path).with_context(|| format!("reading trace {}", path.display()))?;
    Ok((trace, TraceMeta::read_next_to(path)?))
}

/// `render`: draws a trace as stick figures.
fn render_command(args: &RenderArgs) -> Result<()> {
    let (trace, meta) = read_trace(&args.trace)?;
    let model = match (&args.robot, &meta) {
        (Some(robot), _) => load_robot(robot)?,
        (None, Some(meta)) => load_robot(&meta.robot).with_context(|| {
            format!(
                "the robot of {}",
                TraceMeta::path_for(&args.trace).display()
            )
        })?,
        (None, None) => match trace.topology {
            Topology::HipsOnly => RobotModel::three_link(),
            Topology::HipsAndKnees => RobotModel::five_link(),
        },
    };
    let slope_deg = args
        .slope_deg
        .or(meta.as_ref().map(|m| m.slope_deg))
        .unwrap_or(0.0);
    let ground = meta.as_ref().is_none_or(|m| m.mode != "stand");
    let first_s = trace.rows.first().map_or(0.0, |r| r.t_s);
    let last_s = trace.rows.last().map_or(0.0, |r| r.t_s);
    let title = if args.no_title {
        None
    } else {
        Some(args.title.clone().unwrap_or_else(|| {
            let place = if ground {
                format!("slope {slope_deg:.1}°")
            } else {
                "hanging on the boom".to_string()
            };
            format!(
                "{}, {place}, t = {:.2}–{:.2} s, every {:.2} s",
                model.name,
                args.from.unwrap_or(first_s),
                args.to.unwrap_or(last_s),
                args.every
            )
        }))
    };
    let options = RenderOptions {
        every_s: args.every,
        from_s: args.from,
        to_s: args.to,
        slope_deg,
        ground,
        width_px: args.width,
        title,
    };
    let context = || format!("rendering {}", args.out.display());
    let mut figures = render::figures(&trace, &model, &options).with_context(context)?;
    render::spread(&mut figures, args.spread_m).with_context(context)?;
    let summary =
        render::render_figures(&figures, &model, &options, &args.out).with_context(context)?;
    eprintln!(
        "footfall-sim: {} figures drawn to {} ({}×{} px)",
        summary.figures,
        args.out.display(),
        summary.size_px.0,
        summary.size_px.1
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_parse_in_seconds_and_milliseconds() {
        assert_eq!(parse_duration_s("0.25"), Ok(0.25));
        assert_eq!(parse_duration_s("0.25s"), Ok(0.25));
        assert!((parse_duration_s("100ms").unwrap() - 0.1).abs() < 1e-15);
        assert!(parse_duration_s("fast").is_err());
        assert!(parse_duration_s("-1s").is_err());
    }

    #[test]
    fn the_command_line_is_consistent() {
        use clap::CommandFactory;
        Cli::command().debug_assert();
    }
}
