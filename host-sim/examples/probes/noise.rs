//! Probe: the share of 50-step trials of the 5-link robot under a constant θ_act plus the
//! paper's exploration noise σ·n (eq. 14), per gain scale (docs/choices.md, "Learning on this plant").
//!
//! `cargo run --release -p footfall-sim --example probe_noise -- GAIN_SCALE THETA [V0]`
//!
//! Environment: `SH`/`SS`/`ST` (hip, swing-knee, stance-knee gain scales), `OMEGA`, `ADAPT`,
//! `RESET` with `KPHI` and `PHIBAR` (phase resetting alone), `KNEE_VIA`/`HIP_VIA` (via-point
//! phases, units of π), `SHOW=STD,SEED` (print one run's sections).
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
    fn work(&mut self) {}
}

fn main() {
    let a: Vec<f32> = std::env::args()
        .skip(1)
        .map(|x| x.parse().unwrap())
        .collect();
    let (scale, theta) = (a[0], a[1]);
    let v0 = a.get(2).copied().unwrap_or(0.3) as f64;
    let mut cfg = ControllerConfig::five_link();
    let envs = |k: &str| std::env::var(k).ok().map_or(scale, |v| v.parse().unwrap());
    // SH / SS / ST: per-joint-group gain scales (hips, swing knee, stance knee), else GAIN_SCALE.
    for (g, sc) in [
        (&mut cfg.servo.hip, envs("SH")),
        (&mut cfg.servo.swing_knee, envs("SS")),
        (&mut cfg.servo.stance_knee, envs("ST")),
    ] {
        g.k_nm_per_rad *= sc;
        g.b_nm_s_per_rad *= sc.sqrt();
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
    // RESET: adaptive phase resetting alone (eqs. 3-4, K_φ = KPHI, φ̄ offset PHIBAR rad).
    if std::env::var("RESET").is_ok() {
        cfg.oscillator.reset_phase = true;
        cfg.oscillator.k_phi = env("KPHI", 0.3);
        let off = env("PHIBAR", 0.0);
        cfg.oscillator.phi_bar_init_rad = [std::f32::consts::PI + off, off];
    }
    let pattern = FiveLinkPatternConfig {
        knee_via_phase_rad: env("KNEE_VIA", 0.5) * std::f32::consts::PI,
        hip_via_phase_rad: env("HIP_VIA", 0.7) * std::f32::consts::PI,
        ..Default::default()
    };
    cfg.pattern = Pattern::FiveLink(FiveLinkPattern::new(pattern).unwrap());
    if let Ok(spec) = std::env::var("SHOW") {
        // "STD,SEED": the section states and actions of one noisy run.
        let v: Vec<f32> = spec.split(',').map(|x| x.parse().unwrap()).collect();
        let step = InitialStep {
            forward_velocity_m_s: v0,
            theta_act_rad: [theta; 2],
            ..Default::default()
        };
        let rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(v[1] as u64);
        let p = Noisy {
            theta,
            std: v[0],
            rng,
        };
        let (rec, _, robot) = walk_once(RobotModel::five_link(), 0.0, cfg, p, &step, 60.0).unwrap();
        for (i, (x, u)) in rec.sections.iter().enumerate() {
            println!(
                "section {i:2}: d {:+.3} m, ddot {:+.3} m/s -> theta_act {:+.2}",
                x[0], x[1], u
            );
        }
        let st = robot.world().state();
        println!(
            "{:?} after {} steps; q {:?} qd {:?}",
            rec.outcome, rec.steps, st.q, st.qd
        );
        return;
    }
    print!("gain x{scale} theta {theta}:");
    for std in [0.0f32, 0.05, 0.1, 0.2, 0.3, 0.5] {
        let (mut ok, mut steps, mut dist) = (0, 0, 0.0);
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
            let (rec, _, robot) =
                walk_once(RobotModel::five_link(), 0.0, cfg, p, &step, 60.0).unwrap();
            ok += (rec.steps >= 50) as u32;
            steps += rec.steps;
            dist += robot.world().state().q[0] / 20.0;
        }
        print!(
            "  σ {std}: {ok:2}/20 ({:4.1} st {dist:4.1} m)",
            steps as f32 / 20.0
        );
    }
    println!();
}
