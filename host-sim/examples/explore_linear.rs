//! Search linear policies θ = a + b d + c ḋ.
use footfall_firmware::controller::{ControllerConfig};
use footfall_firmware::learner::{Decision, FootPlacement, State, TrialEnd};
use footfall_sim::experiments::walk::{InitialStep, walk_once};
use footfall_sim::model::RobotModel;

struct Lin(f32, f32, f32);
impl FootPlacement for Lin {
    fn start_trial(&mut self) {}
    fn section(&mut self, x: State, _r: Option<f32>) -> Decision {
        let u = self.policy_mean(x);
        Decision { theta_act_rad: u, nominal_rad: u, exploration_std_rad: 0.0, value: 0.0, td_error: None }
    }
    fn end_trial(&mut self, _e: TrialEnd) {}
    fn policy_mean(&self, x: State) -> f32 { (self.0 + self.1 * x[0] + self.2 * x[1]).clamp(-0.7, 0.7) }
}

fn main() {
    let scale: f32 = std::env::args().nth(1).map(|a| a.parse().unwrap()).unwrap_or(1.0);
    let vs: Vec<f64> = std::env::args().skip(2).map(|a| a.parse().unwrap()).collect();
    let mut best = (0u32, 0.0, 0.0, 0.0, 0.0);
    for &v0 in &vs {
    for a in [-0.4f32, -0.2, 0.0, 0.2, 0.4, 0.6] {
        for b in [-6.0f32, -3.0, 0.0, 3.0, 6.0] {
            for c in [-1.5f32, -0.75, 0.0, 0.75, 1.5] {
                let step = InitialStep { forward_velocity_m_s: v0, theta_act_rad: [a, a], ..Default::default() };
                let mut cfg = ControllerConfig::five_link();
                cfg.gait.steps_per_trial = Some(50);
                cfg.servo.hip.k_nm_per_rad *= scale; cfg.servo.swing_knee.k_nm_per_rad *= scale; cfg.servo.stance_knee.k_nm_per_rad *= scale;
                cfg.servo.hip.b_nm_s_per_rad *= scale.sqrt(); cfg.servo.swing_knee.b_nm_s_per_rad *= scale.sqrt(); cfg.servo.stance_knee.b_nm_s_per_rad *= scale.sqrt();
                cfg.servo.torque_limit_nm = [50.0; 4];
                let (rec, _, robot) = walk_once(RobotModel::five_link(), 0.0, cfg, Lin(a, b, c), &step, 40.0).unwrap();
                let secs = rec.sections.len() as u32;
                if secs > best.0 { best = (secs, v0, a as f64, b as f64, c as f64); }
                if secs >= 12 { println!("v0 {v0} a {a} b {b} c {c}: sections {secs} steps {} {:?} x {:.2}", rec.steps, rec.outcome, robot.world().state().q[0]); }
            }
        }
    }
    }
    println!("best {best:?}");
}
