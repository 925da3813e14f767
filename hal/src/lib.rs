//! # footfall-hal
//!
//! What the Footfall controller needs from a biped robot, and nothing about how a robot provides it.
//!
//! A planar biped on a boom: two legs, each with a hip and (on the 5-link robot) a knee, a foot
//! switch per leg, and the boom's measurement of the hip position. The controller reads one
//! [`Sensors`](types::Sensors) snapshot per tick and answers with one [`Command`](types::Command):
//!
//! ```text
//!  robot ──read_sensors──► Sensors { joints, contacts, hip, each with its time stamp }
//!    ▲                              │
//!    │                     Controller::tick(now, &sensors)
//!    └──────apply────────── Command::Torques(JointTorques) | Command::TorqueOff
//! ```
//!
//! - [`robot`]: the capability traits ([`robot::JointEncoders`], [`robot::FootContacts`],
//!   [`robot::Boom`], [`robot::JointMotors`]), their error idiom (the one of embedded-hal 1.0), and
//!   the glue [`robot::read_sensors`] / [`robot::apply`].
//! - [`types`]: the values that cross the boundary, in SI units, in `f32`.
//! - [`protocol`]: the CAN wire format — nodes and identifiers, the 1 ms cycle, a
//!   `Packet`/`Repr` codec for every frame, segmented blob transfer with CRC, the bus schedule
//!   and its worst-case load. `footfall.dbc` describes the same frames for standard tools.
//! - [`bus`]: [`bus::BusRobot`], the robot traits over any [`embedded_can::nb::Can`].
//! - [`drives`]: the wire formats of drives people buy, for a robot whose joints do not speak
//!   Footfall's protocol: [`drives::mit`] (the MIT mini-cheetah protocol) and [`drives::odrive`]
//!   (ODrive's CANSimple), codecs so far.
//! - `socketcan` (feature `socketcan`, Linux): [`bus::BusRobot`]'s driver for a SocketCAN
//!   interface, with the protocol's filters and error frames as errors.
//!
//! Three implementations sit behind the same traits: the simulated robot (host-sim,
//! in-process, lockstep), the bus client [`bus::BusRobot`] (SocketCAN on Linux, a CAN
//! peripheral on a board), and — on the far side of that bus — the simulator as drive and boom
//! nodes. [`robot::mock::ScriptedRobot`] is a small test double that shows the shape.
//!
//! ```
//! use footfall_hal::robot::{apply, read_sensors, mock::ScriptedRobot};
//! use footfall_hal::types::{Command, Instant, JointTorques, Topology};
//!
//! let mut robot = ScriptedRobot::new(Topology::HipsAndKnees);
//! robot.set_time(Instant::from_ticks(1_000));
//! let sensors = read_sensors(&mut robot).unwrap();
//! assert_eq!(sensors.now, Instant::from_ticks(1_000));
//! // A controller would compute this from `sensors`.
//! apply(&mut robot, &Command::Torques(JointTorques::ZERO)).unwrap();
//! apply(&mut robot, &Command::TorqueOff).unwrap();
//! assert!(robot.torque_is_off());
//! ```
#![no_std]
#![cfg_attr(docsrs, feature(doc_cfg))]

#[cfg(feature = "std")]
extern crate std;

pub mod bus;
pub mod can;
#[cfg(feature = "dbc")]
pub mod dbc;
pub mod drives;
pub mod protocol;
pub mod robot;
pub mod rx;
#[cfg(all(feature = "socketcan", target_os = "linux"))]
pub mod socketcan;
pub mod tx;
pub mod types;

#[cfg(all(feature = "socketcan", not(target_os = "linux")))]
compile_error!("the `socketcan` feature needs Linux (SocketCAN is a Linux kernel interface)");

pub use embedded_can;
