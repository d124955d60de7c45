//! Readings of processes from /proc and getrusage: what the soak samples every second, the CPU
//! time the hypervisor took during a hop, and the peak RSS of a finished child.

/// One reading of this process, from /proc/self.
#[derive(Debug, Clone, Copy, Default)]
pub struct ProcessSample {
    /// Resident set, MiB.
    pub rss: f64,
    /// Its anonymous part (heap, stacks), MiB: where a leak shows. The rest is mostly file pages
    /// (the binary, the memory-mapped recordings) that the kernel maps and reclaims at will.
    pub anon: f64,
    /// Bytes allocated and not yet freed, MiB (`memory::heap_in_use`; NaN where unknown). A leak
    /// grows this; the anonymous RSS also holds what the allocator keeps between trims, and lacks
    /// allocated pages never written (zeroed blocks straight from mmap).
    pub heap: f64,
    pub fds: usize,
    pub threads: usize,
}

impl ProcessSample {
    pub fn now() -> Self {
        let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
        let field = |name: &str| status.lines().find_map(|l| l.strip_prefix(name)).and_then(|v| v.split_whitespace().next()?.parse::<f64>().ok()).unwrap_or(0.0);
        let fds = std::fs::read_dir("/proc/self/fd").map_or(0, |d| d.count());
        let heap = crate::memory::heap_in_use().map_or(f64::NAN, |b| b as f64 / (1024.0 * 1024.0));
        Self { rss: field("VmRSS:") / 1024.0, anon: field("RssAnon:") / 1024.0, heap, fds, threads: field("Threads:") as usize }
    }
}

/// The mean and max of readings of `f`.
pub fn mean_max(seen: &[ProcessSample], f: fn(&ProcessSample) -> f64) -> (f64, f64) {
    (seen.iter().map(f).sum::<f64>() / seen.len().max(1) as f64, seen.iter().map(f).fold(f64::MIN, f64::max))
}

/// Least-squares slope of (minute, MiB), in MiB per hour.
pub fn slope_mib_per_hour(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let (mx, my) = (points.iter().map(|p| p.0).sum::<f64>() / n, points.iter().map(|p| p.1).sum::<f64>() / n);
    let (sxy, sxx) = points.iter().fold((0.0, 0.0), |(sxy, sxx), (x, y)| (sxy + (x - mx) * (y - my), sxx + (x - mx) * (x - mx)));
    if sxx == 0.0 { 0.0 } else { sxy / sxx * 60.0 }
}

/// (steal, total) jiffies of all CPUs from /proc/stat; `None` where there is none.
pub fn cpu_steal() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let v: Vec<u64> = stat.lines().next()?.split_whitespace().skip(1).map_while(|x| x.parse().ok()).collect();
    Some((*v.get(7)?, v.iter().take(8).sum()))
}

/// The share of CPU time stolen between two [`cpu_steal`] readings.
pub fn steal_between(before: Option<(u64, u64)>, after: Option<(u64, u64)>) -> Option<f64> {
    before.zip(after).map(|((s0, t0), (s1, t1))| (s1 - s0) as f64 / (t1 - t0).max(1) as f64)
}

/// The largest peak RSS of the children this process has waited for, MiB.
pub fn children_peak_rss_mib() -> std::io::Result<f64> {
    // SAFETY: getrusage writes into the struct we own.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(usage.ru_maxrss as f64 / 1024.0)
}

#[cfg(test)]
mod tests {
    #[test]
    fn slope_is_per_hour() {
        let pts: Vec<(f64, f64)> = (0..10).map(|m| (m as f64, 100.0 + 0.5 * m as f64)).collect();
        assert!((super::slope_mib_per_hour(&pts) - 30.0).abs() < 1e-9);
        assert_eq!(super::slope_mib_per_hour(&[(1.0, 5.0), (1.0, 6.0)]), 0.0);
    }

    #[test]
    fn this_process_reads_as_running() {
        let s = super::ProcessSample::now();
        assert!(s.rss > 1.0 && s.anon > 0.0 && s.fds >= 3 && s.threads >= 1, "{s:?}");
    }
}
