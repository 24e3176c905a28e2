//! Everything that depends on the processor architecture, behind one portable interface.
//!
//! Two hints, neither of which results depend on: [`prefetch`], which on x86-64 asks the cache
//! to load a line that will be read soon (`_mm_prefetch`, SSE, part of every x86-64 processor)
//! and elsewhere does nothing; and [`filled_vec`], which on Linux asks the kernel to back a
//! large buffer with 2 MiB pages before it is first written (`madvise(MADV_HUGEPAGE)`: one page
//! fault per 2 MiB instead of per 4 KiB, which matters for the accumulators of a large image). The cargo feature `portable` forces the portable
//! fallback on every architecture, so the fallback is built and tested on x86-64 too
//! (`cargo test --release --no-default-features --features portable --lib`).

/// Which implementation this build uses: `"x86-64 prefetch"` or `"portable"`.
pub const IMPLEMENTATION: &str = if cfg!(all(target_arch = "x86_64", not(feature = "portable"))) {
    "x86-64 prefetch"
} else {
    "portable"
};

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

/// A vector of `n` copies of `value`. On Linux, a buffer of 2 MiB or more is advised to use
/// transparent huge pages before it is filled (where the kernel's setting is `madvise`, the
/// default of most distributions; a refused advice changes nothing).
pub fn filled_vec<T: Clone>(n: usize, value: T) -> Vec<T> {
    let mut v: Vec<T> = Vec::with_capacity(n);
    #[cfg(target_os = "linux")]
    {
        let bytes = n.saturating_mul(std::mem::size_of::<T>());
        if bytes >= 2 << 20 {
            // madvise needs a page-aligned start: advise the whole pages inside the buffer.
            let page = 4096usize;
            let start = v.as_mut_ptr() as usize;
            let aligned = start.next_multiple_of(page);
            let end = start + bytes;
            if end > aligned {
                // SAFETY: the range lies inside the allocation `v` owns; MADV_HUGEPAGE only
                // changes how the kernel backs those pages, never their contents.
                unsafe {
                    libc::madvise(
                        aligned as *mut libc::c_void,
                        end - aligned,
                        libc::MADV_HUGEPAGE,
                    );
                }
            }
        }
    }
    v.resize(n, value);
    v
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
    fn a_filled_vec_holds_its_copies_small_or_large() {
        assert_eq!(filled_vec(3, 7u8), [7, 7, 7]);
        assert!(filled_vec(0, 1.0f64).is_empty());
        let big = filled_vec(1 << 20, [1.5f64, 2.5]);
        assert_eq!(big.len(), 1 << 20);
        assert!(big.iter().all(|x| *x == [1.5, 2.5]));
    }
}
