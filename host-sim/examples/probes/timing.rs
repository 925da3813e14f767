//! Probe: the 3-link robot of Section II-B under the sinusoid (eqs. 5–6) on 1° and 4° downhill,
//! with and without the timing adaptation, for servo gain scales (× the paper's k = 5, b = 0.1)
//! and start speeds.
//!
//! `cargo run --release -p footfall-sim --example probe_timing -- [SCALE…]`
//!
//! Environment: `V0` (start speed, m/s; the paper's 0.2), `DURATION` (s, 60), `KPHI`, `KOMEGA`
//! (adaptation gains; the paper's 0.3).
use footfall_sim::experiments::timing::{
    three_link_controller, three_link_start, walk_three_link_with,
};

fn main() {
    let env = |k: &str, d: f64| {
        std::env::var(k)
            .ok()
            .map(|v| v.parse::<f64>().unwrap())
            .unwrap_or(d)
    };
    let scales: Vec<f32> = std::env::args()
        .skip(1)
        .map(|a| a.parse().unwrap())
        .collect();
    let scales = if scales.is_empty() { vec![1.0] } else { scales };
    for scale in scales {
        let mut line = format!("×{scale:<5}");
        for adaptive in [false, true] {
            for slope_deg in [1.0f64, 4.0] {
                let mut config = three_link_controller(adaptive, scale);
                if adaptive {
                    config.oscillator.k_phi =
                        env("KPHI", f64::from(config.oscillator.k_phi)) as f32;
                    config.oscillator.k_omega =
                        env("KOMEGA", f64::from(config.oscillator.k_omega)) as f32;
                }
                let mut start = three_link_start(&config);
                start.forward_velocity_m_s = env("V0", start.forward_velocity_m_s);
                let run = walk_three_link_with(
                    config,
                    &start,
                    slope_deg.to_radians(),
                    env("DURATION", 60.0),
                )
                .unwrap();
                let r = &run.result;
                line += &format!(
                    " | {}{slope_deg}°: {:3} steps {:6.2} m {}",
                    if adaptive { "adapt " } else { "fixed " },
                    r.steps,
                    r.distance_m,
                    r.fell_at_s
                        .map_or("walked".into(), |t| format!("fell {t:.1}s"))
                );
            }
        }
        println!("{line}");
    }
}
