//! The CAN protocols of drives people buy, for joints that do not speak Footfall's own
//! ([`crate::protocol`]): each a codec of its frames, no_std, independent of any driver's frame
//! type. Issue #15 puts them behind the robot traits; today they are the codecs and the bus
//! load they make.
//!
//! - [`mit`]: the MIT mini-cheetah protocol (CubeMars AK series and others in "MIT mode"): the
//!   drive runs the PD law; the controller sends its terms.
//! - [`odrive`]: ODrive's CANSimple (firmware 0.6), the subset of a torque-controlled axis.
//! - [`load`]: the bus load of each kind's 1 kHz cycle, on one bus or one per leg.

pub mod load;
pub mod mit;
pub mod odrive;
