//! Every processor intrinsic of conbal-core, behind safe functions: prefetch hints, non-temporal
//! stores, and the four-cells-at-a-time pass over the 32-bit cells of the `mindlin-deresiewicz`
//! grid (AVX2, known at compile time in a native build, otherwise detected at run time). The pass
//! gives the same numbers, bit for bit, as the scalar code beside it: the same operations in the
//! same order, IEEE roots and quotients exact in every width, and its sums in the same four
//! lanes.
#![allow(unsafe_code)]

/// Whether the processor has AVX2: known when compiling for it (`target-cpu=native` on such a
/// machine), otherwise detected at run time (a cached check, but about 20 instructions a call).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn avx2() -> bool {
    cfg!(target_feature = "avx2") || std::is_x86_feature_detected!("avx2")
}

/// The constants of one step's pass over the grid's cells fully in contact (see
/// `law::mindlin_deresiewicz::store` for the two forms of a cell).
pub struct WordPass {
    /// Tangential displacement increment of the step in the contact's frame (m).
    pub du: [f64; 2],
    /// The shift that decodes the fixed cells (the contact's, with this step's increment) (m).
    pub shift: [f64; 2],
    /// The shift the fixed cells are written with (m).
    pub enc: [f64; 2],
    /// Quantum of the fixed cells (m) and its inverse (1/m).
    pub q: f64,
    /// 1/q (1/m).
    pub inv_q: f64,
    /// λ = μE*/(4G*).
    pub lambda: f64,
    /// Overlap now (m).
    pub d: f64,
    /// Overlap at the last step (m): the limits of the cells on their limit.
    pub d_old: f64,
    /// c3 = dx²/(3R*) (m).
    pub c3: f64,
    /// Every fixed cell is rewritten (the shift is folded).
    pub fold: bool,
}

/// Largest integer of a fixed cell's components.
pub const FIX: f64 = 32767.0;

/// The tangent of half a direction's angle is held in units of 1 / (2³⁰ − 1).
pub const HALF_TAN: f64 = 1_073_741_823.0;

/// The integers of a fixed cell.
#[inline(always)]
pub fn fixed(w: u32) -> [f64; 2] {
    [(w as u16 as i16) as f64, ((w >> 16) as u16 as i16) as f64]
}

/// A fixed cell of `s` quanta (rounded; scaled back into range along its direction if larger).
#[inline(always)]
pub fn to_fixed(s: [f64; 2]) -> u32 {
    let big = s[0].abs().max(s[1].abs());
    let f = if big > FIX { FIX / big } else { 1.0 };
    let x = round_even(s[0] * f) as i16 as u16 as u32;
    let y = round_even(s[1] * f) as i16 as u16 as u32;
    x | (y << 16)
}

/// The displacement of a cell on its limit `lim` (m): the direction of word `w` times it.
#[inline(always)]
pub fn on_limit(w: u32, lim: f64) -> [f64; 2] {
    let t = (((w << 1) as i32) >> 1) as f64 * (1.0 / HALF_TAN);
    let f = lim / (1.0 + t * t);
    let x = f * (1.0 - t * t);
    [if w >> 31 != 0 { -x } else { x }, f * (2.0 * t)]
}

/// The word of a cell on its limit in the direction of `v`, of length `l` > 0: the tangent of
/// half the angle from ±t1 (the sign of v's first component in the last bit).
#[inline(always)]
pub fn to_direction(v: [f64; 2], l: f64) -> u32 {
    let t = v[1] / (l + v[0].abs());
    let i = round_even(t * HALF_TAN) as i32;
    ((i as u32) & 0x7fff_ffff) | (((v[0] < 0.0) as u32) << 31)
}

/// Sums of a pass in four lanes: lane j holds the cells first + j, first + j + 4, … (the load
/// and the slip work per unit stiffness and width), and the cells that stuck.
#[derive(Clone, Copy, Debug, Default)]
pub struct WordSums {
    /// Σ of the cells' first components (m), by lane.
    pub tx: [f64; 4],
    /// Σ of the cells' second components (m), by lane.
    pub ty: [f64; 4],
    /// Σ lim (|v| − lim) of the cells that slipped (m²), by lane.
    pub work: [f64; 4],
    /// Cells that stuck.
    pub stuck: usize,
}

/// What one cell did: its new word, whether it is on its limit, its displacement (m) and slip
/// work per unit stiffness and width (m², zero if it stuck).
#[derive(Clone, Copy, Debug)]
pub struct CellStep {
    /// The cell's new word.
    pub word: u32,
    /// It slipped: the word holds its direction.
    pub on: bool,
    /// Its displacement (m).
    pub v: [f64; 2],
    /// Its slip work per unit stiffness and width (m²).
    pub work: f64,
}

/// `x` rounded to the nearest integer, ties to even, for |x| < 2⁵² (the vector rounding's
/// result, bit for bit, without the library call that `round_ties_even` is on the x86-64
/// baseline).
#[inline(always)]
pub fn round_even(x: f64) -> f64 {
    const BIG: f64 = 4_503_599_627_370_496.0;
    ((x.abs() + BIG) - BIG).copysign(x)
}

/// `x` if positive, else +0 (a select, so that both widths give the same zero).
#[inline(always)]
fn positive(x: f64) -> f64 {
    if x > 0.0 {
        x
    } else {
        0.0
    }
}

impl WordPass {
    /// Steps cell `k` (word `w`, on its limit if `on`), fully in contact before and after: the
    /// scalar form of [`WordPass::run`]'s four lanes.
    #[inline(always)]
    pub fn cell(&self, k: usize, w: u32, on: bool) -> CellStep {
        let kf = k as f64;
        let poly = self.c3 * ((3.0 * kf) * (kf + 1.0) + 1.0);
        let lim_old = positive(self.lambda * (self.d_old - poly));
        let lim = positive(self.lambda * (self.d - poly));
        let v = if on {
            let u = on_limit(w, lim_old);
            [u[0] + self.du[0], u[1] + self.du[1]]
        } else {
            let s = fixed(w);
            [s[0] * self.q + self.shift[0], s[1] * self.q + self.shift[1]]
        };
        let qq = v[0] * v[0] + v[1] * v[1];
        if qq > lim * lim {
            let l = qq.sqrt();
            let r = lim / l;
            CellStep {
                word: to_direction(v, l),
                on: true,
                v: [v[0] * r, v[1] * r],
                work: lim * (l - lim),
            }
        } else {
            let word = if on || self.fold { self.fixed(v) } else { w };
            CellStep {
                word,
                on: false,
                v,
                work: 0.0,
            }
        }
    }

    /// The fixed word of displacement `v` (m): rounded to the quantum, scaled back into range
    /// along its direction if larger.
    #[inline(always)]
    pub fn fixed(&self, v: [f64; 2]) -> u32 {
        to_fixed([
            (v[0] - self.enc[0]) * self.inv_q,
            (v[1] - self.enc[1]) * self.inv_q,
        ])
    }

    /// Steps the cells `first..to` four at a time while four remain, their sums into `s`;
    /// returns the first cell not stepped (`first` without AVX2: the caller steps the rest by
    /// [`WordPass::cell`], lane (k − first) mod 4).
    #[inline(always)]
    pub fn run(
        &self,
        cells: &mut [u32],
        mask: &mut [u64],
        first: usize,
        to: usize,
        s: &mut WordSums,
    ) -> usize {
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: AVX2 is present (checked just above); the pass reads and writes only the
            // cells below min(to, cells.len()) and the mask words that hold their bits.
            return unsafe { self.run_avx2(cells, mask, first, to, s) };
        }
        let _ = (cells, mask, to, s);
        first
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn run_avx2(
        &self,
        cells: &mut [u32],
        mask: &mut [u64],
        mut k: usize,
        to: usize,
        s: &mut WordSums,
    ) -> usize {
        use std::arch::x86_64::*;
        let to = to.min(cells.len()).min(64 * mask.len().min(16));
        // Each group's bits are read from a copy taken before the pass: read from the mask it
        // writes, every group would wait for the previous one's slip test (a store-to-load
        // chain through the mask word), and the groups could not overlap.
        let mut before = [0u64; 16];
        for (b, m) in before.iter_mut().zip(mask.iter()) {
            *b = *m;
        }
        let set = |x: f64| _mm256_set1_pd(x);
        let (lambda, d, d_old, c3) = (set(self.lambda), set(self.d), set(self.d_old), set(self.c3));
        let (q, inv_q, fix, ht) = (set(self.q), set(self.inv_q), set(FIX), set(HALF_TAN));
        let inv_ht = set(1.0 / HALF_TAN);
        let (dux, duy) = (set(self.du[0]), set(self.du[1]));
        let (shx, shy) = (set(self.shift[0]), set(self.shift[1]));
        let (enx, eny) = (set(self.enc[0]), set(self.enc[1]));
        let (one, two, three, four, zero) =
            (set(1.0), set(2.0), set(3.0), set(4.0), _mm256_setzero_pd());
        let abs = _mm256_castsi256_pd(_mm256_set1_epi64x(0x7fff_ffff_ffff_ffff));
        let lanes = _mm256_setr_epi64x(1, 2, 4, 8);
        let low = _mm256_setr_epi32(0, 2, 4, 6, 0, 2, 4, 6);
        let fold = _mm_set1_epi32(if self.fold { -1 } else { 0 });
        let mut kf = _mm256_setr_pd(k as f64, (k + 1) as f64, (k + 2) as f64, (k + 3) as f64);
        let mut tx = _mm256_loadu_pd(s.tx.as_ptr());
        let mut ty = _mm256_loadu_pd(s.ty.as_ptr());
        let mut wk = _mm256_loadu_pd(s.work.as_ptr());
        // The low halves of four 64-bit masks: four 32-bit masks.
        let narrow = |m: __m256d| {
            _mm256_castsi256_si128(_mm256_permutevar8x32_epi32(_mm256_castpd_si256(m), low))
        };
        while k + 4 <= to {
            // SAFETY: k + 4 <= cells.len().
            let w = _mm_loadu_si128(cells.as_ptr().add(k) as *const __m128i);
            let bits = on4(&before, k);
            let on = _mm256_castsi256_pd(_mm256_cmpeq_epi64(
                _mm256_and_si256(_mm256_set1_epi64x(bits as i64), lanes),
                lanes,
            ));
            let poly = _mm256_mul_pd(
                c3,
                _mm256_add_pd(
                    _mm256_mul_pd(_mm256_mul_pd(three, kf), _mm256_add_pd(kf, one)),
                    one,
                ),
            );
            let pos = |x: __m256d| _mm256_and_pd(_mm256_cmp_pd(x, zero, _CMP_GT_OQ), x);
            let lim_old = pos(_mm256_mul_pd(lambda, _mm256_sub_pd(d_old, poly)));
            let lim = pos(_mm256_mul_pd(lambda, _mm256_sub_pd(d, poly)));
            // Fixed cells.
            let sx = _mm256_cvtepi32_pd(_mm_srai_epi32(_mm_slli_epi32(w, 16), 16));
            let sy = _mm256_cvtepi32_pd(_mm_srai_epi32(w, 16));
            let fx = _mm256_add_pd(_mm256_mul_pd(sx, q), shx);
            let fy = _mm256_add_pd(_mm256_mul_pd(sy, q), shy);
            // Cells on their limit (decoded only if one is: groups are mostly of one kind, inner
            // cells fixed and outer ones on their limits, so the branch is well predicted).
            let (vx, vy) = if bits != 0 {
                let t = _mm256_mul_pd(
                    _mm256_cvtepi32_pd(_mm_srai_epi32(_mm_slli_epi32(w, 1), 1)),
                    inv_ht,
                );
                let tt = _mm256_mul_pd(t, t);
                let f = _mm256_div_pd(lim_old, _mm256_add_pd(one, tt));
                let sign = _mm256_slli_epi64(_mm256_cvtepu32_epi64(_mm_srli_epi32(w, 31)), 63);
                let ox = _mm256_xor_pd(
                    _mm256_mul_pd(f, _mm256_sub_pd(one, tt)),
                    _mm256_castsi256_pd(sign),
                );
                let oy = _mm256_mul_pd(f, _mm256_mul_pd(two, t));
                (
                    _mm256_blendv_pd(fx, _mm256_add_pd(ox, dux), on),
                    _mm256_blendv_pd(fy, _mm256_add_pd(oy, duy), on),
                )
            } else {
                (fx, fy)
            };
            // The slip test; the radial returns and the directions only if a lane slips.
            let qq = _mm256_add_pd(_mm256_mul_pd(vx, vx), _mm256_mul_pd(vy, vy));
            let slip = _mm256_cmp_pd(qq, _mm256_mul_pd(lim, lim), _CMP_GT_OQ);
            let slipped = _mm256_movemask_pd(slip) as u64;
            const NEAR: i32 = _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC;
            let (wx, wy, dirw) = if slipped != 0 {
                let l = _mm256_sqrt_pd(qq);
                let r = _mm256_div_pd(lim, l);
                let work = _mm256_and_pd(_mm256_mul_pd(lim, _mm256_sub_pd(l, lim)), slip);
                wk = _mm256_add_pd(wk, work);
                let tn = _mm256_div_pd(vy, _mm256_add_pd(l, _mm256_and_pd(vx, abs)));
                let ti = _mm256_cvtpd_epi32(_mm256_round_pd::<NEAR>(_mm256_mul_pd(tn, ht)));
                let neg = narrow(_mm256_cmp_pd(vx, zero, _CMP_LT_OQ));
                let dirw = _mm_or_si128(
                    _mm_and_si128(ti, _mm_set1_epi32(0x7fff_ffff)),
                    _mm_slli_epi32(_mm_srli_epi32(neg, 31), 31),
                );
                (
                    _mm256_blendv_pd(vx, _mm256_mul_pd(vx, r), slip),
                    _mm256_blendv_pd(vy, _mm256_mul_pd(vy, r), slip),
                    dirw,
                )
            } else {
                (vx, vy, w)
            };
            tx = _mm256_add_pd(tx, wx);
            ty = _mm256_add_pd(ty, wy);
            // The fixed form of a cell that sticks, if it was on its limit or the shift is
            // folded (scaled back into range only if a lane is out of it).
            let rewrite = _mm_andnot_si128(narrow(slip), _mm_or_si128(narrow(on), fold));
            let w = if _mm_movemask_epi8(rewrite) != 0 {
                let ex = _mm256_mul_pd(_mm256_sub_pd(vx, enx), inv_q);
                let ey = _mm256_mul_pd(_mm256_sub_pd(vy, eny), inv_q);
                let big = _mm256_max_pd(_mm256_and_pd(ex, abs), _mm256_and_pd(ey, abs));
                let over = _mm256_cmp_pd(big, fix, _CMP_GT_OQ);
                let fs = if _mm256_movemask_pd(over) != 0 {
                    _mm256_blendv_pd(one, _mm256_div_pd(fix, big), over)
                } else {
                    one
                };
                let ix = _mm256_cvtpd_epi32(_mm256_round_pd::<NEAR>(_mm256_mul_pd(ex, fs)));
                let iy = _mm256_cvtpd_epi32(_mm256_round_pd::<NEAR>(_mm256_mul_pd(ey, fs)));
                let fixw = _mm_or_si128(
                    _mm_and_si128(ix, _mm_set1_epi32(0xffff)),
                    _mm_slli_epi32(iy, 16),
                );
                _mm_blendv_epi8(w, fixw, rewrite)
            } else {
                w
            };
            let out = _mm_blendv_epi8(w, dirw, narrow(slip));
            // SAFETY: as the load.
            _mm_storeu_si128(cells.as_mut_ptr().add(k) as *mut __m128i, out);
            set4(mask, k, slipped);
            s.stuck += 4 - slipped.count_ones() as usize;
            k += 4;
            kf = _mm256_add_pd(kf, four);
        }
        _mm256_storeu_pd(s.tx.as_mut_ptr(), tx);
        _mm256_storeu_pd(s.ty.as_mut_ptr(), ty);
        _mm256_storeu_pd(s.work.as_mut_ptr(), wk);
        k
    }
}

/// The on-limit bits of cells k..k + 4 (bit j: cell k + j).
#[inline(always)]
fn on4(mask: &[u64], k: usize) -> u32 {
    let (i, b) = (k >> 6, k & 63);
    let lo = mask[i] >> b;
    let hi = if b > 60 { mask[i + 1] << (64 - b) } else { 0 };
    ((lo | hi) & 0xf) as u32
}

/// Sets the on-limit bits of cells k..k + 4 to `bits` (bit j: cell k + j).
#[inline(always)]
fn set4(mask: &mut [u64], k: usize, bits: u64) {
    for j in 0..4 {
        let c = k + j;
        let bit = 1u64 << (c & 63);
        let w = &mut mask[c >> 6];
        *w = if (bits >> j) & 1 != 0 {
            *w | bit
        } else {
            *w & !bit
        };
    }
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
