//! `footfall-sim can-node`: the simulated robot's drives and boom board on a SocketCAN interface.
//!
//! ```text
//! footfall-sim can-node --iface vcan0 --robot five-link [--lockstep | --realtime] [--slope DEG]
//!                       [--reset-after-ms 100 | --no-reset] [--duration-s S]
//!                       [--sensing bus|noisy | --variation FILE] [--encoder-bits N] …
//! footfall-sim can-node --bus robot-bus.toml …
//! ```
//!
//! Opens the interface with the nodes' filters (`Role::Node`: e-stops, COMMANDs, the
//! controller's heartbeat), builds the robot on its initial step and [`serve`]s until SIGINT or
//! SIGTERM (or `--duration-s` of node time), then prints what it did. With `--bus`, it plays
//! every node of the file (ODrive axes, MIT actuators, Footfall drives, the boom board) on its
//! interfaces, one or two (`super::drives`). Either way the robot is the variation of the
//! model and of Footfall's drives that the sensing and plant options describe
//! ([`super::variation`]).

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;

use footfall_hal::drives::file::RobotBusDescription;
use footfall_hal::drives::routed::Routed;
use footfall_hal::protocol::ids::{Filter, Role};
use footfall_hal::socketcan::{SocketBus, SocketError};

use super::variation::{VariationArgs, check_slope, describe, varied_drive_sim};
use super::{CanNode, NodeConfig, Pacing, TrialReset, serve};
use crate::envelope::Variation;
use crate::model::load_robot;

/// `footfall-sim can-node`'s arguments.
#[derive(Debug, Clone, Args)]
pub struct CanNodeArgs {
    /// The SocketCAN interface (vcan0 for tests; `ip link add dev vcan0 type vcan && ip link set
    /// up vcan0` as root creates one).
    #[arg(long, default_value = "vcan0", conflicts_with = "bus")]
    pub iface: String,
    /// The robot: "five-link", "three-link" or a robot file (TOML); with --bus, of the file's
    /// joints.
    #[arg(long, default_value = "five-link")]
    pub robot: String,
    /// A robot's bus description (`robot-bus.toml`, docs/robot-bus/): play its drives, ODrive,
    /// MIT or Footfall's, on its interfaces, instead of Footfall's drives on --iface.
    #[arg(long, value_name = "FILE")]
    pub bus: Option<std::path::PathBuf>,
    /// One control period per COMMAND received (deterministic, as fast as the controller): the
    /// default.
    #[arg(long, conflicts_with = "realtime")]
    pub lockstep: bool,
    /// One control period per millisecond of wall time, on absolute deadlines.
    #[arg(long)]
    pub realtime: bool,
    /// Ground slope, degrees, positive downhill.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub slope: f64,
    /// Put the robot back on its initial step after this much torque-off, ms (docs/protocol.md,
    /// "Trials").
    #[arg(long, default_value_t = 100)]
    pub reset_after_ms: u32,
    /// Never put the robot back: it lies where it fell.
    #[arg(long, conflicts_with = "reset_after_ms")]
    pub no_reset: bool,
    /// Stop after this much node time, s [default: run until SIGINT or SIGTERM].
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// The robot's sensing and plant: a preset or a file, and each field on its own.
    #[command(flatten)]
    pub variation: VariationArgs,
}

/// Opens `iface` for the nodes, with an error that says what to do when it is missing.
pub fn open(iface: &str) -> Result<SocketBus> {
    open_with_filters(iface, Role::Node.filters())
}

fn open_with_filters(iface: &str, filters: &[Filter]) -> Result<SocketBus> {
    SocketBus::open_with_filters(iface, filters).map_err(|e| match &e {
        SocketError::Io(io) if io.kind() == std::io::ErrorKind::NotFound || io.raw_os_error() == Some(19) => {
            anyhow::anyhow!(
                "no CAN interface `{iface}` ({io}): create it (as root: `ip link add dev {iface} type vcan && ip link set up {iface}`) or, for the real robot, bring up can0"
            )
        }
        SocketError::Io(io) if io.raw_os_error() == Some(97) => anyhow::anyhow!(
            "this kernel has no SocketCAN ({io}); the vcan tests run in a VM: bash .ci/vm/hil.sh"
        ),
        _ => anyhow::Error::new(e).context(format!("cannot open CAN interface `{iface}`")),
    })
}

/// Builds the node for `args` on `can`.
pub fn node_for<C: footfall_hal::bus::StampedReceive>(
    args: &CanNodeArgs,
    can: C,
) -> Result<CanNode<C>> {
    node_playing(args, &args.variation.variation()?, can)
}

// The node for `args` playing `variation` (`args.variation`'s).
fn node_playing<C: footfall_hal::bus::StampedReceive>(
    args: &CanNodeArgs,
    variation: &Variation,
    can: C,
) -> Result<CanNode<C>> {
    let model = load_robot(&args.robot)?;
    // Footfall's drives (docs/choices.md, "Sensing"), or as the options vary them; the same
    // robot behind a --bus file's drives.
    let (sim, initial) = varied_drive_sim(model, args.slope, variation, args.variation.noise_seed)?;
    let config = NodeConfig {
        pacing: if args.realtime {
            Pacing::Realtime
        } else {
            Pacing::Lockstep
        },
        ..NodeConfig::default()
    };
    let mut node = CanNode::new(can, sim, config);
    if let Some(path) = &args.bus {
        let bus = RobotBusDescription::read(path)
            .map_err(|e| anyhow::anyhow!("--bus {}: {e}", path.display()))?;
        if bus.robot.topology != footfall_hal::robot::JointEncoders::topology(node.sim()) {
            bail!(
                "--bus {}: the file describes another robot than --robot {}",
                path.display(),
                args.robot
            );
        }
        node = node
            .with_robot_bus(bus.robot)
            .map_err(|e| anyhow::anyhow!("--bus {}: {e}", path.display()))?;
    }
    if args.no_reset {
        return Ok(node);
    }
    node.with_trial_reset(TrialReset {
        initial,
        after_torque_off_periods: args.reset_after_ms.max(1),
    })
    .context("putting the robot on its initial step")
}

/// Runs the node on `args.iface` until `stop` is set or `--duration-s` has passed.
pub fn run(args: &CanNodeArgs, stop: &AtomicBool) -> Result<super::ServeReport> {
    prepare(args)?.serve(stop)
}

/// A node with its socket open: every frame sent on the bus from now on reaches it, before
/// [`Prepared::serve`] starts answering (a test starts the controller only then).
pub struct Prepared {
    node: CanNode<Routed<SocketBus>>,
    max_periods: Option<u64>,
    iface: String,
    variation: Variation,
}

/// Opens the socket and builds the node of `args`, without serving yet.
pub fn prepare(args: &CanNodeArgs) -> Result<Prepared> {
    // The options' mistakes before the interface's.
    let variation = args.variation.variation()?;
    check_slope(args.slope, &variation)?;
    let bus = match &args.bus {
        Some(path) => RobotBusDescription::read(path)
            .map_err(|e| anyhow::anyhow!("--bus {}: {e}", path.display()))?,
        None => {
            let model = load_robot(&args.robot)?;
            RobotBusDescription::builtin(model.topology(), &args.iface)
        }
    };
    let mut sockets = Vec::with_capacity(bus.buses.len());
    for (i, b) in bus.buses.iter().enumerate() {
        sockets.push(open_with_filters(
            &b.interface,
            &bus.robot.filters(Role::Node, i as u8),
        )?);
    }
    let can = Routed::new(sockets, bus.robot, Role::Node).ok_or_else(|| {
        anyhow::anyhow!("the description's bus count and its [[bus]] tables differ")
    })?;
    let node = node_playing(args, &variation, can)?;
    let max_periods = match args.duration_s {
        Some(s) if s.is_finite() && s > 0.0 => {
            Some((s * 1.0e6 / node.control_period_us() as f64).round() as u64)
        }
        Some(s) => bail!("--duration-s {s}: must be > 0"),
        None => None,
    };
    Ok(Prepared {
        node,
        max_periods,
        iface: bus
            .buses
            .iter()
            .map(|b| b.interface.as_str())
            .collect::<Vec<_>>()
            .join(" and "),
        variation,
    })
}

impl Prepared {
    /// What the node plays, in one line with units ([`describe`]).
    pub fn describe(&self) -> String {
        describe(&self.variation, self.node.sim())
    }

    /// Serves until `stop` is set or the periods asked for have passed.
    pub fn serve(mut self, stop: &AtomicBool) -> Result<super::ServeReport> {
        serve(
            &mut self.node,
            stop,
            self.max_periods,
            Duration::from_micros(20),
        )
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("serving on {}", self.iface))
    }
}

/// The stop flag, set by SIGINT and SIGTERM.
pub fn stop_on_signals() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("installing the signal handler")?;
    }
    Ok(stop)
}

#[cfg(test)]
mod tests {
    use super::*;

    use clap::Parser;

    use crate::can_node::MemoryBus;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: CanNodeArgs,
    }

    #[test]
    fn the_drives_of_a_bus_file_read_the_robot_the_options_vary() {
        let bus = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/robot-bus/odrive.toml");
        let cli = Cli::try_parse_from([
            "can-node",
            "--bus",
            bus,
            "--extra-delay-periods",
            "2",
            "--encoder-bits",
            "12",
            "--mass-scale",
            "1.5",
        ])
        .unwrap();
        let memory = MemoryBus::new();
        let node = node_for(&cli.args, memory.port()).unwrap();
        assert!(node.drives().is_some(), "the file's drives are played");
        let sim = node.sim();
        assert_eq!(sim.sensors().delay_periods, 2);
        assert_eq!(sim.sensors().encoder_counts_per_rev, Some(4096));
        let nominal = crate::model::RobotModel::five_link();
        let ratio = sim.world().model().total_mass_kg() / nominal.total_mass_kg();
        assert!((ratio - 1.5).abs() < 1e-12, "mass ×{ratio}");
        // A mistake is refused before any interface is opened.
        let cli = Cli::try_parse_from(["can-node", "--bus", bus, "--mass-scale", "3"]).unwrap();
        let e = prepare(&cli.args).err().unwrap();
        assert!(format!("{e:#}").contains("--mass-scale 3"), "{e:#}");
    }
}
