//! Every processor intrinsic of conbal-core, behind safe functions: prefetch hints and
//! non-temporal stores. None changes a result.
#![allow(unsafe_code)]

/// Prefetches into L1 the `lines` cache lines from the one holding `start` (a hint: never a fault,
/// whatever the address, and no effect on results). A fixed count, not a byte range: a loop whose
/// exit depends on the data mispredicts (`docs/performance.md`).
#[inline(always)]
pub fn prefetch_lines(start: *const u8, lines: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let first = start as usize & !63;
        for l in 0..lines {
            // SAFETY: prefetching never faults, whatever the address.
            unsafe { _mm_prefetch((first + 64 * l) as *const i8, _MM_HINT_T0) };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (start, lines);
}

/// Prefetches the cache lines of one value into L1 (a hint): as many as the type can span at its
/// alignment, a number fixed at compile time.
#[inline(always)]
pub fn prefetch_value<T>(v: &T) {
    let misalign = 64 - std::mem::align_of::<T>().min(64);
    let lines = (std::mem::size_of::<T>() + misalign).div_ceil(64);
    prefetch_lines(v as *const T as *const u8, lines);
}

/// Writes `src` over `dst`, one 64-byte cache line, around the caches on x86-64 (non-temporal
/// stores: no read of the old line first, and the caches kept for what is read again soon).
/// For arrays far larger than the last-level cache, written once and read once per step; pair
/// with [`store_fence`] before another thread reads them. Elsewhere a plain store.
#[inline(always)]
pub fn stream_line<T: Copy>(dst: &mut T, src: T) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{__m128i, _mm_loadu_si128, _mm_stream_si128};
        const { assert!(std::mem::size_of::<T>() == 64 && std::mem::align_of::<T>() == 64) };
        let s = &src as *const T as *const __m128i;
        let d = dst as *mut T as *mut __m128i;
        // SAFETY: SSE2 is part of the x86-64 baseline; `dst` is a 64-byte, 64-aligned `T`
        // (checked at compile time), written whole as four aligned 16-byte parts, and `src` a
        // `T` of the same size read unaligned; `T: Copy` has no drop to skip.
        unsafe {
            for k in 0..4 {
                _mm_stream_si128(d.add(k), _mm_loadu_si128(s.add(k)));
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        *dst = src;
    }
}

/// Orders the [`stream_line`] stores of this thread before its later stores (an `sfence`), so that
/// a thread that synchronises with it afterwards reads them.
#[inline(always)]
pub fn store_fence() {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE is part of the x86-64 baseline.
    unsafe {
        std::arch::x86_64::_mm_sfence()
    };
}
