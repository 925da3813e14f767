//! Probe: one learning run of the 5-link robot, printed trial by trial.
//!
//! `cargo run --release -p footfall-sim --example explore_learn -- SEED V0_M_S TRIALS [GAMMA] [GAIN_SCALE]`
//!
//! Environment overrides for probing free choices (docs/choices.md, "Learning on this plant"): `ALPHA`, `BETA`,
//! `PINIT`, `PINIT_MAP`, `LAMBDA` (value and policy), `LAMBDA_MAP`, `DECAY`, `SIGDECAY`,
//! `SIGMIN`, `SH`/`SS`/`ST` (hip, swing-knee, stance-knee
//! gain scales), `TLIM` (torque limit, N·m), `ADAPT` (timing adaptation on), `OMEGA` (rad/s), `DUMP` (print V and A on a grid).
use footfall_firmware::controller::{Controller, ControllerConfig};
use footfall_firmware::learner::{Learner, LearnerConfig, Models};
use footfall_sim::experiments::walk::{InitialStep, ground_sim, run_trial};
use footfall_sim::model::RobotModel;
use footfall_sim::robot::SimRobot;

fn main() {
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().unwrap())
        .collect();
    let (seed, v0, trials) = (args[0] as u64, args[1], args[2] as u32);
    let gamma = args.get(3).copied().unwrap_or(0.9) as f32;
    let env = |k: &str, d: f32| {
        std::env::var(k)
            .ok()
            .map(|v| v.parse::<f32>().unwrap())
            .unwrap_or(d)
    };
    let scale = args.get(4).copied().unwrap_or(1.0) as f32;
    let mut cfg = ControllerConfig::five_link();
    let (sh, ss, st) = (env("SH", scale), env("SS", scale), env("ST", scale));
    cfg.servo.hip.k_nm_per_rad *= sh;
    cfg.servo.swing_knee.k_nm_per_rad *= ss;
    cfg.servo.stance_knee.k_nm_per_rad *= st;
    // BLIN: damping scaled like the stiffness (gains read per degree), else by its square root.
    let bs = |s: f32| {
        if std::env::var("BLIN").is_ok() {
            s
        } else {
            s.sqrt()
        }
    };
    cfg.servo.hip.b_nm_s_per_rad *= bs(sh);
    cfg.servo.swing_knee.b_nm_s_per_rad *= bs(ss);
    cfg.servo.stance_knee.b_nm_s_per_rad *= bs(st);
    cfg.servo.torque_limit_nm = [env("TLIM", 50.0); 4];
    if std::env::var("ADAPT").is_ok() {
        cfg.oscillator = footfall_firmware::oscillator::OscillatorConfig::five_link_adaptive();
    }
    cfg.oscillator.omega_init_rad_s = env("OMEGA", cfg.oscillator.omega_init_rad_s);
    let step = InitialStep {
        forward_velocity_m_s: v0,
        ..Default::default()
    };
    let model = RobotModel::five_link();
    let mut robot = SimRobot::new(ground_sim(model.clone(), 0.0, step.state(&model, 0.0))).unwrap();
    let mut lc = LearnerConfig {
        seed,
        gamma,
        ..Default::default()
    };
    lc.alpha = env("ALPHA", lc.alpha);
    lc.beta = env("BETA", lc.beta);
    lc.state_grid.p_init = env("PINIT", lc.state_grid.p_init);
    lc.map_grid.p_init = env("PINIT_MAP", lc.map_grid.p_init);
    lc.state_grid.forgetting = env("LAMBDA", lc.state_grid.forgetting);
    lc.exploration.decay_trials = env("DECAY", lc.exploration.decay_trials as f32) as u32;
    lc.exploration.min_std_rad = env("SIGMIN", lc.exploration.min_std_rad);
    lc.exploration.decay_std_rad = env("SIGDECAY", lc.exploration.decay_std_rad);
    lc.map_grid.forgetting = env("LAMBDA_MAP", lc.map_grid.forgetting);
    let learner = Learner::new(lc, Models::new_boxed(&lc).unwrap()).unwrap();
    let mut c = Controller::new(cfg, learner);
    let t0 = std::time::Instant::now();
    for trial in 1..=trials {
        robot.set_state(step.state(&model, 0.0)).unwrap();
        c.reset_fault();
        let rec = run_trial(&mut robot, &mut c, step.trial_start(), 60.0, |_| {}).unwrap();
        let acts: Vec<String> = rec
            .sections
            .iter()
            .take(6)
            .map(|(x, u)| format!("({:.2},{:.2})->{:.2}", x[0], x[1], u))
            .collect();
        println!(
            "trial {trial:3} steps {:3} reward {:6.2} {:?} t {:.1} acts {}",
            rec.steps,
            rec.total_reward,
            rec.outcome,
            rec.duration_s,
            acts.join(" ")
        );
    }
    eprintln!("wall {:.1}s", t0.elapsed().as_secs_f64());
    if std::env::var("DUMP").is_ok() {
        let m = c.placement().models();
        for dd in [-0.9f32, -0.6, -0.4, -0.2, 0.0, 0.2, 0.4] {
            let mut line = format!("ddot {dd:5.2}: ");
            for d in [-0.15f32, -0.1, -0.05, 0.0, 0.05, 0.1, 0.15] {
                let x = footfall_firmware::learner::state(d, dd);
                line += &format!(
                    "V {:5.2} A {:5.2} | ",
                    m.value.predict(&x)[0],
                    m.policy.predict(&x)[0]
                );
            }
            eprintln!("{line}");
        }
    }
}
