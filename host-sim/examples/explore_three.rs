//! 3-link timing sanity check.
use footfall_firmware::controller::{ControllerConfig, FixedPlacement};
use footfall_firmware::oscillator::OscillatorConfig;
use footfall_sim::experiments::walk::{InitialStep, walk_once};
use footfall_sim::model::RobotModel;

fn main() {
    for slope_deg in [1.0f64, 4.0] {
        for adaptive in [false, true] {
            for v0 in [0.2] {
                let mut cfg = ControllerConfig::three_link();
                cfg.gait.steps_per_trial = None;
                if adaptive { cfg.oscillator = OscillatorConfig::three_link_adaptive(); }
                let phase: f32 = std::env::args().nth(1).map(|a| a.parse().unwrap()).unwrap_or(0.0);
                let step = InitialStep { forward_velocity_m_s: v0, phase_rad: phase, ..Default::default() };
                let model = RobotModel::three_link();
                let slope = slope_deg.to_radians();
                let mut st = footfall_sim::world::State::standing(&model, slope);
                let l = model.leg_length_m();
                st.qd[0] = v0; st.qd[2] = v0 / l; st.qd[3] = -v0 / l;
                st.q[2] = slope; st.q[3] = slope;
                let mut robot = footfall_sim::robot::SimRobot::new(footfall_sim::experiments::walk::ground_sim(model, slope, st)).unwrap();
                let mut c = footfall_firmware::controller::Controller::new(cfg, FixedPlacement { theta_act_rad: 0.0 });
                let rec = footfall_sim::experiments::walk::run_trial(&mut robot, &mut c, step.trial_start(), 60.0, |_| {}).unwrap();
                println!("slope {slope_deg} adaptive {adaptive} v0 {v0}: {:?} steps {} t {:.1} x {:.2} omega {:.2}", rec.outcome, rec.touchdowns.len(), rec.duration_s, robot.world().state().q[0], c.oscillator().omega_hat_rad_s());
            }
        }
    }
}
