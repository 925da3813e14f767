//! The CAN protocols of drives people buy, for joints that do not speak Footfall's own
//! ([`crate::protocol`]): each a codec of its frames, no_std, independent of any driver's frame
//! type. [`crate::bus::BusRobot`] runs them behind the robot traits, from a
//! [`description::RobotBus`].
//!
//! - [`mit`]: the MIT mini-cheetah protocol (CubeMars AK series and others in "MIT mode"): the
//!   drive runs the PD law; the controller sends its terms.
//! - [`odrive`]: ODrive's CANSimple (firmware 0.6), the subset of a torque-controlled axis.
//! - [`load`]: the bus load of each kind's 1 kHz cycle, on one bus or one per leg.
//! - [`description`]: a robot's bus description (which drive on which joint and bus, its
//!   units), and [`file`] (feature `toml`): the `robot-bus.toml` a user writes.
//! - [`client`]: the controller's side of those drives, which [`crate::bus::BusRobot`] runs.
//! - [`routed`]: one or two CAN interfaces as one driver, each frame on its receiver's bus.

pub mod client;
pub mod description;
#[cfg(feature = "toml")]
pub mod file;
pub mod load;
pub mod mit;
pub mod odrive;
pub mod routed;
