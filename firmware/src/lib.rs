//! # footfall-firmware
//!
//! The controller of the paper "A Simple Reinforcement Learning Algorithm For Biped Walking"
//! (Morimoto, Cheng, Atkeson, Zeglin): `no_std`, `f32` with libm, no heap, time passed in.
//!
//! One tick (1 kHz), as [`controller::Controller::tick`] runs it:
//!
//! ```text
//! Sensors ─► safety gate ─► gait events ─► oscillator ─► Poincaré section? ─► trajectory ─► servo ─► Command
//!            (safety)       (controller:   (oscillator)   (learner: reward,    (trajectory)  (servo)
//!                            touchdown)                    map/value/policy,
//!                                                          next θ_act)
//! ```
//!
//! - [`oscillator`]: phase φ, frequency estimate ω̂ and adaptive phase resetting (eqs. 1–4).
//! - [`trajectory`]: desired joint angles θ_d(φ): the 5-link via-points of Table III with
//!   minimum-jerk interpolation and push-off, and the 3-link sinusoid (eqs. 5–6).
//! - [`servo`]: the PD law with saturation (eq. 8).
//! - [`rfwr`]: receptive-field weighted regression on a fixed grid (eqs. 16–20).
//! - [`learner`]: the Poincaré map, value function and policy (Section III, eqs. 7, 9–15).
//! - [`stability`]: the Jacobian of the learned closed-loop map and its eigenvalues (eq. 21).
//! - [`safety`]: the gate that latches torque-off on bad or stale readings, joint limits, falls.
//! - [`controller`]: the tick that joins them for the 3-link and the 5-link robot.
//! - [`params`]: the learned state as a versioned, checksummed postcard blob.
//! - [`store`]: the learned state in NOR flash, a ring of slots that a power cut cannot break.
//! - [`profile`]: the one named configuration (servo, exploration, priors) a policy is learned
//!   and run with, everywhere.
//!
//! Nothing here knows of an operating system: the programs around the controller are crates of
//! their own, `firmware/linux` (`footfall-controller`, the Linux runner over SocketCAN) and
//! `firmware/boards/*` (board firmware).
#![no_std]

#[cfg(any(feature = "alloc", test))]
extern crate alloc;
#[cfg(test)]
extern crate std;

pub mod controller;
pub mod estimator;
pub mod learner;
pub mod oscillator;
pub mod params;
pub mod profile;
pub mod rfwr;
pub mod safety;
pub mod servo;
pub mod stability;
pub mod store;
pub mod trajectory;
