//! Probe: which ground makes the 3-link robot of Section II-B, at the
//! paper's gains from `timing`'s start, fall on 4° at a fixed ω̂ while it walks with the
//! adaptation on 1° and 4° (Fig. 3 and 4). For each ground (stiffness k, dissipation d,
//! friction μ) the four walks of II-B, 60 s each (`DURATION`), by `timing`'s walking rule.
//!
//! `cargo run --release -p footfall-sim --example probe_timing_ground`
use footfall_sim::contact::ContactParams;
use footfall_sim::experiments::timing::{
    MIN_ADVANCE_PER_STEP_M, three_link_controller, three_link_start, walk_three_link_on,
};

fn main() {
    let duration_s: f64 = std::env::var("DURATION")
        .ok()
        .map_or(60.0, |v| v.parse().expect("seconds"));
    let base = ContactParams::default();
    let mut grounds = vec![("default".to_string(), base)];
    for k in [5.0e3, 1.0e4, 2.0e4, 1.0e5, 3.5e5] {
        grounds.push((
            format!("k = {k:.0e} N/m"),
            ContactParams {
                stiffness_n_per_m: k,
                ..base
            },
        ));
    }
    for d in [2.0, 5.0, 10.0, 40.0, 80.0] {
        grounds.push((
            format!("d = {d} s/m"),
            ContactParams {
                dissipation_s_per_m: d,
                ..base
            },
        ));
    }
    for mu in [0.3, 0.33, 0.35, 0.37, 0.4, 0.6] {
        grounds.push((
            format!("μ = {mu}"),
            ContactParams {
                friction_coefficient: mu,
                ..base
            },
        ));
    }
    println!("| ground | fixed 1° | fixed 4° | adapted 1° | adapted 4° | the paper's four |");
    println!("| --- | --- | --- | --- | --- | --- |");
    for (name, contact) in grounds {
        let mut line = format!("| {name} |");
        let mut walks = [false; 4];
        for (i, (adaptive, deg)) in [(false, 1.0f64), (false, 4.0), (true, 1.0), (true, 4.0)]
            .into_iter()
            .enumerate()
        {
            let config = three_link_controller(adaptive, 1.0);
            let start = three_link_start(&config);
            let r = walk_three_link_on(config, &start, deg.to_radians(), Some(contact), duration_s)
                .expect("the walk runs")
                .result;
            walks[i] = r.fell_at_s.is_none()
                && r.steps >= 50
                && r.distance_m >= MIN_ADVANCE_PER_STEP_M * f64::from(r.steps);
            line += &match r.fell_at_s {
                Some(t) => format!(" falls at {t:.1} s |"),
                None if walks[i] => format!(" walks {:.1} m |", r.distance_m),
                None => format!(" up, {} steps, {:.1} m |", r.steps, r.distance_m),
            };
        }
        let paper = walks == [true, false, true, true];
        println!("{line} {} |", if paper { "yes" } else { "no" });
    }
}
