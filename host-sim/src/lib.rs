//! # footfall-sim
//!
//! The simulator of the paper's 3-link and 5-link bipeds on a boom (f64 physics), behind the
//! same `footfall-hal` traits the controller runs against on the real robot.
//!
//! - [`can_node`]: the simulator on a CAN bus as the drives and the boom board (`docs/protocol.md`).
//! - [`model`]: the robot description (Tables I and II built in, TOML files for others).
//! - [`dynamics`]: equations of motion of a planar tree of rigid links: composite-rigid-body mass
//!   matrix, Newton–Euler bias forces, point Jacobians.
//! - [`contact`]: the ground plane with slope, Hunt–Crossley normal force, regularised Coulomb
//!   friction, and why the parameters are what they are.
//! - [`envelope`]: the family of robots a policy is learned for: sensing and plant ranges, sampled per trial.
//! - [`world`]: the state, the kick–drift–kick integrator with implicit damping (fixed step,
//!   torques held over each 1 ms tick), stand mode, swing-foot clearance, energy and momentum.
//! - [`robot`]: the simulated robot behind the HAL traits: torque limits, encoders, foot switches, boom.
//! - [`scenario`]: scenario files (robot, mode, slope, initial state, controller, sensors).
//! - [`setup`]: the robot a trial starts with (the manual initial step, on the ground or behind
//!   Footfall's drives) and how the controller reads it.
//! - [`trace`]: the CSV trajectory log.
//! - [`experiments`]: closed-loop trials of the firmware controller, learning, timing, stability.
//! - [`render`]: stick figures on the slope (the paper's Figs. 3, 4, 8, 12).

pub mod can_node;
pub mod contact;
pub mod dynamics;
pub mod envelope;
pub mod experiments;
pub mod flight_log;
pub mod log_plot;
pub mod model;
pub mod render;
pub mod robot;
pub mod scenario;
pub mod setup;
pub mod trace;
pub mod world;
