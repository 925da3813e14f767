//! temp
use footfall_sim::model::RobotModel;
use footfall_sim::world::{State, World, WorldConfig};
use footfall_firmware::trajectory::{FiveLinkPattern, stance_leg};
use footfall_hal::types::Joint;
fn pd(p: &FiveLinkPattern, t: f64, s: &State) -> [f64;4] {
    let phase = (10.0 * t) as f32;
    let d = p.desired(phase, [0.17; 2]);
    let sk = Joint::knee(stance_leg(phase));
    Joint::ALL.map(|j| { let k = if j == sk {8.0} else {2.0}; let i = j.index(); k*(d[i] as f64 - s.q[2+i]) - 0.05*s.qd[2+i] })
}
fn run(sub: u32, ticks: usize) -> Vec<State> {
    let model = RobotModel::five_link();
    let mut config = WorldConfig { substeps: sub, ..WorldConfig::default() };
    if let Ok(v) = std::env::var("VS") { config.contact.stiction_velocity_m_s = v.parse().unwrap(); }
    if let Ok(v) = std::env::var("MU") { config.contact.friction_coefficient = v.parse().unwrap(); }
    if let Ok(v) = std::env::var("DS") { config.contact.dissipation_s_per_m = v.parse().unwrap(); }
    let initial = State::double_support(&model, 0.0, 0.35, 0.3);
    let p = FiveLinkPattern::default();
    let mut w = World::new(model, config, initial).unwrap();
    let mut out = vec![];
    for _ in 0..ticks { let s = w.state(); let tau = pd(&p, w.time_s(), &s); w.step_tick(&tau).unwrap(); out.push(w.state()); }
    out
}
fn main() {
    let mode = std::env::args().nth(1).unwrap_or("conv".into());
    if mode == "time" {
        let sub: u32 = std::env::args().nth(2).unwrap().parse().unwrap();
        let s = run(sub, 20000);
        println!("{}", s[19999].q[0]);
        return;
    }
    let ticks = 1200;
    let r = run(400, ticks);
    for sub in [1u32, 2, 5, 20] {
        let s = run(sub, ticks);
        let mut ex = 0.0f64; let mut ea = 0.0f64;
        for k in 0..ticks { ex = ex.max((s[k].q[0]-r[k].q[0]).abs()).max((s[k].q[1]-r[k].q[1]).abs()); for i in 2..6 { ea = ea.max((s[k].q[i]-r[k].q[i]).abs()); } }
        println!("substeps {sub:3}: max hip err {:.3e} m, max joint err {:.3e} rad", ex, ea);
    }
}
