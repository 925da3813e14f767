//! Probe: how far the 5-link robot walks with a constant θ_act, over a grid of θ_act and the
//! initial speed, for servo-gain and push-off variants (docs/choices.md, "Learning on this plant").
//!
//! `cargo run --release -p footfall-sim --example probe_gait -- GAIN_SCALE`
//!
//! Environment: `BLIN` (damping scaled like the stiffness, i.e. the gains read per degree),
//! `KNEE_VIA` (push-off phase, units of π), `OMEGA` (rad/s), `LIMIT` (torque limit, N·m),
//! `STK` (extra stance-knee stiffness scale).
use footfall_firmware::controller::Controller;
use footfall_firmware::controller::{ControllerConfig, Outcome, Pattern};
use footfall_firmware::learner::{Decision, FootPlacement, State, TrialEnd};
use footfall_firmware::trajectory::{FiveLinkPattern, FiveLinkPatternConfig};
use footfall_hal::types::Command;
use footfall_sim::experiments::walk::{InitialStep, ground_sim, run_trial, walk_once};
use footfall_sim::model::RobotModel;
use footfall_sim::robot::SimRobot;

struct Constant(f32);
impl FootPlacement for Constant {
    fn start_trial(&mut self) {}
    fn section(&mut self, _x: State, _r: Option<f32>) -> Decision {
        Decision::fixed(self.0)
    }
    fn end_trial(&mut self, _e: TrialEnd) {}
    fn policy_mean(&self, _x: State) -> f32 {
        self.0
    }
    fn work(&mut self) {}
}

fn env(k: &str, d: f32) -> f32 {
    std::env::var(k)
        .ok()
        .map(|v| v.parse().unwrap())
        .unwrap_or(d)
}

fn main() {
    let scale: f32 = std::env::args().nth(1).unwrap().parse().unwrap();
    let bs = if std::env::var("BLIN").is_ok() {
        scale
    } else {
        scale.sqrt()
    };
    let mut cfg = ControllerConfig::five_link();
    cfg.oscillator.omega_init_rad_s = env("OMEGA", 8.0);
    cfg.gait.steps_per_trial = Some(50);
    for g in [
        &mut cfg.servo.hip,
        &mut cfg.servo.swing_knee,
        &mut cfg.servo.stance_knee,
    ] {
        g.k_nm_per_rad *= scale;
        g.b_nm_s_per_rad *= bs;
    }
    cfg.servo.stance_knee.k_nm_per_rad *= env("STK", 1.0);
    cfg.servo.torque_limit_nm = [env("LIMIT", 50.0); 4];
    let pattern = FiveLinkPatternConfig {
        knee_via_phase_rad: env("KNEE_VIA", 0.5) * std::f32::consts::PI,
        ..Default::default()
    };
    cfg.pattern = Pattern::FiveLink(FiveLinkPattern::new(pattern).unwrap());
    if let Ok(spec) = std::env::var("TRACE") {
        // "V0,ACT": torque statistics of one run: sign flips per second and mean |τ| per joint.
        let v: Vec<f64> = spec.split(',').map(|x| x.parse().unwrap()).collect();
        let step = InitialStep {
            forward_velocity_m_s: v[0],
            theta_act_rad: [v[1] as f32; 2],
            ..Default::default()
        };
        let model = RobotModel::five_link();
        let mut robot =
            SimRobot::new(ground_sim(model.clone(), 0.0, step.state(&model, 0.0))).unwrap();
        let mut c = Controller::new(cfg, Constant(v[1] as f32));
        let (mut flips, mut abs, mut last, mut n) = ([0u32; 4], [0f64; 4], [0f32; 4], 0u32);
        let rec = run_trial(&mut robot, &mut c, step.trial_start(), 60.0, |view| {
            if let Command::Torques(t) = view.command {
                for j in 0..4 {
                    if t.0[j] * last[j] < 0.0 {
                        flips[j] += 1;
                    }
                    abs[j] += t.0[j].abs() as f64;
                    last[j] = t.0[j];
                }
                n += 1;
            }
        })
        .unwrap();
        let secs = n as f64 / 1000.0;
        println!(
            "{:?} steps {} in {:.1} s",
            rec.outcome, rec.steps, rec.duration_s
        );
        for j in 0..4 {
            println!(
                "joint {j}: {:.0} flips/s, mean |tau| {:.2} N m",
                flips[j] as f64 / secs,
                abs[j] / n as f64
            );
        }
        return;
    }
    let acts = [-0.3f32, -0.1, 0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7];
    print!("v0\\act ");
    for a in acts {
        print!("{a:>11.1}");
    }
    println!();
    for v0 in [0.2, 0.3, 0.4, 0.5, 0.6] {
        print!("{v0:6.1} ");
        for a in acts {
            let step = InitialStep {
                forward_velocity_m_s: v0,
                theta_act_rad: [a; 2],
                ..Default::default()
            };
            let (rec, _, robot) =
                walk_once(RobotModel::five_link(), 0.0, cfg, Constant(a), &step, 60.0).unwrap();
            let x = robot.world().state().q[0];
            let tag = match rec.outcome {
                None => "T",
                Some(Outcome::Success) => "S",
                Some(Outcome::Fell) => "F",
                Some(_) => "J",
            };
            if std::env::var("LONG").is_ok() {
                print!(
                    " {tag}{:>2}st/{:>2}sec {:4.1}m {:4.1}s|",
                    rec.steps,
                    rec.sections.len(),
                    x,
                    rec.duration_s
                );
            } else {
                print!("{:>4}{}{:+5.2}", rec.sections.len(), tag, x);
            }
        }
        println!();
    }
}
