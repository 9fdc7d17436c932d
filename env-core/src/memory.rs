//! Memory limits checked before large allocations, so that a setting too big
//! for the machine gets an error naming it instead of an abort
//! (`memory allocation of N bytes failed`, which also kills a Python
//! interpreter).

use crate::error::{EnvError, Result};

/// The limit where the machine's memory cannot be read: 16 GiB.
pub const FALLBACK_LIMIT_BYTES: u64 = 16 << 30;

/// This machine's physical memory in bytes (`MemTotal` of /proc/meminfo),
/// where it can be read.
pub fn physical_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// The most one buffer may take: half the physical memory (the rest is for
/// the system, the other buffers and a second run), or
/// [`FALLBACK_LIMIT_BYTES`] where the memory is unknown.
pub fn allocation_limit() -> u64 {
    physical_memory().map_or(FALLBACK_LIMIT_BYTES, |m| m / 2)
}

fn gb(bytes: u128) -> String {
    format!("{:.1} GB", bytes as f64 / 1e9)
}

/// Refuses `bytes` for `what` when over [`allocation_limit`], naming the
/// `setting` that sizes it, the bytes needed and the limit.
pub fn check_allocation(setting: &str, what: &str, bytes: u128) -> Result<()> {
    let limit = allocation_limit();
    if bytes <= u128::from(limit) {
        return Ok(());
    }
    let machine = match physical_memory() {
        Some(m) => format!("half of this machine's {} of memory", gb(u128::from(m))),
        None => "the limit where the machine's memory is unknown".to_string(),
    };
    Err(EnvError::config(
        setting,
        format!(
            "needs {} for {what}, above the {} allowed ({machine}); lower {setting}",
            gb(bytes),
            gb(u128::from(limit))
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_buffer_over_the_limit_is_refused_by_setting_and_size() {
        assert!(check_allocation("num_envs", "the worlds", 1 << 20).is_ok());
        let err = check_allocation("num_envs", "the worlds", u128::from(allocation_limit()) * 3)
            .unwrap_err()
            .to_string();
        assert!(err.contains("invalid config field `num_envs`"), "{err}");
        assert!(
            err.contains("GB for the worlds") && err.contains("lower num_envs"),
            "{err}"
        );
    }
}
