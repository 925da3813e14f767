//! Probe: a learned 5-link policy on a downhill slope with the timing adaptation of Section IV-B,
//! under other oscillator settings.
//!
//! `cargo run --release -p footfall-sim --example probe_timing5 -- POLICY.bin [SLOPE_DEG…]`
//!
//! Environment: `KOMEGA`, `KPHI` (adaptation gains; the paper's 0.3), `PHIL`, `PHIR` (initial φ̄
//! of the left and right legs, rad), `FIXED` (no adaptation), `DURATION` (s, 60), `TRACE` (ω̂ at
//! every touchdown), `KC`, `DC`, `MU` (contact stiffness N/m, dissipation s/m, friction).
use footfall_sim::contact::ContactParams;
use footfall_sim::experiments::learn::LearnConfig;
use footfall_sim::experiments::timing::{learned_controller, load_policy, walk_learned_with};

fn main() {
    let env = |k: &str, d: f32| {
        std::env::var(k)
            .ok()
            .map(|v| v.parse::<f32>().unwrap())
            .unwrap_or(d)
    };
    let args: Vec<String> = std::env::args().skip(1).collect();
    let learn = LearnConfig::section_iv_a();
    let policy = load_policy(std::path::Path::new(&args[0]), &learn).unwrap();
    let slopes: Vec<f64> = args[1..].iter().map(|a| a.parse().unwrap()).collect();
    let slopes = if slopes.is_empty() { vec![1.0] } else { slopes };
    for slope_deg in slopes {
        let mut config = learned_controller(&learn.controller, std::env::var("FIXED").is_err());
        let osc = &mut config.oscillator;
        osc.k_omega = env("KOMEGA", osc.k_omega);
        osc.k_phi = env("KPHI", osc.k_phi);
        osc.phi_bar_init_rad = [
            env("PHIL", osc.phi_bar_init_rad[0]),
            env("PHIR", osc.phi_bar_init_rad[1]),
        ];
        let duration = f64::from(env("DURATION", 60.0));
        // Only what is set: a default pushed through f32 (μ 0.8 → 0.800000012) is another ground.
        let d = ContactParams::default();
        let set = |k: &str, v: f64| std::env::var(k).map_or(v, |s| s.parse().unwrap());
        let contact = ContactParams {
            stiffness_n_per_m: set("KC", d.stiffness_n_per_m),
            dissipation_s_per_m: set("DC", d.dissipation_s_per_m),
            friction_coefficient: set("MU", d.friction_coefficient),
            ..d
        };
        let contact = (contact != d).then_some(contact);
        let run = walk_learned_with(
            &learn,
            config,
            &policy,
            slope_deg.to_radians(),
            contact,
            duration,
        )
        .unwrap();
        let r = &run.result;
        println!(
            "{slope_deg:4.1}° steps {:4} {:>8} {:6.1} s ω̂ {:5.2} rad/s {:6.2} m, step {:.3} s",
            r.steps,
            r.outcome,
            r.duration_s,
            r.final_omega_rad_s,
            r.distance_m,
            r.mean_step_period_s.unwrap_or(f64::NAN)
        );
        for leg in [
            footfall_hal::types::Leg::Left,
            footfall_hal::types::Leg::Right,
        ] {
            let (sin, cos) = run
                .touchdowns
                .iter()
                .skip(10)
                .filter(|t| t.leg == leg)
                .map(|t| t.phase_rad)
                .fold((0.0f32, 0.0f32), |(s, c), p| (s + p.sin(), c + p.cos()));
            println!(
                "  {leg:?} touchdowns at φ ≈ {:.3} rad",
                sin.atan2(cos).rem_euclid(std::f32::consts::TAU)
            );
        }
        if std::env::var("TRACE").is_ok() {
            let w: Vec<String> = run
                .omega
                .iter()
                .step_by(50)
                .map(|(t, w)| format!("{t:.1}:{w:.2}"))
                .collect();
            println!("  ω̂ {}", w.join(" "));
        }
    }
}
