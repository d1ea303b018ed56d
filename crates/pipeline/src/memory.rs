//! The process' peak resident memory, for the benchmarks and a run's provenance.

/// Peak resident set size of this process so far, MiB (`VmHWM` of `/proc/self/status`);
/// `None` where the system does not report it (not Linux).
pub fn peak_resident_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// `, peak memory X MiB` for the end-of-command lines (empty where the system does not say).
pub fn peak_resident_suffix() -> String {
    peak_resident_mib().map_or(String::new(), |m| format!(", peak memory {m:.0} MiB"))
}

/// `peak resident memory: X MiB` (or that the system does not say), for the benchmarks.
pub fn peak_resident_line() -> String {
    match peak_resident_mib() {
        Some(m) => format!("peak resident memory of this process: {m:.0} MiB"),
        None => "peak resident memory: not reported by this system".into(),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_peak_covers_a_buffer_just_touched() {
        let Some(before) = super::peak_resident_mib() else {
            return; // not Linux
        };
        let buffer = vec![1u8; 64 << 20];
        let after = super::peak_resident_mib().unwrap();
        assert!(buffer.iter().map(|&b| b as usize).sum::<usize>() == 64 << 20);
        assert!(after >= before.max(64.0), "{before} -> {after}");
    }
}
