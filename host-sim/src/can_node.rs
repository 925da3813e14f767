//! The simulator on a CAN bus: the four drives and the boom board of `docs/protocol.md`.
//!
//! [`CanNode`] puts a [`SimRobot`] behind the protocol's robot-side nodes, over any
//! [`embedded_can::nb::Can`] (SocketCAN on `vcan0`, or the in-memory [`MemoryBus`] in tests),
//! so that the firmware controller runs against it through `footfall_hal::bus::BusRobot` with
//! no change to its code.
//!
//! ```text
//!  on each COMMAND (the cycle's sync):
//!    every drive j:  sample the encoder and foot switch  ── DRIVE_FEEDBACK 0x020+j ──►
//!    boom board:     on every 2nd COMMAND, sample hip x, z ── BOOM_FEEDBACK 0x028 ──►
//!    every drive j:  apply the new torque (torque-off slots and a latched e-stop: no torque)
//!  each control period (lockstep: right after each COMMAND; real time: on a 1 ms clock):
//!    the simulation advances one period with the torques held;
//!    the drive watchdog counts periods without a COMMAND (10 → torque off, CommandTimeout);
//!    every node sends its HEARTBEAT 0x700+node every 100 ms of simulated time
//!  on EMERGENCY_STOP from anyone: torque off, latched until the node is rebuilt (power cycle)
//!  with a trial reset (`CanNode::with_trial_reset`): after N periods of torque off, the robot
//!    is put back on its initial step and held there (not simulated) until the next torque COMMAND
//! ```
//!
//! Sample, then apply: the reading answering COMMAND k is the state at the instant COMMAND k
//! arrived, before torque k acts, so the controller's tick k+1 sees the state one period old,
//! exactly as on the real robot. In lockstep the simulator advances one period per COMMAND, so
//! a run is deterministic and as fast as the physics allows.
//!
//! Trials restart without a protocol message: a controller that ends a trial sends torque-off, and
//! after [`TrialReset::after_torque_off_periods`] of it the node does what the operator of the real
//! boom robot does — puts the robot back in the initial posture and holds it still — until the
//! controller starts the next trial with a torque COMMAND (docs/protocol.md, "Trials").
//!
//! [`serve`] runs a node until a stop flag is set: in lockstep it answers COMMANDs as they come, in
//! real time it advances on a 1 ms absolute-deadline clock. `footfall-sim can-node` ([`cli`],
//! feature `socketcan`) is that loop on a SocketCAN interface.

pub use footfall_hal::bus::MemoryFrame;
#[cfg(all(feature = "socketcan", target_os = "linux"))]
pub mod cli;
mod config;
pub mod drives;
mod memory_bus;
mod node;
mod plant;
mod serve;
pub mod variation;

pub use config::{NodeConfig, NodeError, NodeStats, Pacing, TrialReset};
pub use memory_bus::{MemoryBus, MemoryBusError, MemoryPort, RX_QUEUE_FRAMES, TX_MAILBOXES};
pub use node::CanNode;
pub use plant::{BusPlant, quantised_readings};
pub use serve::{ServeReport, serve};

#[cfg(test)]
mod tests;
