//! Probe: the 3-link robot of Section II-B at the paper's servo gains from a sweep of
//! starts, all at the paper's 0.2 m/s: the legs' angle apart in double support and the phase the
//! oscillator starts at. For each start, the four walks of II-B (fixed and adapted ω̂, on 1° and
//! 4° downhill) and whether each walks (no fall, ≥ 50 steps, ≥ 5 cm a step: `timing`'s rule).
//!
//! `cargo run --release -p footfall-sim --example probe_timing_start -- [GAIN_SCALE]`
//!
//! GAIN_SCALE multiplies the paper's k = 5, b = 0.1 (damping by its square root; default 1: the
//! paper's). Environment: `DURATION` (s, default 30). Prints one line per start:
//! `angle phase | fixed 1° | fixed 4° | adapted 1° | adapted 4° | paper's pattern?`, then the
//! starts that give the paper's four outcomes (fixed walks on 1° and falls on 4°, the adaptation
//! walks on both) and those where all four walk.
use footfall_sim::experiments::timing::{
    MIN_ADVANCE_PER_STEP_M, THREE_LINK_START_VELOCITY_M_S, three_link_controller,
    walk_three_link_with,
};
use footfall_sim::experiments::walk::InitialStep;

fn main() {
    let scale: f32 = std::env::args()
        .nth(1)
        .map_or(1.0, |a| a.parse().expect("a gain scale"));
    let duration_s: f64 = std::env::var("DURATION")
        .ok()
        .map_or(30.0, |v| v.parse().expect("seconds"));
    let (mut paper, mut all) = (Vec::new(), Vec::new());
    for a in 1..=16 {
        let angle_rad = 0.025 * f64::from(a);
        for p in 0..25 {
            let phase_rad = 0.25 * p as f32;
            let mut walks = [false; 4];
            let mut line = format!("{angle_rad:5.3} {phase_rad:4.2}");
            for (k, (adaptive, slope_deg)) in
                [(false, 1.0f64), (false, 4.0), (true, 1.0), (true, 4.0)]
                    .into_iter()
                    .enumerate()
            {
                let config = three_link_controller(adaptive, scale);
                let start = InitialStep {
                    inter_leg_angle_rad: angle_rad,
                    forward_velocity_m_s: THREE_LINK_START_VELOCITY_M_S,
                    phase_rad,
                    theta_act_rad: [0.0, 0.0],
                };
                let r = walk_three_link_with(config, &start, slope_deg.to_radians(), duration_s)
                    .expect("the walk runs")
                    .result;
                walks[k] = r.fell_at_s.is_none()
                    && r.steps >= 50
                    && r.distance_m >= MIN_ADVANCE_PER_STEP_M * f64::from(r.steps);
                line += &format!(
                    " | {:3} {:6.2} m {:>9}",
                    r.steps,
                    r.distance_m,
                    r.fell_at_s.map_or("up".into(), |t| format!("fell {t:.1}"))
                );
            }
            let pattern = walks == [true, false, true, true];
            println!("{line} | {}", if pattern { "paper" } else { "" });
            if pattern {
                paper.push((angle_rad, phase_rad));
            }
            if walks == [true; 4] {
                all.push((angle_rad, phase_rad));
            }
        }
    }
    println!(
        "the paper's four outcomes from {} starts: {paper:?}",
        paper.len()
    );
    println!("all four walk from {} starts: {all:?}", all.len());
}
