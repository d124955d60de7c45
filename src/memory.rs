//! The heap as the allocator sees it. glibc keeps the pages of freed blocks inside its arenas,
//! so a node that runs for days would hold the resident set of its busiest minute, and a leak
//! would hide among what is merely kept. Here: what is in use, and a way to hand the rest back.

/// Bytes allocated and not yet freed, in every arena and in mmapped blocks (glibc's
/// `mallinfo2`); None where the allocator cannot say.
pub fn heap_in_use() -> Option<u64> {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallinfo2 takes no arguments and returns a struct by value.
        let m = unsafe { libc::mallinfo2() };
        Some((m.uordblks + m.hblkhd) as u64)
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    None
}

/// Hands the free pages in every arena back to the kernel (glibc's `malloc_trim`); what is in
/// use stays. Takes a fraction of a millisecond per few MiB, so it suits a slow, regular beat
/// (the pipeline's sink thread calls it once per [`RELEASE_EVERY_SCANS`] grids).
pub fn release_free_pages() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only walks the allocator's own free lists.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// Grids between two [`release_free_pages`] calls: a minute at the paper's 0.5 s scans.
pub const RELEASE_EVERY_SCANS: u64 = 120;

#[cfg(all(test, target_os = "linux", target_env = "gnu"))]
mod tests {
    fn anon_rss_mib() -> f64 {
        let status = std::fs::read_to_string("/proc/self/status").unwrap();
        let kb: f64 = status.lines().find_map(|l| l.strip_prefix("RssAnon:")).unwrap().split_whitespace().next().unwrap().parse().unwrap();
        kb / 1024.0
    }

    #[test]
    fn free_pages_kept_inside_the_heap_go_back_and_live_blocks_stay() {
        // 64 MiB of small blocks, then all but one in 64 freed: the survivors pin the heap's
        // top, so the allocator keeps the freed pages until asked.
        let mut blocks: Vec<Box<[u8; 256]>> = (0..1 << 18).map(|i| Box::new([i as u8; 256])).collect();
        let in_use_full = super::heap_in_use().unwrap();
        let mut i = 0;
        blocks.retain(|_| {
            i += 1;
            i % 64 == 0
        });
        blocks.shrink_to_fit();
        let in_use = super::heap_in_use().unwrap();
        assert!(in_use_full - in_use > 48 << 20, "heap in use {in_use_full} -> {in_use} bytes");
        let kept = anon_rss_mib();
        super::release_free_pages();
        let released = anon_rss_mib();
        assert!(kept - released > 24.0, "anonymous RSS {kept:.1} -> {released:.1} MiB");
        assert!(blocks.iter().enumerate().all(|(k, b)| b[0] == ((k + 1) * 64 - 1) as u8 && b[255] == b[0]));
    }
}
