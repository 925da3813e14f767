//! The learned policy walks on the drives people own: ODrive axes and MIT
//! actuators, as `docs/robot-bus/*.toml` describe them, played by the simulator on the
//! in-memory bus, read and commanded by the same bus client the runner and the board use.
//!
//! The reference is the same policy on Footfall's own drives, through the same bus: each
//! kind must walk 50 steps without a fall, with its foot placements and step times close to
//! the reference's (the kinds differ in the wire's resolution: MIT's 16-bit position over
//! ±12.5 rad is 0.38 mrad, its 12-bit velocity 0.032 rad/s and torque 8.8 mN·m, where
//! Footfall's are 0.1 mrad, 0.01 rad/s and 1 mN·m; and the foot switches come from the boom
//! board at 500 Hz, not from the knee drives at 1 kHz).

use footfall_firmware::controller::{Controller, Outcome};
use footfall_firmware::learner::PolicyOnly;
use footfall_hal::drives::description::RobotBus;
use footfall_hal::drives::file::RobotBusDescription;
use footfall_sim::can_node::BusPlant;
use footfall_sim::experiments::learn::{LearnConfig, load_policy};
use footfall_sim::experiments::walk::{Sensing, Testbed, ground_sim, run_trial};
use footfall_sim::robot::SimRobot;

const STEPS: u32 = 50;

#[derive(Debug)]
struct Walk {
    steps: u32,
    outcome: Option<Outcome>,
    theta_act_rad: Vec<f32>,
    duration_s: f64,
    distance_m: f64,
}

fn description(file: &str) -> RobotBus {
    let path = format!("{}/../docs/robot-bus/{file}", env!("CARGO_MANIFEST_DIR"));
    RobotBusDescription::read(std::path::Path::new(&path))
        .unwrap_or_else(|e| panic!("{file}: {e}"))
        .robot
}

fn walk(robot: Option<RobotBus>) -> Walk {
    walk_at(robot, 1)
}

// `substeps` a tick: a drive's own servo runs at each (10: 10 kHz).
fn walk_at(robot: Option<RobotBus>, substeps: u32) -> Walk {
    let learn = LearnConfig::section_iv_a();
    let blob = include_bytes!("../../firmware/boards/nucleo-f446re/policy/default.fflp");
    let policy = load_policy(&learn, blob).unwrap();
    let initial = learn.initial_step.state(&learn.model, learn.slope_rad);
    let mut config = ground_sim(learn.model.clone(), learn.slope_rad, initial);
    config.world.substeps = substeps;
    let sim = SimRobot::new(config)
        .unwrap()
        .with_sensors(Sensing::Bus.sensors(1))
        .unwrap();
    let plant = match robot {
        None => BusPlant::new(sim),
        Some(robot) => BusPlant::with_robot_bus(sim, robot).unwrap(),
    };
    let mut bed = Testbed::Bus(Box::new(plant));
    bed.reset(initial).unwrap();
    let mut controller = Controller::new(
        learn.controller,
        PolicyOnly::new(policy, learn.learner.action_range_rad()),
    );
    // Long enough for 50 steps at the learned gait's ~0.4 s a step.
    let record = run_trial(
        bed.plant(),
        &mut controller,
        learn.initial_step.trial_start(),
        40.0,
        |_| {},
    )
    .unwrap();
    Walk {
        steps: record.steps,
        outcome: record.outcome,
        theta_act_rad: record.sections.iter().map(|s| s.1).collect(),
        duration_s: record.duration_s,
        distance_m: record.distance_m,
    }
}

// Mean |a − b| over the first `n` of each.
fn mean_abs_diff(a: &[f64], b: &[f64], n: usize) -> f64 {
    a.iter()
        .zip(b)
        .take(n)
        .map(|(x, y)| (x - y).abs())
        .sum::<f64>()
        / n as f64
}

fn check(file: &str) {
    let reference = walk(None);
    // The profile ends a trial that reaches its step limit (50) a success.
    assert_eq!(reference.outcome, Some(Outcome::Success), "{reference:?}");
    assert!(reference.steps >= STEPS);
    let w = walk(Some(description(file)));
    assert_eq!(
        w.outcome,
        Some(Outcome::Success),
        "{file}: ended {:?} after {} steps",
        w.outcome,
        w.steps
    );
    assert!(w.steps >= STEPS);
    let n = STEPS as usize;
    let theta = |w: &Walk| -> Vec<f64> { w.theta_act_rad.iter().map(|&t| f64::from(t)).collect() };
    let d_theta = mean_abs_diff(&theta(&w), &theta(&reference), n);
    let d_duration = (w.duration_s - reference.duration_s).abs() / reference.duration_s;
    let d_distance = (w.distance_m - reference.distance_m).abs() / reference.distance_m;
    eprintln!(
        "{file}: {} steps in {:.3} s over {:.3} m (Footfall's drives: {:.3} s, {:.3} m); \
         mean |Δθ_act| {:.2} mrad",
        w.steps,
        w.duration_s,
        w.distance_m,
        reference.duration_s,
        reference.distance_m,
        d_theta * 1e3,
    );
    // Close to the reference: within 10 mrad of foot placement on average (a twentieth of the
    // action range), and the 50 steps within 2 % of the reference's time and distance.
    assert!(d_theta < 0.010, "{file}: mean |Δθ_act| {d_theta} rad");
    assert!(d_duration < 0.02, "{file}: duration off by {d_duration}");
    assert!(d_distance < 0.02, "{file}: distance off by {d_distance}");
}

#[test]
fn the_policy_walks_50_steps_on_four_odrive_axes() {
    check("odrive.toml");
}

#[test]
fn the_policy_walks_50_steps_on_four_mit_actuators() {
    check("mit.toml");
}

#[test]
fn the_example_descriptions_bus_loads_and_the_budget() {
    use footfall_hal::drives::load::loads;
    use footfall_hal::protocol::schedule::LOAD_BUDGET;
    let mut over = Vec::new();
    for file in [
        "odrive.toml",
        "mit.toml",
        "odrive-two-buses.toml",
        "mit-two-buses.toml",
    ] {
        for (i, l) in loads(&description(file)).iter().enumerate() {
            println!(
                "{file} bus {i}: {:.1} % nominal, {:.1} % worst case",
                100.0 * l.nominal,
                100.0 * l.worst_case
            );
            if l.worst_case > LOAD_BUDGET {
                over.push((file, i));
            }
        }
    }
    // Four drives of either kind fill one bus; one bus per leg keeps each within the budget.
    assert_eq!(over, vec![("odrive.toml", 0), ("mit.toml", 0)]);
}

#[test]
fn with_the_servo_in_the_mit_drives_the_policy_walks_as_with_it_in_the_controller() {
    // The same actuators, eq. (8) in the drive (θ_d, k, b each tick, the PD at the drive's rate,
    // 10 kHz here, on its own encoder), against the servo in the controller (torque each tick,
    // from the reading one period old, predicted to now), both on the plant at 10 substeps a
    // tick.
    let mut in_drive = description("mit.toml");
    for j in &mut in_drive.joints {
        j.servo_in_drive = true;
    }
    assert_eq!(in_drive.validate(), Ok(()));
    let controller = walk_at(Some(description("mit.toml")), 10);
    let drive = walk_at(Some(in_drive), 10);
    assert_eq!(controller.outcome, Some(Outcome::Success), "{controller:?}");
    assert_eq!(drive.outcome, Some(Outcome::Success), "{drive:?}");
    let theta = |w: &Walk| -> Vec<f64> { w.theta_act_rad.iter().map(|&t| f64::from(t)).collect() };
    let d_theta = mean_abs_diff(&theta(&drive), &theta(&controller), STEPS as usize);
    let d_duration = (drive.duration_s - controller.duration_s).abs() / controller.duration_s;
    let d_distance = (drive.distance_m - controller.distance_m).abs() / controller.distance_m;
    eprintln!(
        "servo in the MIT drives: 50 steps in {:.3} s over {:.3} m (in the controller: {:.3} s, \
         {:.3} m); mean |Δθ_act| {:.2} mrad",
        drive.duration_s,
        drive.distance_m,
        controller.duration_s,
        controller.distance_m,
        d_theta * 1e3
    );
    assert!(d_theta < 0.010, "mean |Δθ_act| {d_theta} rad");
    assert!(
        d_duration < 0.02 && d_distance < 0.02,
        "{d_duration} {d_distance}"
    );
}

#[test]
fn the_policy_walks_50_steps_on_mit_actuators_on_two_buses() {
    check("mit-two-buses.toml");
}
