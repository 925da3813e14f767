//! Your own robot in the simulator: a robot file (docs/robot-file.md) loaded as `learn --robot`
//! loads it, its controller fitted to its link lengths and torque limits, and one walk from the
//! initial step with a constant foot placement θ_act (no learning).
//!
//! `cargo run --release -p footfall-sim --example own_robot -- [ROBOT.toml] [THETA_ACT_RAD]`
//!
//! ROBOT.toml defaults to `docs/robot-file.example.toml` (the 5-link robot with a heavier trunk),
//! THETA_ACT_RAD to −0.2 (0.2 falls on this robot within a second). Prints each step and how
//! the walk ended.
use footfall_firmware::controller::FixedPlacement;
use footfall_sim::experiments::learn::LearnConfig;
use footfall_sim::experiments::walk::walk_once;
use footfall_sim::model::load_robot;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let file = args.next().unwrap_or_else(|| {
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../docs/robot-file.example.toml"
        )
        .into()
    });
    let theta_act_rad: f32 = args.next().map_or(Ok(-0.2), |a| a.parse())?;

    let model = load_robot(&file)?;
    println!(
        "{}: {:.2} kg, torque limits {:?} N·m",
        model.name,
        model.total_mass_kg(),
        model.torque_limits_nm()
    );
    // `learn`'s configuration on this robot, flat ground.
    let config = LearnConfig::default().on(model, 0.0)?;
    let mut controller = config.controller;
    controller.gait.steps_per_trial = None;

    let (walk, _, robot) = walk_once(
        config.model.clone(),
        config.slope_rad,
        controller,
        FixedPlacement { theta_act_rad },
        &config.initial_step,
        10.0,
    )?;
    for (n, touchdown) in walk.touchdowns.iter().enumerate() {
        println!(
            "step {:>2} at {:5.2} s: {:?} foot",
            n + 1,
            touchdown.time_s,
            touchdown.leg
        );
    }
    println!(
        "{} steps, {:.2} m in {:.1} s ({}); the hip ends {:.3} m high",
        walk.steps,
        walk.distance_m,
        walk.duration_s,
        walk.outcome
            .map_or("still walking".into(), |o| format!("{o:?}")),
        robot.world().state().q[1]
    );
    Ok(())
}
