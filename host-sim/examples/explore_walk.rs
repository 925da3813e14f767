use footfall_firmware::controller::{ControllerConfig, FixedPlacement};
use footfall_sim::experiments::walk::{InitialStep, walk_once};
use footfall_sim::model::RobotModel;

fn main() {
    let args: Vec<f64> = std::env::args().skip(1).map(|a| a.parse().unwrap()).collect();
    let (theta, v0) = (args[0] as f32, args[1]);
    let step = InitialStep { forward_velocity_m_s: v0, theta_act_rad: [theta, theta], ..Default::default() };
    let (rec, _c, robot) = walk_once(RobotModel::five_link(), 0.0, ControllerConfig::five_link(), FixedPlacement { theta_act_rad: theta }, &step, 30.0).unwrap();
    println!("theta {theta} v0 {v0}: outcome {:?} steps {} reward {} t {:.2} x {:.2}", rec.outcome, rec.steps, rec.total_reward, rec.duration_s, robot.world().state().q[0]);
    for (x, u) in rec.sections.iter().take(12) { print!("({:.3},{:.2}) ", x[0], x[1]); let _ = u; }
    println!();
}
