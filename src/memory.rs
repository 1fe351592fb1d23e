//! Memory a job needs, estimated before anything is allocated, against what the machine has: a
//! size it cannot hold is an error naming the flags or fields that set it, not an allocation
//! abort or an OOM kill minutes later. `eval::memory` estimates cells; datasets and benchmarks
//! use the same check.
use crate::{Error, Result};

/// One part of a job's memory: what sizes it (config fields with their values) and its bytes.
#[derive(Clone, Debug, PartialEq)]
pub struct Need {
    pub what: String,
    pub bytes: u128,
}

/// `n` bytes as "1.5 GiB" / "12.0 MiB".
pub fn human(n: u128) -> String {
    let units = ["bytes", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"];
    let mut v = n as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < units.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{n} bytes")
    } else {
        format!("{v:.1} {}", units[u])
    }
}

/// Bytes this process can still take: the kernel's MemAvailable, lowered to the cgroup's
/// remaining limit where one is set. None where neither can be read (not Linux).
pub fn available_bytes() -> Option<u128> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| {
        t.lines().find_map(|l| l.strip_prefix("MemAvailable:")).and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u128>().ok()).map(|kb| kb * 1024)
    });
    let read = |p: &str| std::fs::read_to_string(p).ok().and_then(|t| t.trim().parse::<u128>().ok());
    let cgroup = match (read("/sys/fs/cgroup/memory.max"), read("/sys/fs/cgroup/memory.current")) {
        (Some(max), Some(cur)) => Some(max.saturating_sub(cur)),
        _ => None,
    };
    match (meminfo, cgroup) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// Refuses `needs` when their sum exceeds `available` (no check when unknown), naming every
/// part, largest first.
pub fn check_needs(what: &str, needs: &[Need], available: Option<u128>) -> Result<()> {
    let total = needs.iter().fold(0u128, |a, n| a.saturating_add(n.bytes));
    let Some(avail) = available else { return Ok(()) };
    if total <= avail {
        return Ok(());
    }
    let mut parts: Vec<&Need> = needs.iter().collect();
    parts.sort_by(|a, b| b.bytes.cmp(&a.bytes));
    let list: Vec<String> = parts.iter().map(|n| format!("{} {}", n.what, human(n.bytes))).collect();
    Err(Error::config(format!(
        "{what} would need about {} of memory ({total} bytes), and {} are available: {}; lower the largest",
        human(total),
        human(avail),
        list.join("; ")
    )))
}
