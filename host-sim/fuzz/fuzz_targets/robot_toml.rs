//! The robot file parser on arbitrary text: it never panics, and a robot it accepts is
//! physical (its own checks pass again), round-trips through its TOML, and builds a world.
#![no_main]

use footfall_sim::model::RobotModel;
use footfall_sim::world::{State, World, WorldConfig};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|input: &[u8]| {
    let Ok(text) = std::str::from_utf8(input) else {
        return;
    };
    let Ok(model) = RobotModel::from_toml_str(text) else {
        return;
    };
    model.validate().expect("an accepted robot is valid");
    let again = RobotModel::from_toml_str(&model.to_toml_string()).expect("it round-trips");
    assert_eq!(again, model);
    let _ = World::new(model, WorldConfig::default(), State::hanging(0.0, 1.0));
});
