//! The host's large allocations on transparent huge pages.
//!
//! A BVH build of 1M triangles allocates some 200 MB of fresh memory (PLOC's node and sort
//! arrays, the tree, the flattened nodes) and touches each 4 KiB page once: on 2 cores
//! `perf` put 42% of a `bench build --bvh very-fast-build` run in the kernel's page faults
//! and page zeroing. Advising the kernel to back such an allocation with 2 MiB pages before
//! it is first written makes one fault of 512: in four alternated rounds of repeated
//! builds, 161-169 ms instead of 235-262 (docs/benchmarks.md, "Huge pages"; a process's
//! first build gained nothing measurable). The memory is the same; on a system without
//! transparent huge pages, or with them set to `never`, the advice does nothing.
//!
//! This is a global allocator, so the binaries choose it (`#[global_allocator]` in
//! `main.rs` and in the Python module); the library does not impose it on other users.
//! It lives in the facade because it is `unsafe` code, like everything here that talks to
//! the system below Rust's safe types.

use std::alloc::{GlobalAlloc, Layout, System};

/// Allocations of at least this many bytes are advised onto huge pages: the smallest
/// that can hold one 2 MiB page once its start is rounded up to a 2 MiB boundary.
pub const HUGE_PAGE_ALLOCATION_BYTES: usize = 4 << 20;

/// The system allocator, which asks the kernel (Linux's `madvise(MADV_HUGEPAGE)`) to back
/// every allocation of [`HUGE_PAGE_ALLOCATION_BYTES`] or more with transparent huge pages.
/// Elsewhere it is the system allocator alone.
pub struct HostAllocator;

impl HostAllocator {
    /// Advise the pages of `[ptr, ptr + size)`. The range is widened down to the start of
    /// its first page, as madvise requires: that page belongs to the allocation's own header
    /// or to a neighbour, for which the advice is harmless. Failures (a kernel without
    /// transparent huge pages) are ignored: the memory works the same without it.
    #[inline]
    fn advise(ptr: *mut u8, size: usize) {
        #[cfg(target_os = "linux")]
        if !ptr.is_null() && size >= HUGE_PAGE_ALLOCATION_BYTES {
            // SAFETY: sysconf has no preconditions.
            let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) }.max(1) as usize;
            let start = ptr as usize & !(page - 1);
            let len = size + (ptr as usize - start);
            // SAFETY: the range lies in memory this process has mapped (the allocation
            // and the start of its first page); MADV_HUGEPAGE changes how pages are
            // backed, never their contents.
            unsafe { libc::madvise(start as *mut libc::c_void, len, libc::MADV_HUGEPAGE) };
        }
        #[cfg(not(target_os = "linux"))]
        let _ = (ptr, size);
    }
}

// SAFETY: every call goes to `System` with the caller's own arguments; the advice changes
// no memory contents, and `realloc` keeps GlobalAlloc's contract (the old block is freed
// only after its bytes are copied into a new block of the new size and same alignment).
unsafe impl GlobalAlloc for HostAllocator {
    #[inline]
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let ptr = System.alloc(layout);
        Self::advise(ptr, layout.size());
        ptr
    }

    #[inline]
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // Where the block is a fresh mapping (glibc's large calloc skips the memset), its
        // pages are untouched and the advice comes in time; a reused block's pages are
        // there already, and keep their size.
        let ptr = System.alloc_zeroed(layout);
        Self::advise(ptr, layout.size());
        ptr
    }

    #[inline]
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }

    #[inline]
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if layout.size() < HUGE_PAGE_ALLOCATION_BYTES && new_size >= HUGE_PAGE_ALLOCATION_BYTES {
            // Growing past the threshold: advise the new block before the copy writes it
            // (the system's realloc would copy first).
            let new_layout = Layout::from_size_align_unchecked(new_size, layout.align());
            let new = self.alloc(new_layout);
            if !new.is_null() {
                std::ptr::copy_nonoverlapping(ptr, new, layout.size());
                System.dealloc(ptr, layout);
            }
            new
        } else {
            // A large block grows in place or by mremap, which keeps the advice; the
            // advice again covers its new pages.
            let new = System.realloc(ptr, layout, new_size);
            Self::advise(new, new_size);
            new
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The kernel's flags of the mapping holding `addr` (`VmFlags` in /proc/self/smaps).
    #[cfg(target_os = "linux")]
    fn vm_flags(addr: usize) -> Option<String> {
        let smaps = std::fs::read_to_string("/proc/self/smaps").ok()?;
        let mut inside = false;
        for line in smaps.lines() {
            let first = line.split_whitespace().next().unwrap_or("");
            if let Some((lo, hi)) = first.split_once('-').filter(|_| !line.ends_with(':')) {
                if let (Ok(lo), Ok(hi)) = (usize::from_str_radix(lo, 16), usize::from_str_radix(hi, 16)) {
                    inside = (lo..hi).contains(&addr);
                    continue;
                }
            }
            if inside {
                if let Some(flags) = line.strip_prefix("VmFlags:") {
                    return Some(flags.trim().to_string());
                }
            }
        }
        None
    }

    /// A large block's mapping carries the huge-page advice (`hg`); skipped on kernels
    /// without transparent huge pages or where /proc/self/smaps cannot be read.
    #[cfg(target_os = "linux")]
    #[test]
    fn large_blocks_are_advised() {
        if !std::path::Path::new("/sys/kernel/mm/transparent_hugepage").exists()
            || std::fs::metadata("/proc/self/smaps").is_err()
        {
            eprintln!("skipped: no transparent huge pages, or no /proc/self/smaps to read the advice from");
            return;
        }
        let a = HostAllocator;
        let layout = Layout::from_size_align(2 * HUGE_PAGE_ALLOCATION_BYTES, 64).unwrap();
        unsafe {
            let p = a.alloc(layout);
            assert!(!p.is_null());
            let middle = p as usize + layout.size() / 2;
            let flags = vm_flags(middle).expect("the block's mapping is in /proc/self/smaps");
            a.dealloc(p, layout);
            assert!(flags.split_whitespace().any(|f| f == "hg"), "VmFlags {flags:?} lack hg");
        }
    }

    /// Every path of the allocator keeps the bytes: small and large blocks, zeroed blocks,
    /// and reallocations below, across and above the threshold, both ways.
    #[test]
    fn blocks_keep_their_bytes() {
        let a = HostAllocator;
        let big = HUGE_PAGE_ALLOCATION_BYTES;
        for (from, to) in [(64, 128), (4096, big + 3), (big, 2 * big), (2 * big + 7, 100), (big + 1, big - 1)] {
            for align in [8, 64, 4096] {
                let layout = Layout::from_size_align(from, align).unwrap();
                unsafe {
                    let zeroed = a.alloc_zeroed(layout);
                    assert!(!zeroed.is_null());
                    assert!(std::slice::from_raw_parts(zeroed, from).iter().all(|&b| b == 0));
                    a.dealloc(zeroed, layout);

                    let p = a.alloc(layout);
                    assert!(!p.is_null());
                    assert_eq!(p as usize % align, 0);
                    for i in 0..from {
                        *p.add(i) = (i % 251) as u8;
                    }
                    let q = a.realloc(p, layout, to);
                    assert!(!q.is_null());
                    assert_eq!(q as usize % align, 0);
                    let kept = from.min(to);
                    assert!((0..kept).all(|i| *q.add(i) == (i % 251) as u8), "{from} -> {to}, align {align}");
                    a.dealloc(q, Layout::from_size_align(to, align).unwrap());
                }
            }
        }
    }
}
