//! `footfall-sim can-node`: the simulated robot's drives and boom board on a SocketCAN interface.
//!
//! ```text
//! footfall-sim can-node --iface vcan0 --robot five-link [--lockstep | --realtime] [--slope DEG]
//!                       [--reset-after-ms 100 | --no-reset] [--duration-s S]
//! footfall-sim can-node --bus robot-bus.toml …
//! ```
//!
//! Opens the interface with the nodes' filters (`Role::Node`: e-stops, COMMANDs, the
//! controller's heartbeat), builds the robot on its initial step and [`serve`]s until SIGINT or
//! SIGTERM (or `--duration-s` of node time), then prints what it did. With `--bus`, it plays
//! every node of the file (ODrive axes, MIT actuators, Footfall drives, the boom board) on its
//! interfaces, one or two (`super::drives`).

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;

use footfall_hal::drives::file::RobotBusDescription;
use footfall_hal::drives::routed::Routed;
use footfall_hal::protocol::ids::{Filter, Role};
use footfall_hal::socketcan::{SocketBus, SocketError};

use super::{CanNode, NodeConfig, Pacing, TrialReset, serve};
use crate::experiments::walk::{InitialStep, drive_sim};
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
pub fn node_for<C: footfall_hal::embedded_can::nb::Can>(
    args: &CanNodeArgs,
    can: C,
) -> Result<CanNode<C>> {
    let model = load_robot(&args.robot)?;
    if !(args.slope.is_finite() && args.slope.abs() <= 20.0) {
        bail!("--slope {}: must be degrees in [-20, 20]", args.slope);
    }
    let slope_rad = args.slope.to_radians();
    let initial = InitialStep::default().state(&model, slope_rad);
    // Footfall's drives: their encoders and velocity estimate (docs/choices.md, "Sensing").
    let sim = drive_sim(model, slope_rad, initial).context("building the simulated robot")?;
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
}

/// Opens the socket and builds the node of `args`, without serving yet.
pub fn prepare(args: &CanNodeArgs) -> Result<Prepared> {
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
    let node = node_for(args, can)?;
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
    })
}

impl Prepared {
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
