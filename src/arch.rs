//! Everything that depends on the processor architecture, behind one portable interface.
//!
//! One hint, which results do not depend on: [`prefetch`], which on x86-64 asks the cache
//! to load a line that will be read soon (`_mm_prefetch`, SSE, part of every x86-64
//! processor) and elsewhere does nothing. The cargo feature `portable` forces the portable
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
}
