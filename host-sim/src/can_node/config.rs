//! What a node is configured with ([`NodeConfig`], [`Pacing`], [`TrialReset`]), what it counts
//! ([`NodeStats`]) and how it fails ([`NodeError`]).

use std::fmt;

use footfall_hal::protocol::schedule::HEARTBEAT_PERIOD_US;

use crate::world::{State, WorldError};

/// When the simulation advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// One control period per COMMAND received: deterministic, faster than real time.
    Lockstep,
    /// One control period per call of [`CanNode::advance`], which the caller makes on a 1 ms
    /// clock; COMMANDs set the torques held until the next one.
    Realtime,
}

/// How the nodes behave; `Default` is `docs/protocol.md`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NodeConfig {
    /// When the simulation advances.
    pub pacing: Pacing,
    /// Each node's heartbeat period, µs of simulated time (the protocol's 100 ms).
    pub heartbeat_period_us: u32,
    /// The boom board answers every `boom_divider`-th COMMAND (the protocol's 2: 500 Hz).
    pub boom_divider: u32,
    /// Control periods without a COMMAND after which a drive removes torque by itself (the
    /// protocol's 10: longer than the controller's 5 ms stale timeout).
    pub watchdog_periods: u32,
    /// Most frames one [`CanNode::poll`] drains (64, as the controller's client: a cycle
    /// brings one COMMAND; the rest of a flood waits for the next poll).
    pub max_frames_per_poll: usize,
}

impl Default for NodeConfig {
    fn default() -> Self {
        NodeConfig {
            pacing: Pacing::Lockstep,
            heartbeat_period_us: HEARTBEAT_PERIOD_US,
            boom_divider: 2,
            watchdog_periods: 10,
            max_frames_per_poll: 64,
        }
    }
}

/// What the nodes have seen and done.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NodeStats {
    /// COMMAND frames handled.
    pub commands: u64,
    /// Frames handed to the driver.
    pub frames_sent: u64,
    /// Frames the driver refused because its queue was full (dropped, as a real node would).
    pub transmit_busy: u64,
    /// Received frames that did not decode and were ignored.
    pub malformed: u64,
    /// Errors the driver returned on receive.
    pub receive_errors: u64,
    /// Readings that could not be encoded (an angle beyond ±π): not sent, so the controller
    /// sees the reading go stale, as the protocol asks of a node without a valid reading.
    pub unencodable: u64,
    /// Control periods the nodes went through (held ones included).
    pub periods: u64,
    /// Times the robot was put back on its initial step ([`TrialReset`]).
    pub resets: u64,
}

/// How the node restarts trials: what the operator of the real robot does between trials.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialReset {
    /// The initial step the robot is put back on (the trial's start state).
    pub initial: State,
    /// Consecutive control periods of torque off after which the robot is put back and held.
    /// 100 (0.1 s): far longer than the torque-off of a single lost command, far shorter than the
    /// runner's rest between trials (0.5 s by default).
    pub after_torque_off_periods: u32,
}

/// An error of the nodes.
#[derive(Debug)]
pub enum NodeError<E> {
    /// The CAN driver failed.
    Can(E),
    /// The simulation failed (a non-finite state).
    Sim(WorldError),
    /// A reading lies outside what a feedback frame can carry.
    Unencodable,
}

impl<E: fmt::Debug> fmt::Display for NodeError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NodeError::Can(e) => write!(f, "CAN driver error: {e:?}"),
            NodeError::Sim(e) => write!(f, "simulation failed: {e}"),
            NodeError::Unencodable => {
                f.write_str("a reading lies outside the range of its feedback frame")
            }
        }
    }
}

impl<E: fmt::Debug> std::error::Error for NodeError<E> {}
