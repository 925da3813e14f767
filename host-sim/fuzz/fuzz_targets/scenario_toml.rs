//! The scenario parser on arbitrary text: it never panics; a scenario it accepts builds its
//! simulated robot or says why not, and runs a few ticks without a panic.
//!
//! Only built-in robots are loaded: a scenario naming a file would read whatever path the
//! fuzzer wrote.
#![no_main]

use footfall_sim::model::RobotModel;
use footfall_sim::robot::SimRobot;
use footfall_sim::scenario::Scenario;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|input: &[u8]| {
    let Ok(text) = std::str::from_utf8(input) else {
        return;
    };
    let dir = std::env::temp_dir();
    let Ok(scenario) = Scenario::from_toml_str(text, "fuzz.toml", &dir) else {
        return;
    };
    if RobotModel::builtin(&scenario.robot_reference()).is_none() {
        return;
    }
    let Ok(config) = scenario.sim_config() else {
        return;
    };
    let Ok(mut robot) = SimRobot::new(config) else {
        return;
    };
    for _ in 0..5 {
        if robot.step().is_err() {
            break;
        }
    }
});
