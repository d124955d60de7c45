//! The heap as the allocator sees it. A node that runs for days must hold what it uses, not the
//! resident set of its busiest minute, and a leak must not hide among what is merely kept.
//!
//! The `evox` binary chooses its allocator (cargo feature `jemalloc`, on by default): jemalloc,
//! in place of `malloc` for the Rust code and the C libraries alike, installed in `main.rs` as
//! [`Jemalloc`]. A program that uses the library keeps its own allocator (with the feature off,
//! `default-features = false`, the C libraries keep glibc's `malloc` too). glibc's arenas each keep their
//! high-water mark: in an hour's soak the anonymous RSS rose in steps of up to 6 MiB, at the
//! moments an output file was split, and `malloc_trim` did not take them back. jemalloc hands
//! pages back as they fall idle (see README, "Soak"). Without the feature, glibc's figures and
//! trim are used.

/// The library's own unit tests run on the allocator the binary installs.
#[cfg(all(test, feature = "jemalloc"))]
#[global_allocator]
static ALLOCATOR: Jemalloc = Jemalloc;

/// jemalloc, except for zeroed blocks. jemalloc zeroes a recycled large block by handing its
/// pages to the kernel (MADV_DONTNEED) so that they fault in again as zeros: with zeroed frames
/// per 5 ms window and zeroed tensors per scan, that was 16,000 page faults a second and a scan
/// latency p50 of 78 ms where glibc took 65. Clearing pages that are still resident is cheaper.
#[cfg(feature = "jemalloc")]
pub struct Jemalloc;

#[cfg(feature = "jemalloc")]
// SAFETY: every call goes to jemalloc with the caller's layout; `alloc_zeroed` clears the whole
// block it got before handing it out.
unsafe impl std::alloc::GlobalAlloc for Jemalloc {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        unsafe { tikv_jemallocator::Jemalloc.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: std::alloc::Layout) -> *mut u8 {
        // Opaque to the optimiser, which would otherwise fuse malloc + memset back into calloc.
        let block = std::hint::black_box(unsafe { tikv_jemallocator::Jemalloc.alloc(layout) });
        if !block.is_null() {
            unsafe { block.write_bytes(0, layout.size()) };
        }
        block
    }

    unsafe fn dealloc(&self, block: *mut u8, layout: std::alloc::Layout) {
        unsafe { tikv_jemallocator::Jemalloc.dealloc(block, layout) }
    }

    unsafe fn realloc(&self, block: *mut u8, layout: std::alloc::Layout, new_size: usize) -> *mut u8 {
        unsafe { tikv_jemallocator::Jemalloc.realloc(block, layout, new_size) }
    }
}

/// Which allocator the process runs on, for reports.
pub const ALLOCATOR_NAME: &str = if cfg!(feature = "jemalloc") { "jemalloc" } else { "the system's malloc" };

/// Bytes allocated and not yet freed (jemalloc's `stats.allocated`, or glibc's `mallinfo2`: in
/// every arena and in mmapped blocks); None where the allocator cannot say.
pub fn heap_in_use() -> Option<u64> {
    #[cfg(feature = "jemalloc")]
    {
        // The statistics are cached until the epoch moves on.
        tikv_jemalloc_ctl::epoch::advance().ok()?;
        tikv_jemalloc_ctl::stats::allocated::read().ok().map(|b| b as u64)
    }
    #[cfg(all(not(feature = "jemalloc"), target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallinfo2 takes no arguments and returns a struct by value.
        let m = unsafe { libc::mallinfo2() };
        Some((m.uordblks + m.hblkhd) as u64)
    }
    #[cfg(all(not(feature = "jemalloc"), not(all(target_os = "linux", target_env = "gnu"))))]
    None
}

/// Hands the allocator's free pages back to the kernel now (jemalloc: every arena's unused
/// pages, which it would otherwise return over the next seconds, and only in arenas that are
/// still allocating; glibc: `malloc_trim`); what is in use stays. A fraction of a millisecond
/// per few MiB, so it suits a slow, regular beat (the pipeline's sink thread calls it once per
/// [`RELEASE_EVERY_SCANS`] grids).
pub fn release_free_pages() {
    #[cfg(feature = "jemalloc")]
    {
        // "arena.<MALLCTL_ARENAS_ALL>.purge": a void control, so no old or new value.
        // SAFETY: a C string, and null pointers with a zero length for a control that reads and
        // writes nothing.
        let rc = unsafe { tikv_jemalloc_sys::mallctl(c"arena.4096.purge".as_ptr(), std::ptr::null_mut(), std::ptr::null_mut(), std::ptr::null_mut(), 0) };
        debug_assert_eq!(rc, 0, "jemalloc arena.all.purge");
    }
    #[cfg(all(not(feature = "jemalloc"), target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only walks the allocator's own free lists.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// Grids between two [`release_free_pages`] calls: a minute at the paper's 0.5 s scans.
pub const RELEASE_EVERY_SCANS: u64 = 120;

#[cfg(all(test, target_os = "linux", any(feature = "jemalloc", target_env = "gnu")))]
mod tests {
    fn anon_rss_mib() -> f64 {
        let status = std::fs::read_to_string("/proc/self/status").unwrap();
        let kb: f64 = status.lines().find_map(|l| l.strip_prefix("RssAnon:")).unwrap().split_whitespace().next().unwrap().parse().unwrap();
        kb / 1024.0
    }

    /// One try: 64 MiB of small blocks, then all but one in 64 freed. The allocator keeps the
    /// freed pages (glibc: the survivors pin its heap's top; jemalloc: until they decay) until
    /// asked; the survivors must stay intact.
    fn free_and_release() -> Result<(), String> {
        let mut blocks: Vec<Box<[u8; 256]>> = (0..1 << 18).map(|i| Box::new([i as u8; 256])).collect();
        let in_use_full = super::heap_in_use().unwrap() as f64;
        let mut i = 0;
        blocks.retain(|_| {
            i += 1;
            i % 64 == 0
        });
        blocks.shrink_to_fit();
        let in_use = super::heap_in_use().unwrap() as f64;
        let kept = anon_rss_mib();
        super::release_free_pages();
        let released = anon_rss_mib();
        assert!(blocks.iter().enumerate().all(|(k, b)| b[0] == ((k + 1) * 64 - 1) as u8 && b[255] == b[0]));
        if in_use_full - in_use < (48 << 20) as f64 {
            return Err(format!("heap in use {in_use_full} -> {in_use} bytes"));
        }
        if kept - released < 24.0 {
            return Err(format!("anonymous RSS {kept:.1} -> {released:.1} MiB"));
        }
        Ok(())
    }

    #[test]
    fn free_pages_kept_by_the_allocator_go_back_and_live_blocks_stay() {
        // The heap and the RSS are the whole process's, and other tests allocate beside this one:
        // the effect must show in one of three tries (an allocator that kept the pages shows it
        // in none).
        let tries: Vec<Result<(), String>> = (0..3).map(|_| free_and_release()).take_while(|r| r.is_err()).collect();
        assert!(tries.len() < 3, "{tries:?}");
    }

    #[cfg(feature = "jemalloc")]
    #[test]
    fn the_c_libraries_allocate_from_the_same_heap() {
        // malloc itself, as zstd and lz4 call it, must land in jemalloc (this thread's count of
        // bytes allocated, which other tests running beside it do not move).
        let allocated = || tikv_jemalloc_ctl::thread::allocatedp::read().unwrap().get();
        let before = allocated();
        // SAFETY: a plain allocation, written once and freed below.
        let p = std::hint::black_box(unsafe { libc::malloc(32 << 20) });
        assert!(!p.is_null());
        unsafe { std::ptr::write_bytes(p.cast::<u8>(), 1, 32 << 20) };
        let after = allocated();
        unsafe { libc::free(p) };
        assert!(after - before >= 32 << 20, "this thread's jemalloc allocations {before} -> {after} bytes across a 32 MiB malloc");
    }

    #[cfg(feature = "jemalloc")]
    #[test]
    fn a_recycled_block_comes_back_zeroed_without_faulting_its_pages_in_again() {
        let faults = || {
            // SAFETY: getrusage fills the struct it is given.
            let mut u: libc::rusage = unsafe { std::mem::zeroed() };
            assert_eq!(unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut u) }, 0);
            u.ru_minflt
        };
        const MIB: usize = 1 << 20;
        let mut warm = vec![0xABu8; 4 * MIB];
        std::hint::black_box(&mut warm);
        drop(warm);
        let before = faults();
        let zeroed = vec![0u8; 4 * MIB];
        assert!(std::hint::black_box(&zeroed).iter().all(|&b| b == 0));
        let after = faults();
        // 1,024 pages: jemalloc's own calloc would hand them back and fault every one in again.
        assert!(after - before < 64, "{} page faults for a zeroed 4 MiB block right after one was freed", after - before);
    }
}
