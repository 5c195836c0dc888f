//! Every processor intrinsic of conbal-core, behind safe functions: prefetch hints, paired square
//! roots and quotients (SSE2, the x86-64 baseline) and the four-cells-at-a-time radial returns of
//! the `mindlin-deresiewicz` grid (AVX2, known at compile time in a native build, otherwise
//! detected at run time). Each gives the same numbers, bit for bit, as the scalar code beside it:
//! IEEE roots and quotients are exact in every width, and the operations keep their order.
#![allow(unsafe_code)]

/// Square roots of two numbers; one vector instruction on x86-64 (exact, as the scalar root).
#[inline(always)]
pub fn sqrt2(x: [f64; 2]) -> [f64; 2] {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_loadu_pd, _mm_sqrt_pd, _mm_storeu_pd};
        let mut out = [0.0; 2];
        // SAFETY: SSE2 is part of the x86-64 baseline; the pointers address two f64 each.
        unsafe { _mm_storeu_pd(out.as_mut_ptr(), _mm_sqrt_pd(_mm_loadu_pd(x.as_ptr()))) };
        out
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        [x[0].sqrt(), x[1].sqrt()]
    }
}

/// Quotients a / b of two pairs; one vector instruction on x86-64 (exact, as the scalar division).
#[inline(always)]
pub fn div2(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_div_pd, _mm_loadu_pd, _mm_storeu_pd};
        let mut out = [0.0; 2];
        // SAFETY: SSE2 is part of the x86-64 baseline; the pointers address two f64 each.
        unsafe {
            _mm_storeu_pd(
                out.as_mut_ptr(),
                _mm_div_pd(_mm_loadu_pd(a.as_ptr()), _mm_loadu_pd(b.as_ptr())),
            )
        };
        out
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        [a[0] / b[0], a[1] / b[1]]
    }
}

/// Whether the processor has AVX2: known when compiling for it (`target-cpu=native` on such a
/// machine), otherwise detected at run time (a cached check, but about 20 instructions a call).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn avx2() -> bool {
    cfg!(target_feature = "avx2") || std::is_x86_feature_detected!("avx2")
}

/// The state of one step that the cells fully in contact need: the displacement increment in the
/// (t1, t2) frame (m), λ = μE*/(4G*), the overlap δ (m), and c3 = dx²/(3R*) (m).
pub struct CellPass {
    /// Tangential displacement increment of the step in the contact's frame (m).
    pub du: [f64; 2],
    /// λ = μE*/(4G*): the Coulomb limit of a spring per unit of δ − x²/R*.
    pub lambda: f64,
    /// Overlap δ (m).
    pub d: f64,
    /// dx²/(3R*) (m), dx the cell width.
    pub c3: f64,
}

/// Sums over the cells of one pass: displacement sums of even and odd cells (m), slip work per
/// unit stiffness and width of even and odd cells (m²), and the cells that did not slip.
#[derive(Default)]
pub struct CellSums {
    /// Σ u of the even cells (m).
    pub even: [f64; 2],
    /// Σ u of the odd cells (m).
    pub odd: [f64; 2],
    /// Slip work of the even cells per unit stiffness and width (m²).
    pub we: f64,
    /// Slip work of the odd cells per unit stiffness and width (m²).
    pub wo: f64,
    /// Cells that did not slip.
    pub stuck: usize,
}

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

impl CellPass {
    /// The radial returns of cells `idx..full` four at a time, the last one to three under a mask,
    /// giving the numbers of the paired scalar pass bit for bit. Returns false, touching nothing,
    /// when the processor has no AVX2 (the caller then runs the scalar pass).
    #[inline(always)]
    pub fn pass_x4(&self, u: &mut [[f64; 2]], idx: usize, full: usize, s: &mut CellSums) -> bool {
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: AVX2 is present (checked just above); the pass touches only cells below
            // min(full, u.len()).
            unsafe { self.pass_avx2(u, idx, full, s) };
            return true;
        }
        let _ = (u, idx, full, s);
        false
    }

    /// [`CellPass::pass_x4`] four cells at a time: cells k..k+4 are two vectors (x, y, x, y), the
    /// sums (even x, even y, odd x, odd y) take the first pair and then the second, as two steps
    /// of the paired loop do. The last one to three cells are loaded, stored and summed under a
    /// mask instead of by the paired loop and a last odd cell, whose branches the processor
    /// mispredicts (their number differs from contact to contact).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn pass_avx2(&self, u: &mut [[f64; 2]], mut idx: usize, full: usize, s: &mut CellSums) {
        use std::arch::x86_64::*;
        let full = full.min(u.len());
        let lane = _mm256_setr_epi64x(0, 1, 2, 3);
        let du = _mm256_setr_pd(self.du[0], self.du[1], self.du[0], self.du[1]);
        let mut acc = _mm256_setr_pd(s.even[0], s.even[1], s.odd[0], s.odd[1]);
        let mut work = _mm_setr_pd(s.we, s.wo);
        let (lambda, d, c3) = (
            _mm256_set1_pd(self.lambda),
            _mm256_set1_pd(self.d),
            _mm256_set1_pd(self.c3),
        );
        let (one, three, zero) = (
            _mm256_set1_pd(1.0),
            _mm256_set1_pd(3.0),
            _mm256_setzero_pd(),
        );
        // Cell indices as f64 (exact: small integers), advanced by 4 with each block.
        let (mut kf, four) = (
            _mm256_setr_pd(
                idx as f64,
                (idx + 1) as f64,
                (idx + 2) as f64,
                (idx + 3) as f64,
            ),
            _mm256_set1_pd(4.0),
        );
        while idx < full {
            // Cells in this step (1 to 4), and the masks of their doubles and of the cells.
            let r = (full - idx).min(4) as i64;
            let m01 = _mm256_cmpgt_epi64(_mm256_set1_epi64x(2 * r), lane);
            let m23 = _mm256_cmpgt_epi64(_mm256_set1_epi64x(2 * r - 4), lane);
            let cells = _mm256_castsi256_pd(_mm256_cmpgt_epi64(_mm256_set1_epi64x(r), lane));
            // λ (δ − c3 ((3k)(k + 1) + 1)), then max(·, 0), as `lim`.
            let poly = _mm256_add_pd(
                _mm256_mul_pd(_mm256_mul_pd(three, kf), _mm256_add_pd(kf, one)),
                one,
            );
            let lim = _mm256_mul_pd(lambda, _mm256_sub_pd(d, _mm256_mul_pd(c3, poly)));
            let lim = _mm256_max_pd(lim, zero);
            // SAFETY (pointer reads and writes): the cells idx..idx + r are below full ≤ u.len(),
            // and the masked loads and stores touch no other; a cell is two f64.
            let p = u.as_mut_ptr().add(idx) as *mut f64;
            let v01 = _mm256_add_pd(_mm256_maskload_pd(p, m01), du);
            let v23 = _mm256_add_pd(_mm256_maskload_pd(p.add(4), m23), du);
            // hadd: (x0² + y0², x2² + y2², x1² + y1², x3² + y3²), then into cell order.
            let q = _mm256_hadd_pd(_mm256_mul_pd(v01, v01), _mm256_mul_pd(v23, v23));
            let q = _mm256_permute4x64_pd(q, 0b11_01_10_00);
            let slip = _mm256_and_pd(_mm256_cmp_pd(q, _mm256_mul_pd(lim, lim), _CMP_GT_OQ), cells);
            let bits = _mm256_movemask_pd(slip);
            // The radial returns of the slipping cells, computed whether any slips or not (a
            // branch on it mispredicts); the others keep their trial displacement.
            let l = _mm256_sqrt_pd(q);
            let ratio = _mm256_div_pd(lim, l);
            let r01 = _mm256_permute4x64_pd(ratio, 0b01_01_00_00);
            let r23 = _mm256_permute4x64_pd(ratio, 0b11_11_10_10);
            let s01 = _mm256_permute4x64_pd(slip, 0b01_01_00_00);
            let s23 = _mm256_permute4x64_pd(slip, 0b11_11_10_10);
            let w01 = _mm256_blendv_pd(v01, _mm256_mul_pd(v01, r01), s01);
            let w23 = _mm256_blendv_pd(v23, _mm256_mul_pd(v23, r23), s23);
            // Slip work λ-limit × (|v| − limit) of the slipping cells, 0 for the others:
            // (w0, w1) added first, then (w2, w3).
            let w = _mm256_and_pd(_mm256_mul_pd(lim, _mm256_sub_pd(l, lim)), slip);
            work = _mm_add_pd(work, _mm256_castpd256_pd128(w));
            work = _mm_add_pd(work, _mm256_extractf128_pd(w, 1));
            s.stuck += r as usize - bits.count_ones() as usize;
            _mm256_maskstore_pd(p, m01, w01);
            _mm256_maskstore_pd(p.add(4), m23, w23);
            // Masked-off cells leave the sums as they are (adding zero would turn −0 into +0).
            let (k01, k23) = (_mm256_castsi256_pd(m01), _mm256_castsi256_pd(m23));
            acc = _mm256_blendv_pd(acc, _mm256_add_pd(acc, w01), k01);
            acc = _mm256_blendv_pd(acc, _mm256_add_pd(acc, w23), k23);
            idx += r as usize;
            kf = _mm256_add_pd(kf, four);
        }
        let mut a = [0.0; 4];
        _mm256_storeu_pd(a.as_mut_ptr(), acc);
        s.even = [a[0], a[1]];
        s.odd = [a[2], a[3]];
        let mut w = [0.0; 2];
        _mm_storeu_pd(w.as_mut_ptr(), work);
        (s.we, s.wo) = (w[0], w[1]);
    }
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
