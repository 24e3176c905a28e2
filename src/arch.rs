//! Everything that depends on the processor architecture, behind one portable interface.
//!
//! Two hints and two checks, which results do not depend on: [`prefetch`], which on x86-64
//! asks the cache to load a line that will be read soon (`_mm_prefetch`, SSE, part of every
//! x86-64 processor) and elsewhere does nothing; [`zeroed_vec`], which on Linux asks the
//! kernel to back a large zeroed buffer with 2 MiB pages (`madvise(MADV_HUGEPAGE)`) before it
//! is first written: one page fault per 2 MiB instead of per 4 KiB, taken by the threads that
//! first write, and fewer TLB misses after; [`avx2`], whether code compiled for AVX2 may
//! run; and [`fast`], whether the twins of the hot loops compiled for AVX2, BMI1/2, LZCNT
//! and POPCNT may. The cargo feature `portable` forces the portable fallback on every
//! architecture, so the fallback is built and tested on x86-64 too
//! (`cargo test --release --no-default-features --features portable --lib`).

/// Which implementation this build uses: `"x86-64 prefetch"` or `"portable"`.
pub const IMPLEMENTATION: &str = if cfg!(all(target_arch = "x86_64", not(feature = "portable"))) {
    "x86-64 prefetch"
} else {
    "portable"
};

/// Whether code compiled for AVX2 may run here: checked at run time on x86-64 (the check is
/// cached); false elsewhere and with the `portable` feature. `noise::region`'s replicates use
/// it, with the same results either way.
#[inline]
pub fn avx2() -> bool {
    #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(all(target_arch = "x86_64", not(feature = "portable"))))]
    {
        false
    }
}

/// Whether code compiled for AVX2, BMI1/2, LZCNT and POPCNT (no FMA) may run here:
/// checked at run time on x86-64 (cached); false elsewhere and with the `portable` feature.
/// The hot loops of light and camera paths and of merging have twins compiled for them,
/// with the same results (no fused multiply-add: the same operations, encoded anew).
#[inline]
pub fn fast() -> bool {
    #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
    {
        avx2()
            && std::arch::is_x86_feature_detected!("bmi1")
            && std::arch::is_x86_feature_detected!("bmi2")
            && std::arch::is_x86_feature_detected!("lzcnt")
            && std::arch::is_x86_feature_detected!("popcnt")
    }
    #[cfg(not(all(target_arch = "x86_64", not(feature = "portable"))))]
    {
        false
    }
}

/// A hint that `x` will be read soon (no effect on results).
#[inline(always)]
pub fn prefetch<T>(x: &T) {
    #[cfg(all(target_arch = "x86_64", not(feature = "portable")))]
    // SAFETY: prefetching is a hint; it never faults and `x` is a valid reference.
    unsafe {
        core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T0 }>(
            x as *const T as *const i8,
        );
    }
    #[cfg(not(all(target_arch = "x86_64", not(feature = "portable"))))]
    let _ = x;
}

/// `n` zeroed values (`T`'s all-zero bit pattern is valid: `Zeroable`). A large zeroed
/// allocation is fresh pages that nothing has touched; on Linux a buffer of 2 MiB or more is
/// advised to use transparent huge pages before its first write (where the kernel's setting
/// is `madvise`, the default of most distributions; a refused advice changes nothing).
pub fn zeroed_vec<T: bytemuck::Zeroable>(n: usize) -> Vec<T> {
    try_zeroed_vec(n, "a buffer").unwrap_or_else(|e| panic!("{e}"))
}

/// `zeroed_vec`, with an error naming `what` where the memory (or the process's limit on it)
/// does not have room. bytemuck's `zeroed_vec` unwraps a failed allocation into a panic; its
/// `try_zeroed_vec` is used instead, so that a run over the machine's limit ends with a message.
pub fn try_zeroed_vec<T: bytemuck::Zeroable>(n: usize, what: &str) -> anyhow::Result<Vec<T>> {
    let bytes = n.saturating_mul(std::mem::size_of::<T>());
    let mut v: Vec<T> = bytemuck::allocation::try_zeroed_vec(n).map_err(|()| {
        anyhow::anyhow!(
            "cannot allocate {:.1} MB for {what}: the machine's memory, or the limit on this process, has no room (lower the resolution or the counts)",
            bytes as f64 / 1e6
        )
    })?;
    advise_huge_pages(v.as_mut_ptr() as usize, bytes);
    Ok(v)
}

/// `v.resize(n, value)`, where a buffer that grows to 2 MiB or more is first reserved and
/// advised to use transparent huge pages (on Linux) before its new part is written. For the
/// large buffers read at random every iteration (the photon map): with 4 KiB pages nearly
/// every read of one would also miss the TLB.
pub fn resize_huge<T: Clone>(v: &mut Vec<T>, n: usize, value: T) {
    if n > v.capacity() {
        v.reserve(n - v.len());
        let bytes = v.capacity().saturating_mul(std::mem::size_of::<T>());
        advise_huge_pages(v.as_mut_ptr() as usize, bytes);
    }
    v.resize(n, value);
}

/// Advise huge pages for the whole pages inside [start, start + bytes), if 2 MiB or more.
fn advise_huge_pages(start: usize, bytes: usize) {
    #[cfg(target_os = "linux")]
    if bytes >= 2 << 20 {
        // madvise needs a page-aligned start and rounds the length up: advise the whole
        // pages inside the buffer.
        // SAFETY: sysconf has no preconditions.
        let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) }.max(4096) as usize;
        let aligned = start.next_multiple_of(page);
        let end = (start + bytes) / page * page;
        if end > aligned {
            // SAFETY: the caller passes a range inside an allocation it owns; MADV_HUGEPAGE
            // only changes how the kernel backs those pages, never their contents.
            unsafe {
                libc::madvise(
                    aligned as *mut libc::c_void,
                    end - aligned,
                    libc::MADV_HUGEPAGE,
                );
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (start, bytes);
}

/// Bytes a vector has reserved.
pub fn bytes_of<T>(v: &Vec<T>) -> u64 {
    (v.capacity() * std::mem::size_of::<T>()) as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_build_uses_the_implementation_its_configuration_names() {
        let expected = if cfg!(feature = "portable") || !cfg!(target_arch = "x86_64") {
            "portable"
        } else {
            "x86-64 prefetch"
        };
        assert_eq!(IMPLEMENTATION, expected);
        // A prefetch of any valid reference, including one at the end of a slice, is allowed.
        let v = vec![1u64, 2, 3];
        prefetch(&v[2]);
        prefetch(&v);
        assert_eq!(v, [1, 2, 3]);
    }

    #[test]
    fn resize_huge_is_vec_resize() {
        // From empty, growing past 2 MiB with contents kept, shrinking, growing again.
        let mut v: Vec<u32> = Vec::new();
        let mut w: Vec<u32> = Vec::new();
        for (n, x) in [
            (10, 1u32),
            (1 << 20, 2),
            (5, 3),
            (3 << 20, 4),
            (0, 5),
            (7, 6),
        ] {
            resize_huge(&mut v, n, x);
            w.resize(n, x);
            assert_eq!(v, w, "n = {n}");
        }
    }

    #[test]
    fn a_zeroed_vec_is_zeros_small_or_large() {
        assert_eq!(zeroed_vec::<u8>(3), [0, 0, 0]);
        assert!(zeroed_vec::<f64>(0).is_empty());
        let mut big = zeroed_vec::<[f64; 2]>(1 << 20);
        assert_eq!(big.len(), 1 << 20);
        assert!(big.iter().all(|x| *x == [0.0, 0.0]));
        big[12345] = [1.0, 2.0];
        assert_eq!(big.iter().filter(|x| x[0] != 0.0).count(), 1);
    }
}
