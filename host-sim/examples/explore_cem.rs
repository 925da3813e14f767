//! Probe: cross-entropy search over linear foot-placement policies and the initial speed.
//!
//! `cargo run --release -p footfall-sim --example explore_cem -- GAIN_SCALE [OMEGA_RAD_S]`
//! prints, per generation, the most half cycles survived and the distance walked.
use footfall_firmware::controller::ControllerConfig;
use footfall_firmware::learner::{Decision, FootPlacement, State, TrialEnd};
use footfall_sim::experiments::walk::{InitialStep, walk_once};
use footfall_sim::model::RobotModel;
use rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

struct Lin([f32; 6]);
impl FootPlacement for Lin {
    fn start_trial(&mut self) {}
    fn section(&mut self, x: State, _r: Option<f32>) -> Decision {
        Decision::fixed(self.policy_mean(x))
    }
    fn end_trial(&mut self, _e: TrialEnd) {}
    fn policy_mean(&self, x: State) -> f32 {
        let p = self.0;
        (p[0] + p[1] * x[0] * 10.0 + p[2] * x[1] + p[3] * x[0] * x[1] * 10.0).clamp(-0.7, 0.7)
    }
}

fn score(p: &[f32; 6], scale: f32, omega: f32) -> (u32, f64) {
    let step = InitialStep {
        forward_velocity_m_s: (p[4] as f64).clamp(0.0, 1.0),
        theta_act_rad: [p[5].clamp(-0.7, 0.7); 2],
        ..Default::default()
    };
    let mut cfg = ControllerConfig::five_link();
    cfg.oscillator.omega_init_rad_s = omega;
    cfg.gait.steps_per_trial = Some(100);
    cfg.servo.hip.k_nm_per_rad *= scale;
    cfg.servo.swing_knee.k_nm_per_rad *= scale;
    cfg.servo.stance_knee.k_nm_per_rad *= scale;
    cfg.servo.hip.b_nm_s_per_rad *= scale.sqrt();
    cfg.servo.swing_knee.b_nm_s_per_rad *= scale.sqrt();
    cfg.servo.stance_knee.b_nm_s_per_rad *= scale.sqrt();
    cfg.servo.torque_limit_nm = [50.0; 4];
    let (rec, _, robot) =
        walk_once(RobotModel::five_link(), 0.0, cfg, Lin(*p), &step, 60.0).unwrap();
    (rec.sections.len() as u32, robot.world().state().q[0])
}

fn main() {
    let scale: f32 = std::env::args().nth(1).unwrap().parse().unwrap();
    let omega: f32 = std::env::args()
        .nth(2)
        .map(|a| a.parse().unwrap())
        .unwrap_or(8.0);
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(1);
    let mut mean = [0.0f32, 0.0, 0.0, 0.0, 0.4, 0.0];
    let mut std = [0.4f32, 0.5, 0.5, 0.5, 0.3, 0.3];
    for g in 0..15 {
        let mut pop: Vec<([f32; 6], u32, f64)> = (0..60)
            .map(|_| {
                let mut p = [0.0; 6];
                for i in 0..6 {
                    let n: f32 = StandardNormal.sample(&mut rng);
                    p[i] = mean[i] + std[i] * n;
                }
                let (s, x) = score(&p, scale, omega);
                (p, s, x)
            })
            .collect();
        pop.sort_by_key(|p| std::cmp::Reverse((p.1, p.2 as i64)));
        let elite = &pop[..10];
        for i in 0..6 {
            mean[i] = elite.iter().map(|e| e.0[i]).sum::<f32>() / 10.0;
            std[i] = (elite
                .iter()
                .map(|e| (e.0[i] - mean[i]).powi(2))
                .sum::<f32>()
                / 10.0)
                .sqrt()
                .max(0.02);
        }
        println!(
            "gen {g} best {} x {:.2} p {:?} mean {:?}",
            pop[0].1, pop[0].2, pop[0].0, mean
        );
    }
}
