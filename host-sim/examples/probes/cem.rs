//! Probe: cross-entropy search over linear foot-placement policies and the initial speed.
//!
//! `cargo run --release -p footfall-sim --example probe_cem -- GAIN_SCALE [OMEGA_RAD_S]`
//! prints, per generation, the most half cycles survived and the distance walked. `NOISE=σ` adds
//! the exploration noise σ·n of eq. (14) to every action and scores a policy by its mean over 8
//! noisy runs.
use footfall_firmware::controller::ControllerConfig;
use footfall_firmware::learner::{Decision, FootPlacement, State, TrialEnd};
use footfall_sim::experiments::walk::{InitialStep, walk_once};
use footfall_sim::model::RobotModel;
use rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

struct Lin([f32; 6], f32, rand_xoshiro::Xoshiro256PlusPlus);
impl FootPlacement for Lin {
    fn start_trial(&mut self) {}
    fn section(&mut self, x: State, _r: Option<f32>) -> Decision {
        let n: f32 = StandardNormal.sample(&mut self.2);
        Decision::fixed((self.policy_mean(x) + self.1 * n).clamp(-0.7, 0.7))
    }
    fn end_trial(&mut self, _e: TrialEnd) {}
    fn policy_mean(&self, x: State) -> f32 {
        let p = self.0;
        (p[0] + p[1] * x[0] * 10.0 + p[2] * x[1] + p[3] * x[0] * x[1] * 10.0).clamp(-0.7, 0.7)
    }
    fn work(&mut self) {}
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
    // NOISE: mean half cycles over 8 noisy runs (exploration σ), else one clean run.
    let noise: f32 = std::env::var("NOISE")
        .ok()
        .map(|v| v.parse().unwrap())
        .unwrap_or(0.0);
    let runs: u32 = if noise > 0.0 { 8 } else { 1 };
    let (mut n, mut x) = (0, 0.0);
    for r in 0..runs {
        let lin = Lin(
            *p,
            noise,
            rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(u64::from(r)),
        );
        let (rec, _, robot) =
            walk_once(RobotModel::five_link(), 0.0, cfg, lin, &step, 60.0).unwrap();
        n += rec.sections.len() as u32;
        x += robot.world().state().q[0];
    }
    (n / runs, x / f64::from(runs))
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
