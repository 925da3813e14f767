//! [`BusPlant`]: the controller's bus client, the in-memory bus and the simulator's nodes as one
//! plant that a trial steps: the robot read through the bus, as on the robot.

pub use footfall_hal::bus::MemoryFrame;
use footfall_hal::bus::{BusConfig, BusRobot, switch_drive};
use footfall_hal::drives::routed::Routed;
use footfall_hal::embedded_can::nb::Can;
use footfall_hal::protocol::ids::Role;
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
///
/// Each bus of the description is a [`MemoryBus`] of its own (a wire, on a timed plant), and
/// both sides join them through [`Routed`] as the runner and `can-node` join their interfaces:
/// the controller with a port per bus behind its own transmit queue, the nodes with a port per
/// bus holding the mailboxes of the nodes on it ([`TX_MAILBOXES`] each: its drives, and the
/// boom board on the boom's bus).
pub struct BusPlant {
    robot_bus: RobotBus,
    // Bus `i` of the description at `[i]`.
    buses: Vec<MemoryBus>,
    node: CanNode<Routed<MemoryPort>>,
    // The controller's port on each bus behind a transmit queue, as on the board and the runner.
    robot: BusRobot<Routed<Queued<MemoryPort>>>,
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

    /// [`BusPlant::timed`] behind the drives of `robot` ([`BusPlant::with_robot_bus`]): a wire
    /// at `bits_per_s` for each bus of the description.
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
        let buses: Vec<MemoryBus> = (0..robot_bus.buses)
            .map(|_| match bits_per_s {
                None => MemoryBus::new(),
                Some(rate) => MemoryBus::timed(rate, 0),
            })
            .collect();
        let topology = sim.topology();
        // On each bus its drives and, on the boom's, the boom board: each a node with its own
        // mailboxes.
        let node_ports = buses.iter().enumerate().map(|(i, bus)| {
            let drives = robot_bus.present().filter(|(_, d)| usize::from(d.bus) == i);
            let nodes = drives.count() + usize::from(usize::from(robot_bus.boom_bus) == i);
            bus.port_with_mailboxes(TX_MAILBOXES * nodes)
        });
        let Some(node_can) = Routed::new(node_ports, robot_bus, Role::Node) else {
            unreachable!("a port for each bus of a validated description")
        };
        let node = CanNode::new(node_can, sim, NodeConfig::default());
        // A description `with_robot_bus` checked against this robot.
        let node = match node.with_robot_bus(robot_bus) {
            Ok(node) => node,
            Err(_) => unreachable!("the description was validated for this robot"),
        };
        let period_us = node.control_period_us().max(1);
        let controller_ports = buses.iter().map(|bus| Queued::new(bus.port()));
        let Some(can) = Routed::new(controller_ports, robot_bus, Role::Controller) else {
            unreachable!("a port for each bus of a validated description")
        };
        let robot = BusRobot::new(can, BusConfig::with_robot(robot_bus));
        debug_assert_eq!(robot.config().topology(), topology);
        BusPlant {
            robot_bus,
            buses,
            node,
            robot,
            period_us,
            // The controller's clock starts at one period, as the runner's: a stamp of 0 is
            // "never received", and the first answers arrived a period before the first tick.
            now_us: period_us,
            bits_per_s,
        }
    }

    /// Bus 0 of the description (a timed one's babbler and bus-off, the wire's log).
    pub fn bus(&self) -> &MemoryBus {
        &self.buses[0]
    }

    /// Every bus of the description, bus `i` at `[i]`.
    pub fn buses(&self) -> &[MemoryBus] {
        &self.buses
    }

    /// The simulator's nodes.
    pub fn node(&self) -> &CanNode<Routed<MemoryPort>> {
        &self.node
    }

    /// Takes the controller's port on every bus bus-off for `us` µs
    /// ([`MemoryBus::set_bus_off`]).
    pub fn controller_bus_off(&self, us: u64) {
        for (bus, port) in self.buses.iter().zip(self.robot.can().buses()) {
            bus.set_bus_off(port.inner(), us);
        }
    }

    // Every wire's clock on by `us` µs, together.
    fn run_for(&self, us: u64) {
        for bus in &self.buses {
            bus.run_for(us);
        }
    }

    fn clear_logs(&self) {
        for bus in &self.buses {
            bus.clear_log();
        }
    }

    // Whether the controller has frames not yet arrived: in a queue, a mailbox or on a wire.
    fn controller_pending(&self) -> bool {
        self.buses
            .iter()
            .zip(self.robot.can().buses())
            .any(|(bus, port)| bus.pending(port.inner()) > 0 || !port.queue().is_empty())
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
        for bus in &self.buses {
            bus.set_clock_us(self.now_us.saturating_sub(self.period_us));
        }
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
            self.run_for(self.period_us.saturating_sub(elapsed_us));
            let _ = self.robot.poll(now);
        } else {
            let sent = Instant::from_ticks(self.now_us.saturating_sub(self.period_us));
            let _ = self.robot.poll_arrived(now, sent);
        }
        self.clear_logs();
        Ok(())
    }

    // The wires' clock (they run together).
    /// Puts the robot in `state` on the same bus, nodes and client (what the operator does
    /// between trials, the drives keeping what they latched): the controller reads it from the
    /// answers to its next command.
    pub fn put_back(&mut self, state: State) -> Result<(), NodeError<MemoryBusError>> {
        self.node.sim_mut().set_state(state).map_err(NodeError::Sim)
    }

    fn bus_clock_us(&self) -> u64 {
        self.buses[0]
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
                Err(nb::Error::WouldBlock) => self.run_for(10),
            }
        }
        Err(NodeError::Can(MemoryBusError::Jammed))
    }

    fn now(&self) -> Instant {
        Instant::from_ticks(self.now_us)
    }

    /// The controller's client (the HAL robot the controller reads and commands).
    pub fn robot(&mut self) -> &mut BusRobot<Routed<Queued<MemoryPort>>> {
        &mut self.robot
    }

    /// The controller's client, to read what it counts.
    pub fn client(&self) -> &BusRobot<Routed<Queued<MemoryPort>>> {
        &self.robot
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
        self.clear_logs();
        Ok(())
    }
}

impl BusPlant {
    // One period on a timed bus: the wires run until the controller's mailboxes and its queues
    // are empty (its cycle is out: 10 µs steps, each queue refilling its mailboxes after each as
    // the board's transmit interrupt does) or the period is over, the nodes answer what reached
    // them, and the wires run the rest of the period; the client then reads what arrived, stamped
    // by the wires. A COMMAND that did not get through is a period without one for the drives.
    fn step_timed(&mut self) -> Result<(), NodeError<MemoryBusError>> {
        let start_us = self.now_us;
        let end_us = start_us + self.period_us;
        while self.controller_pending() && self.bus_clock_us() < end_us {
            self.run_for(10);
            self.robot.pump_transmits();
        }
        let commands = self.node.poll()?;
        if commands == 0 {
            self.node.advance()?;
        }
        let left_us = end_us.saturating_sub(self.bus_clock_us());
        self.run_for(left_us);
        self.now_us = end_us;
        let now = self.now();
        let _ = self.robot.poll(now);
        self.clear_logs();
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
