//! [`BusPlant`]: the controller's bus client, the in-memory bus and the simulator's nodes as one
//! plant that a trial steps: the robot read through the bus, as on the robot.

pub use footfall_hal::bus::MemoryFrame;
use footfall_hal::bus::{BusConfig, BusRobot, switch_drive};
use footfall_hal::embedded_can::nb::Can;
use footfall_hal::protocol::{BoomFeedbackRepr, DriveFeedbackRepr, Message};
use footfall_hal::robot::{Boom, FootContacts, JointEncoders};
use footfall_hal::tx::Queued;
use footfall_hal::types::{Instant, Leg};

use crate::robot::SimRobot;
use crate::world::State;

use footfall_hal::drives::description::{DescriptionError, RobotBus};

use super::*;

/// The simulated robot as the controller sees it through the bus, in one thread: the
/// simulator's nodes ([`CanNode`], lockstep) and the controller's client ([`BusRobot`]) on a
/// [`MemoryBus`]. Each COMMAND is answered by the drives' readings sampled before it acts, so
/// the controller reads every joint one period old, quantised by the codec (0.1 mrad, 0.01
/// rad/s), and the hip (10 µm, 0.1 mm) from the boom board every second period (500 Hz): the
/// sensing `footfall-controller` gets from `can-node`, without threads or sockets.
pub struct BusPlant {
    robot_bus: RobotBus,
    bus: MemoryBus,
    node: CanNode<MemoryPort>,
    // The controller's port behind a transmit queue, as on the board and the runner.
    robot: BusRobot<Queued<MemoryPort>>,
    pub(super) period_us: u64,
    now_us: u64,
    // A timed bus at this bit rate ([`BusPlant::timed`]), or none.
    bits_per_s: Option<u32>,
}

impl BusPlant {
    /// `sim` behind the bus, with the protocol's node and client settings.
    pub fn new(sim: SimRobot) -> BusPlant {
        let robot = RobotBus::builtin(sim.topology());
        BusPlant::build(sim, None, robot)
    }

    /// `sim` behind the drives of `robot` (a bus description: ODrive axes, MIT actuators,
    /// Footfall drives), the nodes and the client both set up from it.
    pub fn with_robot_bus(sim: SimRobot, robot: RobotBus) -> Result<BusPlant, DescriptionError> {
        robot.validate()?;
        if robot.topology != sim.topology() {
            return Err(DescriptionError::Buses { count: 0 });
        }
        Ok(BusPlant::build(sim, None, robot))
    }

    /// `sim` behind a timed bus at `bits_per_s` ([`MemoryBus::timed`]; the protocol's
    /// 1,000,000): frames take their bit time and go out by arbitration, and arrive stamped
    /// with the wire's time. For fault tests ([`BusPlant::bus`]: a babbler, a bus-off); the
    /// readings are those of [`BusPlant::new`] while the bus keeps up.
    pub fn timed(sim: SimRobot, bits_per_s: u32) -> BusPlant {
        let robot = RobotBus::builtin(sim.topology());
        BusPlant::build(sim, Some(bits_per_s), robot)
    }

    /// [`BusPlant::timed`] behind the drives of `robot` ([`BusPlant::with_robot_bus`]): one
    /// wire carries every bus of the description.
    pub fn timed_with_robot_bus(
        sim: SimRobot,
        robot: RobotBus,
        bits_per_s: u32,
    ) -> Result<BusPlant, DescriptionError> {
        robot.validate()?;
        if robot.topology != sim.topology() {
            return Err(DescriptionError::Buses { count: 0 });
        }
        Ok(BusPlant::build(sim, Some(bits_per_s), robot))
    }

    fn build(sim: SimRobot, bits_per_s: Option<u32>, robot_bus: RobotBus) -> BusPlant {
        let bus = match bits_per_s {
            None => MemoryBus::new(),
            Some(rate) => MemoryBus::timed(rate, 0),
        };
        let topology = sim.topology();
        // The drives and the boom board, each a node with its own mailboxes.
        let nodes = topology.joints().len() + 1;
        let node = CanNode::new(
            bus.port_with_mailboxes(TX_MAILBOXES * nodes),
            sim,
            NodeConfig::default(),
        );
        // A description `with_robot_bus` checked against this robot.
        let node = match node.with_robot_bus(robot_bus) {
            Ok(node) => node,
            Err(_) => unreachable!("the description was validated for this robot"),
        };
        let period_us = node.control_period_us().max(1);
        let robot = BusRobot::new(Queued::new(bus.port()), BusConfig::with_robot(robot_bus));
        debug_assert_eq!(robot.config().topology(), topology);
        BusPlant {
            robot_bus,
            bus,
            node,
            robot,
            period_us,
            // The controller's clock starts at one period, as the runner's: a stamp of 0 is
            // "never received", and the first answers arrived a period before the first tick.
            now_us: period_us,
            bits_per_s,
        }
    }

    /// The bus (a timed one's babbler and bus-off, the wire's log).
    pub fn bus(&self) -> &MemoryBus {
        &self.bus
    }

    /// The simulator's nodes.
    pub fn node(&self) -> &CanNode<MemoryPort> {
        &self.node
    }

    /// Takes the controller's port bus-off for `us` µs ([`MemoryBus::set_bus_off`]).
    pub fn controller_bus_off(&self, us: u64) {
        self.bus.set_bus_off(self.robot.can().inner(), us);
    }

    /// Puts the robot in `state` behind a fresh bus, nodes and client (as a robot powered up
    /// for the trial: no frame, heartbeat phase or boom phase of the last trial carries over,
    /// so a trial is the same whatever ran before it), and gives the controller its readings of
    /// it as the drives' and the boom's first answers, arrived a period ago.
    pub fn reset(&mut self, state: State) -> Result<(), NodeError<MemoryBusError>> {
        let mut sim = self.node.sim().clone();
        sim.set_state(state).map_err(NodeError::Sim)?;
        let now_us = self.now_us;
        *self = BusPlant::build(sim, self.bits_per_s, self.robot_bus);
        self.now_us = now_us;
        // A timed bus: the first answers go out over the period before the trial.
        self.bus
            .set_clock_us(self.now_us.saturating_sub(self.period_us));
        if self.node.drives().is_some() {
            self.node.announce()?;
        } else {
            let Some((drives, boom)) = quantised_readings(self.node.sim_mut()) else {
                return Err(NodeError::Unencodable);
            };
            for &joint in self.node.sim().topology().joints() {
                let feedback = drives[joint.index()];
                self.send_as_node(Message::DriveFeedback { joint, feedback })?;
            }
            self.send_as_node(Message::BoomFeedback(boom))?;
        }
        // The answers to the last COMMAND of the rest before the trial, as the runner reads
        // them: arrived a period before the trial's first tick.
        let now = self.now();
        if self.bits_per_s.is_some() {
            let sent_us = self.now_us.saturating_sub(self.period_us);
            let elapsed_us = self.bus_clock_us().saturating_sub(sent_us);
            self.bus.run_for(self.period_us.saturating_sub(elapsed_us));
            let _ = self.robot.poll(now);
        } else {
            let sent = Instant::from_ticks(self.now_us.saturating_sub(self.period_us));
            let _ = self.robot.poll_arrived(now, sent);
        }
        self.bus.clear_log();
        Ok(())
    }

    fn bus_clock_us(&self) -> u64 {
        self.bus
            .wire
            .lock()
            .ok()
            .and_then(|wire| wire.timing.as_ref().map(|t| t.clock_ns / 1_000))
            .unwrap_or(self.now_us)
    }

    fn send_as_node(&mut self, message: Message) -> Result<(), NodeError<MemoryBusError>> {
        let frame = message
            .emit()
            .to_can::<MemoryFrame>()
            .ok_or(NodeError::Unencodable)?;
        // On a timed bus the mailboxes may be full: the wire runs until one is free.
        for _ in 0..100 {
            match self.node.can_mut().transmit(&frame) {
                Ok(_) => return Ok(()),
                Err(nb::Error::Other(e)) => return Err(NodeError::Can(e)),
                Err(nb::Error::WouldBlock) => self.bus.run_for(10),
            }
        }
        Err(NodeError::Can(MemoryBusError::Jammed))
    }

    fn now(&self) -> Instant {
        Instant::from_ticks(self.now_us)
    }

    /// The controller's client (the HAL robot the controller reads and commands).
    pub fn robot(&mut self) -> &mut BusRobot<Queued<MemoryPort>> {
        &mut self.robot
    }

    /// The simulated robot.
    pub fn sim(&self) -> &SimRobot {
        self.node.sim()
    }

    /// One period: the node answers the COMMAND the client sent (sampling, then applying it),
    /// the simulation advances, and the client receives the answers at the new time, stamped
    /// with their arrival: when they were sent, at the COMMAND (one period old, as on the
    /// real bus, where the drives answer within a frame time of the COMMAND).
    pub fn step(&mut self) -> Result<(), NodeError<MemoryBusError>> {
        if self.bits_per_s.is_some() {
            return self.step_timed();
        }
        let sent = self.now();
        let commands = self.node.poll()?;
        if commands == 0 {
            // No COMMAND this period: time passes for the nodes all the same.
            self.node.advance()?;
        }
        self.now_us += self.period_us;
        let now = self.now();
        let _ = self.robot.poll_arrived(now, sent);
        self.bus.clear_log();
        Ok(())
    }
}

impl BusPlant {
    // One period on a timed bus: the wire runs until the controller's mailboxes and its queue
    // are empty (its cycle is out: 10 µs steps, the queue refilling the mailboxes after each as
    // the board's transmit interrupt does) or the period is over, the nodes answer what reached them,
    // and the wire runs the rest of the period; the client then reads what arrived, stamped by
    // the wire. A COMMAND that did not get through is a period without one for the drives.
    fn step_timed(&mut self) -> Result<(), NodeError<MemoryBusError>> {
        let start_us = self.now_us;
        let end_us = start_us + self.period_us;
        while (self.bus.pending(self.robot.can().inner()) > 0
            || !self.robot.can().queue().is_empty())
            && self.bus_clock_us() < end_us
        {
            self.bus.run_for(10);
            self.robot.pump_transmits();
        }
        let commands = self.node.poll()?;
        if commands == 0 {
            self.node.advance()?;
        }
        let left_us = end_us.saturating_sub(self.bus_clock_us());
        self.bus.run_for(left_us);
        self.now_us = end_us;
        let now = self.now();
        let _ = self.robot.poll(now);
        self.bus.clear_log();
        Ok(())
    }
}

/// The robot's readings as the wire carries them: what `sim` reads now, quantised by the codec.
/// `None` if a reading cannot be encoded.
pub fn quantised_readings(
    sim: &mut SimRobot,
) -> Option<([DriveFeedbackRepr; 4], BoomFeedbackRepr)> {
    let topology = sim.topology();
    let mut drives = [DriveFeedbackRepr::from_state(Default::default(), false, false).ok()?; 4];
    for &joint in topology.joints() {
        let state = sim.read_joint(joint).ok()?.value;
        let leg: Leg = joint.leg();
        let switch = switch_drive(topology, leg) == joint && sim.read_contact(leg).ok()?.value;
        drives[joint.index()] = DriveFeedbackRepr::from_state(state, switch, false).ok()?;
    }
    let boom = BoomFeedbackRepr::from_hip(sim.read_hip().ok()?.value).ok()?;
    Some((drives, boom))
}
