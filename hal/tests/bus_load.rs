//! Prints the worst-case bus load of both robots and holds it to the budget:
//! `cargo test -p footfall-hal --test bus_load -- --nocapture`.

use footfall_hal::protocol::schedule::{
    BIT_RATE_BPS, CYCLE_PERIOD_US, LOAD_BUDGET, LoadReport, cycle_response_bits, schedule,
};
use footfall_hal::types::Topology;

#[test]
fn worst_case_load_of_both_robots_is_within_budget() {
    for (name, topology) in [
        ("5-link", Topology::HipsAndKnees),
        ("3-link", Topology::HipsOnly),
    ] {
        println!("{name} robot, 1 Mbit/s:");
        for m in schedule(topology) {
            println!(
                "  0x{:03X} {:<20} {} B {:>3} bit every {:>6} us  {:>6.3} %",
                m.id.raw(),
                m.id.name(),
                m.data_len,
                m.worst_case_bits(),
                m.period_us,
                100.0 * m.load()
            );
        }
        let r = LoadReport::of(topology);
        let response_us =
            u64::from(cycle_response_bits(topology)) * 1_000_000 / u64::from(BIT_RATE_BPS);
        println!(
            "  control {:.2} %, service {:.2} %, transfer {:.2} %: walking {:.2} %, with a transfer {:.2} %; \
             last feedback {response_us} us after COMMAND",
            100.0 * r.control,
            100.0 * r.service,
            100.0 * r.transfer,
            100.0 * r.without_transfer(),
            100.0 * r.total()
        );
        assert!(r.total() <= LOAD_BUDGET, "{name}: {}", r.total());
        assert!(response_us < u64::from(CYCLE_PERIOD_US));
    }
}
