//! # footfall-tests
//!
//! Closed-loop tests across the crates live in `tests/tests/`. This library holds what they share.

use footfall_sim::experiments::walk::{InitialStep, ground_sim};
use footfall_sim::model::RobotModel;
use footfall_sim::robot::SimRobot;

/// The simulated 5-link robot on level ground, on the default initial step: the robot the
/// closed-loop tests walk in process.
pub fn five_link_sim() -> SimRobot {
    let model = RobotModel::five_link();
    let step = InitialStep::default();
    SimRobot::new(ground_sim(model.clone(), 0.0, step.state(&model, 0.0))).unwrap()
}
