//! Diagnostic trace.
use footfall_firmware::controller::{Controller, ControllerConfig, FixedPlacement};
use footfall_sim::experiments::walk::{InitialStep, ground_sim, run_trial};
use footfall_sim::model::RobotModel;
use footfall_sim::robot::SimRobot;

fn main() {
    let args: Vec<f64> = std::env::args().skip(1).map(|a| a.parse().unwrap()).collect();
    let (theta, v0) = (args[0] as f32, args[1]);
    let step = InitialStep { forward_velocity_m_s: v0, theta_act_rad: [theta, theta], ..Default::default() };
    let model = RobotModel::five_link();
    let mut robot = SimRobot::new(ground_sim(model.clone(), 0.0, step.state(&model, 0.0))).unwrap();
    let mut c = Controller::new(ControllerConfig::five_link(), FixedPlacement { theta_act_rad: theta });
    let mut n = 0;
    let rec = run_trial(&mut robot, &mut c, step.trial_start(), 3.0, |v| {
        n += 1;
        if n % 20 == 0 {
            let s = v.robot.world().state();
            let f = v.robot.world().contact_forces();
            let cmd = match v.command { footfall_hal::types::Command::Torques(t) => t.0, _ => [0.0; 4] };
            println!("t {:.3} phi {:.2} x {:.3} z {:.3} xd {:.2} q [{:.2} {:.2} {:.2} {:.2}] tau [{:.2} {:.2} {:.2} {:.2}] F [{:.1} {:.1}]",
                v.robot.time_s(), v.phase_rad, s.q[0], s.q[1], s.qd[0], s.q[2], s.q[3], s.q[4], s.q[5], cmd[0], cmd[1], cmd[2], cmd[3], f[0].normal_n, f[1].normal_n);
        }
    }).unwrap();
    println!("{:?} {:?}", rec.outcome, rec.touchdowns);
}
