//! What the benchmarks share.

/// This process's CPU time (user + system), s, from `/proc/self/stat` (Linux; fields 14 and 15
/// in the kernel's fixed USER_HZ = 100 ticks per second). `None` elsewhere.
pub fn process_cpu_time_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name, which may itself hold spaces.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: u64 = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    Some(ticks as f64 / 100.0)
}
