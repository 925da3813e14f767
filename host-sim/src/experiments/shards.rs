//! The parts of a sweep split across machines (`learn --shard K/N`, `robustness --shard K/N`):
//! the part's name and the comparison that refuses parts of different settings. A leaf: the
//! experiments that split read it, it reads none of them.

use serde_json::Value;

/// `--shard K/N`: part K (from 1) of N.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShardArg {
    /// K, from 1.
    pub index: u32,
    /// N.
    pub count: u32,
}

impl std::str::FromStr for ShardArg {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let wrong = || format!("`{s}`: a shard is K/N with 1 <= K <= N, such as 2/8");
        let (k, n) = s.split_once('/').ok_or_else(wrong)?;
        let index: u32 = k.trim().parse().map_err(|_| wrong())?;
        let count: u32 = n.trim().parse().map_err(|_| wrong())?;
        if index == 0 || index > count {
            return Err(wrong());
        }
        Ok(ShardArg { index, count })
    }
}

/// The first leaf where `a` and `b` differ: its path from `at`, and both values.
pub fn first_difference(at: &str, a: &Value, b: &Value) -> Option<(String, String, String)> {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (key, va) in x {
                let path = format!("{at}.{key}");
                match y.get(key) {
                    Some(vb) => {
                        if let Some(d) = first_difference(&path, va, vb) {
                            return Some(d);
                        }
                    }
                    None => return Some((path, va.to_string(), "absent".into())),
                }
            }
            y.keys()
                .find(|k| !x.contains_key(*k))
                .map(|k| (format!("{at}.{k}"), "absent".into(), y[k].to_string()))
        }
        _ if a == b => None,
        _ => Some((at.to_string(), a.to_string(), b.to_string())),
    }
}
