//! One or two CAN interfaces as one driver: each frame sent on the bus its receiver is on, as a
//! [`RobotBus`] says (one bus per leg keeps four ODrive or MIT drives under the 60 % budget,
//! [`super::load`]).
//!
//! [`Routed`] implements embedded-can's `Can` (and [`StampedReceive`] over drivers that do), so
//! [`crate::bus::BusRobot`] on the controller's side and the simulator's nodes on the other run
//! on two buses unchanged. Where a frame goes:
//!
//! | frame | controller sends it on | a node sends it on |
//! | --- | --- | --- |
//! | an ODrive axis's (its 32 identifiers) | the axis's bus | the axis's bus |
//! | a MIT drive's command / reply | the drive's bus | the drive's bus |
//! | `EMERGENCY_STOP`, the controller's heartbeat | every bus | the boom's bus |
//! | any other Footfall frame | the boom's bus | the boom's bus |
//!
//! A drive is known by its bus and its identifier together: two buses may each have an ODrive
//! axis of one node id, or a MIT drive of one id. So a drive's frames are sent with their bus
//! ([`StampedReceive::transmit_on`], as the bus client and the simulator's drives do), and a
//! received frame says which bus it came from ([`StampedReceive::received_bus`]). `transmit`
//! routes by identifier alone, for Footfall's frames and for a drive's identifier that one
//! bus has; an identifier that drives on both buses take goes to the first joint's bus.
//!
//! Received frames are taken from the buses in turn, so a flood on one cannot starve the
//! other.

use embedded_can::nb::Can;
use embedded_can::{Frame, Id};

use super::description::{Drive, RobotBus};
use crate::can::StampedReceive;
use crate::protocol::ids::{EMERGENCY_STOP, HEARTBEAT_BASE, Node, Role};
use crate::types::Instant;

/// One or two drivers, routed by a robot's bus description.
#[derive(Debug)]
pub struct Routed<C> {
    buses: heapless::Vec<C, 2>,
    robot: RobotBus,
    role: Role,
    next: usize,
    // The bus of the frame received last.
    last: u8,
}

impl<C: Can> Routed<C> {
    /// The `i`-th of `buses` is bus `i` of `robot` (as many as it describes), for `role`
    /// ([`Role::Controller`] or [`Role::Node`]). `None` if the count does not match.
    pub fn new(buses: impl IntoIterator<Item = C>, robot: RobotBus, role: Role) -> Option<Self> {
        let mut v = heapless::Vec::new();
        for bus in buses {
            v.push(bus).ok()?;
        }
        let buses = v;
        (buses.len() == usize::from(robot.buses) && !buses.is_empty()).then_some(Routed {
            buses,
            robot,
            role,
            next: 0,
            last: 0,
        })
    }

    /// The drivers.
    pub fn buses(&self) -> &[C] {
        &self.buses
    }

    /// The drivers, mutably.
    pub fn buses_mut(&mut self) -> &mut [C] {
        &mut self.buses
    }

    /// The buses (a bit each) a frame with identifier `raw_id` goes on.
    pub fn route(&self, raw_id: u16) -> u8 {
        let all = (1u8 << self.buses.len()) - 1;
        for (_, d) in self.robot.present() {
            let mine = match d.drive {
                Drive::Footfall => false,
                Drive::ODrive { node_id } => raw_id >> 5 == u16::from(node_id),
                Drive::Mit {
                    drive_id, reply_id, ..
                } => raw_id == drive_id || raw_id == reply_id,
            };
            if mine {
                return 1 << d.bus;
            }
        }
        let controller_heartbeat = HEARTBEAT_BASE + u16::from(Node::Controller.id());
        if self.role == Role::Controller
            && (raw_id == EMERGENCY_STOP || raw_id == controller_heartbeat)
        {
            return all;
        }
        1 << self.robot.boom_bus
    }
}

// The identifier [`Routed::route`] goes by (a frame's whole identifier is [`crate::tx::raw_id`]).
fn route_id<F: Frame>(frame: &F) -> u16 {
    match frame.id() {
        Id::Standard(id) => id.as_raw(),
        // Not the protocol's; sent where the boom is.
        Id::Extended(_) => 0x7FF,
    }
}

impl<C: Can> Can for Routed<C> {
    type Frame = C::Frame;
    type Error = C::Error;

    /// Sends on each bus the frame goes on; the first bus's answer (a displaced frame) is
    /// returned, and the first error after trying them all.
    fn transmit(&mut self, frame: &C::Frame) -> nb::Result<Option<C::Frame>, C::Error> {
        // One bus: every frame goes on it.
        if let [bus] = self.buses.as_mut_slice() {
            return bus.transmit(frame);
        }
        let route = self.route(route_id(frame));
        let mut result = Ok(None);
        for (i, bus) in self.buses.iter_mut().enumerate() {
            if route & (1 << i) == 0 {
                continue;
            }
            match bus.transmit(frame) {
                Ok(displaced) => {
                    if let Ok(None) = result {
                        result = Ok(displaced);
                    }
                }
                Err(e) => {
                    if result.is_ok() {
                        result = Err(e);
                    }
                }
            }
        }
        result
    }

    fn receive(&mut self) -> nb::Result<C::Frame, C::Error> {
        let n = self.buses.len();
        for k in 0..n {
            let i = (self.next + k) % n;
            match self.buses[i].receive() {
                Err(nb::Error::WouldBlock) => continue,
                other => {
                    self.next = (i + 1) % n;
                    self.last = i as u8;
                    return other;
                }
            }
        }
        Err(nb::Error::WouldBlock)
    }
}

impl<C: StampedReceive> StampedReceive for Routed<C> {
    fn receive_stamped(
        &mut self,
        now: Instant,
    ) -> nb::Result<(C::Frame, Option<Instant>), C::Error> {
        // One bus: no turns to take (`next` and `last` stay 0).
        if let [bus] = self.buses.as_mut_slice() {
            return bus.receive_stamped(now);
        }
        let n = self.buses.len();
        for k in 0..n {
            let i = (self.next + k) % n;
            match self.buses[i].receive_stamped(now) {
                Err(nb::Error::WouldBlock) => continue,
                other => {
                    self.next = (i + 1) % n;
                    self.last = i as u8;
                    return other;
                }
            }
        }
        Err(nb::Error::WouldBlock)
    }

    /// The bus the last frame came from.
    fn received_bus(&self) -> u8 {
        self.last
    }

    /// On that bus alone (a bus not described: by identifier, as `transmit`).
    fn transmit_on(&mut self, bus: u8, frame: &C::Frame) -> nb::Result<Option<C::Frame>, C::Error> {
        match self.buses.get_mut(usize::from(bus)) {
            Some(can) => can.transmit(frame),
            None => self.transmit(frame),
        }
    }

    fn frames_lost(&self) -> u32 {
        self.buses
            .iter()
            .map(StampedReceive::frames_lost)
            .fold(0, u32::saturating_add)
    }

    /// Every bus's, summed.
    fn expire_transmits(&mut self) -> usize {
        self.buses
            .iter_mut()
            .map(StampedReceive::expire_transmits)
            .sum()
    }

    /// Every bus's.
    fn discard_transmits(&mut self) {
        for bus in &mut self.buses {
            bus.discard_transmits();
        }
    }

    /// Every bus's, summed.
    fn pump_transmits(&mut self) -> usize {
        self.buses
            .iter_mut()
            .map(StampedReceive::pump_transmits)
            .sum()
    }

    /// Every bus's queue's, summed (`high_water`: the highest).
    fn transmit_stats(&self) -> Option<crate::can::TxStats> {
        self.buses
            .iter()
            .filter_map(StampedReceive::transmit_stats)
            .reduce(|a, b| crate::can::TxStats {
                queued: a.queued.saturating_add(b.queued),
                expired: a.expired.saturating_add(b.expired),
                refused: a.refused.saturating_add(b.refused),
                displaced: a.displaced.saturating_add(b.displaced),
                high_water: a.high_water.max(b.high_water),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drives::description::{FootSwitches, JointDrive};
    use crate::protocol::ids::{COMMAND, HEARTBEAT_BASE};
    use crate::types::Topology;

    fn per_leg() -> RobotBus {
        let odrive = |node_id, bus| JointDrive {
            drive: Drive::ODrive { node_id },
            bus,
            ..JointDrive::FOOTFALL
        };
        RobotBus {
            topology: Topology::HipsAndKnees,
            buses: 2,
            joints: [odrive(2, 0), odrive(3, 0), odrive(4, 1), odrive(5, 1)],
            boom_bus: 0,
            foot_switches: FootSwitches::Boom,
        }
    }

    #[derive(Debug, Default)]
    struct Null;
    impl Can for Null {
        type Frame = crate::can::MemoryFrame;
        type Error = core::convert::Infallible;
        fn transmit(&mut self, _: &Self::Frame) -> nb::Result<Option<Self::Frame>, Self::Error> {
            Ok(None)
        }
        fn receive(&mut self) -> nb::Result<Self::Frame, Self::Error> {
            Err(nb::Error::WouldBlock)
        }
    }

    #[test]
    fn frames_go_where_their_receiver_is() {
        let robot = per_leg();
        assert_eq!(robot.validate(), Ok(()));
        let buses = [Null, Null];
        let c = Routed::new(buses, robot, Role::Controller).unwrap();
        // Axis 4 (hip_r, bus 1): all its identifiers.
        for cmd in 0..32 {
            assert_eq!(c.route(4 << 5 | cmd), 0b10);
            assert_eq!(c.route(2 << 5 | cmd), 0b01);
        }
        assert_eq!(c.route(EMERGENCY_STOP), 0b11);
        assert_eq!(c.route(HEARTBEAT_BASE + 1), 0b11);
        assert_eq!(c.route(COMMAND), 0b01);
        let n = Routed::new([Null, Null], robot, Role::Node).unwrap();
        // A node's e-stop and the boom's heartbeat stay on the boom's bus.
        assert_eq!(n.route(EMERGENCY_STOP), 0b01);
        assert_eq!(n.route(HEARTBEAT_BASE + 6), 0b01);
        assert!(Routed::new([Null], robot, Role::Node).is_none());
    }

    // A bus that keeps what it is sent and gives back what a test puts in.
    #[derive(Debug, Default)]
    struct Kept {
        sent: heapless::Vec<u16, 8>,
        inbox: heapless::Vec<crate::can::MemoryFrame, 8>,
    }
    impl Can for Kept {
        type Frame = crate::can::MemoryFrame;
        type Error = core::convert::Infallible;
        fn transmit(&mut self, f: &Self::Frame) -> nb::Result<Option<Self::Frame>, Self::Error> {
            let _ = self.sent.push(route_id(f));
            Ok(None)
        }
        fn receive(&mut self) -> nb::Result<Self::Frame, Self::Error> {
            self.inbox.pop().ok_or(nb::Error::WouldBlock)
        }
    }
    impl StampedReceive for Kept {
        fn receive_stamped(
            &mut self,
            _: Instant,
        ) -> nb::Result<(Self::Frame, Option<Instant>), Self::Error> {
            self.receive().map(|f| (f, None))
        }
    }

    #[test]
    fn a_drives_frame_goes_on_its_bus_and_a_frame_received_says_its_bus() {
        // Node ids 2 and 3 on each bus: the same identifiers, four axes.
        let mut robot = per_leg();
        robot.joints[2].drive = Drive::ODrive { node_id: 2 };
        robot.joints[3].drive = Drive::ODrive { node_id: 3 };
        assert_eq!(robot.validate(), Ok(()));
        let mut c =
            Routed::new([Kept::default(), Kept::default()], robot, Role::Controller).unwrap();
        let torque = crate::protocol::RawFrame::from_parts(2 << 5 | 0x0E, &[0; 4])
            .and_then(|f| f.to_can::<crate::can::MemoryFrame>())
            .unwrap();
        c.transmit_on(1, &torque).unwrap();
        c.transmit_on(0, &torque).unwrap();
        c.transmit_on(1, &torque).unwrap();
        assert_eq!(c.buses()[0].sent.len(), 1);
        assert_eq!(c.buses()[1].sent.len(), 2);
        let _ = c.buses_mut()[1].inbox.push(torque);
        c.receive_stamped(Instant::from_ticks(0)).unwrap();
        assert_eq!(c.received_bus(), 1);
        let _ = c.buses_mut()[0].inbox.push(torque);
        c.receive_stamped(Instant::from_ticks(0)).unwrap();
        assert_eq!(c.received_bus(), 0);
    }
}
