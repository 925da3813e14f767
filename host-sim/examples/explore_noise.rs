//! Probe: the share of 50-step trials of the 5-link robot under a constant θ_act plus the
//! paper's exploration noise σ·n (eq. 14), per gain scale (docs/choices.md, "Open").
//!
//! `cargo run --release -p footfall-sim --example explore_noise -- GAIN_SCALE THETA [V0]`
use footfall_firmware::controller::{ControllerConfig, Pattern};
use footfall_firmware::learner::{Decision, FootPlacement, State, TrialEnd};
use footfall_firmware::trajectory::{FiveLinkPattern, FiveLinkPatternConfig};
use footfall_sim::experiments::walk::{InitialStep, walk_once};
use footfall_sim::model::RobotModel;
use rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

struct Noisy {
    theta: f32,
    std: f32,
    rng: rand_xoshiro::Xoshiro256PlusPlus,
}
impl FootPlacement for Noisy {
    fn start_trial(&mut self) {}
    fn section(&mut self, _x: State, _r: Option<f32>) -> Decision {
        let n: f32 = StandardNormal.sample(&mut self.rng);
        Decision::fixed((self.theta + self.std * n).clamp(-0.7, 0.7))
    }
    fn end_trial(&mut self, _e: TrialEnd) {}
    fn policy_mean(&self, _x: State) -> f32 {
        self.theta
    }
}

fn main() {
    let a: Vec<f32> = std::env::args()
        .skip(1)
        .map(|x| x.parse().unwrap())
        .collect();
    let (scale, theta) = (a[0], a[1]);
    let v0 = a.get(2).copied().unwrap_or(0.3) as f64;
    let mut cfg = ControllerConfig::five_link();
    for g in [
        &mut cfg.servo.hip,
        &mut cfg.servo.swing_knee,
        &mut cfg.servo.stance_knee,
    ] {
        g.k_nm_per_rad *= scale;
        g.b_nm_s_per_rad *= scale.sqrt();
    }
    cfg.servo.torque_limit_nm = [50.0; 4];
    let env = |k: &str, d: f32| {
        std::env::var(k)
            .ok()
            .map(|v| v.parse().unwrap())
            .unwrap_or(d)
    };
    cfg.oscillator.omega_init_rad_s = env("OMEGA", 8.0);
    if std::env::var("ADAPT").is_ok() {
        cfg.oscillator = footfall_firmware::oscillator::OscillatorConfig::five_link_adaptive();
    }
    let pattern = FiveLinkPatternConfig {
        knee_via_phase_rad: env("KNEE_VIA", 0.5) * std::f32::consts::PI,
        hip_via_phase_rad: env("HIP_VIA", 0.7) * std::f32::consts::PI,
        ..Default::default()
    };
    cfg.pattern = Pattern::FiveLink(FiveLinkPattern::new(pattern).unwrap());
    print!("gain x{scale} theta {theta}:");
    for std in [0.0f32, 0.05, 0.1, 0.2, 0.3, 0.5] {
        let (mut ok, mut steps) = (0, 0);
        for seed in 0..20 {
            let step = InitialStep {
                forward_velocity_m_s: v0,
                theta_act_rad: [theta; 2],
                ..Default::default()
            };
            let p = Noisy {
                theta,
                std,
                rng: rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed),
            };
            let (rec, _, _) = walk_once(RobotModel::five_link(), 0.0, cfg, p, &step, 60.0).unwrap();
            ok += (rec.steps >= 50) as u32;
            steps += rec.steps;
        }
        print!("  σ {std}: {ok:2}/20 ({:4.1} st)", steps as f32 / 20.0);
    }
    println!();
}
