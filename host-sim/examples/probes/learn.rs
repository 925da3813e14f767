//! Probe: one learning run of the 5-link robot, printed trial by trial, from the `learn`
//! defaults (`LearnConfig::section_iv_a()`, the same seed mixing as `learn --seed-base SEED`).
//!
//! `cargo run --release -p footfall-sim --example probe_learn -- SEED TRIALS`
//!
//! Environment overrides for probing free choices (docs/choices.md, "Learning on this plant"):
//! `ALPHA`, `BETA`, `GAMMA`, `PINIT`, `PINIT_MAP`, `LAMBDA` (value and policy), `LAMBDA_MAP`, `LAMBDA_POL`/`PINIT_POL` (the policy alone),
//! `DECAY`, `SIGDECAY`, `SIGMIN`, `GAIN` (servo gain scale), `V0` (initial step, m/s), `ADAPT`
//! (timing adaptation on), `OMEGA` (rad/s), `DUMP` (print V and A on a grid).
use footfall_firmware::controller::Controller;
use footfall_firmware::learner::{Learner, Models};
use footfall_sim::experiments::learn::LearnConfig;
use footfall_sim::experiments::walk::{ground_sim, run_trial};
use footfall_sim::robot::SimRobot;

fn main() {
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().unwrap())
        .collect();
    let (seed, trials) = (args[0] as u64, args[1] as u32);
    let env = |k: &str, d: f32| {
        std::env::var(k)
            .ok()
            .map(|v| v.parse::<f32>().unwrap())
            .unwrap_or(d)
    };
    let mut config = LearnConfig::section_iv_a();
    if let Ok(v) = std::env::var("GAIN") {
        config = config.with_servo_gain_scale(v.parse().unwrap()).unwrap();
    }
    let mut cfg = config.controller;
    if std::env::var("ADAPT").is_ok() {
        cfg.oscillator = footfall_firmware::oscillator::OscillatorConfig::five_link_adaptive();
    }
    cfg.oscillator.omega_init_rad_s = env("OMEGA", cfg.oscillator.omega_init_rad_s);
    let mut step = config.initial_step;
    if let Ok(v) = std::env::var("V0") {
        step.forward_velocity_m_s = v.parse().unwrap();
    }
    let model = config.model.clone();
    let mut robot = SimRobot::new(ground_sim(model.clone(), 0.0, step.state(&model, 0.0))).unwrap();
    let mut lc = config.learner_for(seed);
    lc.gamma = env("GAMMA", lc.gamma);
    lc.alpha = env("ALPHA", lc.alpha);
    lc.beta = env("BETA", lc.beta);
    lc.state_grid.p_init = env("PINIT", lc.state_grid.p_init);
    lc.map_grid.p_init = env("PINIT_MAP", lc.map_grid.p_init);
    lc.state_grid.forgetting = env("LAMBDA", lc.state_grid.forgetting);
    lc.exploration.decay_trials = env("DECAY", lc.exploration.decay_trials as f32) as u32;
    lc.exploration.min_std_rad = env("SIGMIN", lc.exploration.min_std_rad);
    lc.exploration.decay_std_rad = env("SIGDECAY", lc.exploration.decay_std_rad);
    lc.map_grid.forgetting = env("LAMBDA_MAP", lc.map_grid.forgetting);
    let mut models = Models::new_boxed(&lc).unwrap();
    let mut policy_grid = lc.state_grid;
    policy_grid.forgetting = env("LAMBDA_POL", policy_grid.forgetting);
    policy_grid.p_init = env("PINIT_POL", policy_grid.p_init);
    models.policy.reset(policy_grid).unwrap();
    let learner = Learner::resume(lc, models, 0);
    let mut c = Controller::new(cfg, learner);
    let t0 = std::time::Instant::now();
    for trial in 1..=trials {
        robot.set_state(step.state(&model, 0.0)).unwrap();
        c.reset_fault();
        c.placement_mut().set_trials(trial - 1);
        let rec = run_trial(&mut robot, &mut c, step.trial_start(), 60.0, |_| {}).unwrap();
        let acts: Vec<String> = rec
            .sections
            .iter()
            .take(6)
            .map(|(x, u)| format!("({:.2},{:.2})->{:.2}", x[0], x[1], u))
            .collect();
        let probe = {
            let m = c.placement().models();
            let at = |d, dd| m.policy.predict(&footfall_firmware::learner::state(d, dd))[0];
            format!(
                "A(x0) {:.3} A(x1) {:.3}",
                at(0.043, -0.096),
                at(0.025, -0.36)
            )
        };
        println!(
            "trial {trial:3} steps {:3} reward {:6.2} {:?} t {:.1} {probe} acts {}",
            rec.steps,
            rec.total_reward,
            rec.outcome,
            rec.duration_s,
            acts.join(" ")
        );
        if std::env::var("GRAD").is_ok_and(|v| v.split(',').any(|t| t == trial.to_string())) {
            let m = c.placement().models();
            for w in rec.sections.windows(2) {
                let (x, u) = (
                    footfall_firmware::learner::state(w[0].0[0], w[0].0[1]),
                    w[0].1,
                );
                let x1 = footfall_firmware::learner::state(w[1].0[0], w[1].0[1]);
                let a = m.policy.predict(&x)[0];
                let (v1, dv) = m.value.predict_with_jacobian(&x1);
                let (f, df) = m
                    .map
                    .predict_with_jacobian(&nalgebra::Vector3::new(x[0], x[1], a));
                let (fu, _) = m
                    .map
                    .predict_with_jacobian(&nalgebra::Vector3::new(x[0], x[1], u));
                eprintln!(
                    "  x ({:.3},{:.3}) u {u:.3} A {a:.3} -> x' ({:.3},{:.3}) f(x,u) ({:.3},{:.3}) f(x,A) ({:.3},{:.3}) df/du ({:.3},{:.3}) V(x') {:.3} dV/dx' ({:.2},{:.2}) step {:.4}",
                    x[0],
                    x[1],
                    x1[0],
                    x1[1],
                    fu[0],
                    fu[1],
                    f[0],
                    f[1],
                    df[(0, 2)],
                    df[(1, 2)],
                    v1[0],
                    dv[(0, 0)],
                    dv[(0, 1)],
                    lc.alpha * (dv[(0, 0)] * df[(0, 2)] + dv[(0, 1)] * df[(1, 2)])
                );
            }
        }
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
