//! The simulator's side of the flight recorder (the `footfall-log` crate): the same channels as
//! the runner on a robot, plus the simulator's true state in every `/tick`, so a robot's run and
//! a simulated one open side by side (`footfall-sim simulate --log`, `learn --log-trials`).
//!
//! Simulated time stands for the controller's clock: a tick at t s is logged at t·10⁶ µs.

use footfall_log::{Record, RunRecord, Truth};

use crate::robot::SimRobot;

/// The simulator's true state now: each joint, the hip's position and velocity.
pub fn truth(robot: &SimRobot) -> Truth {
    let state = robot.world().state();
    Truth {
        joints: robot.true_joints().map(|j| [j.angle_rad, j.velocity_rad_s]),
        hip_m: [state.q[0] as f32, state.q[1] as f32],
        hip_velocity_m_s: [state.qd[0] as f32, state.qd[1] as f32],
    }
}

/// The simulated time `time_s` as the log's µs.
pub fn t_us(time_s: f64) -> u64 {
    (time_s * 1.0e6).round().max(0.0) as u64
}

/// The `/run` record of a simulated run of `robot` (a built-in name or a robot file) on a
/// slope of `slope_deg`.
pub fn run_record(robot: &str, slope_deg: f64, period_s: f64, t_us: u64) -> Record {
    Record::Run(RunRecord {
        t_us,
        writer: concat!("footfall-sim ", env!("CARGO_PKG_VERSION")).into(),
        robot: robot.into(),
        slope_deg,
        period_us: (period_s * 1.0e6).round() as u64,
    })
}
