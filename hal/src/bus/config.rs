//! How the client runs: [`BusConfig`].

use super::*;

/// How the client runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusConfig {
    /// Which robot is on the bus: its joints' drives, where the foot switches are.
    pub robot: RobotBus,
    /// The controller's heartbeat period, µs (the protocol's 100 ms).
    pub heartbeat_period_us: u32,
    /// Most frames one [`BusRobot::poll`] drains, so that a flood cannot stall the control
    /// loop. 64: a cycle brings 4–8 frames; the rest of a burst waits for the next poll.
    pub max_frames_per_poll: usize,
}

impl BusConfig {
    /// The defaults for Footfall's own robot with `topology` ([`RobotBus::builtin`]).
    pub const fn new(topology: Topology) -> Self {
        BusConfig::with_robot(RobotBus::builtin(topology))
    }

    /// The defaults for `robot` (a description [`RobotBus::validate`] accepted).
    pub const fn with_robot(robot: RobotBus) -> Self {
        BusConfig {
            robot,
            heartbeat_period_us: HEARTBEAT_PERIOD_US,
            max_frames_per_poll: 64,
        }
    }
}

impl BusConfig {
    /// The robot's joints.
    pub const fn topology(&self) -> Topology {
        self.robot.topology
    }
}

impl Default for BusConfig {
    /// The 5-link robot, the paper's main one.
    fn default() -> Self {
        BusConfig::new(Topology::HipsAndKnees)
    }
}
