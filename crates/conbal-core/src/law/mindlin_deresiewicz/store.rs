//! How a `mindlin-deresiewicz` history is held: nothing for a pair out of contact, otherwise one
//! allocation of 64-bit words holding a header and the field (a line's pieces, or the grid's
//! cells at 32 bits each), so that a contact costs about 310 bytes instead of 1.2 kB
//! (`docs/contact-law.md`, "Memory").
//!
//! A grid cell is one word of 32 bits, in one of two forms (its bit in the mask says which):
//! - **fixed**: two 16-bit integers, the cell's displacement less the contact's common `shift`,
//!   in units of the quantum q = 1.5 λ X²/(R* · 32767). A cell that sticks moves with the
//!   contact, which moves `shift` only, so it is never rounded again while it sticks;
//! - **on its limit**: a cell that slipped at its last update sits on its Coulomb limit, known
//!   from the overlap, so only its direction is stored, as the tangent of half its angle in 31
//!   bits (resolution 2e-9 rad), the sign of its first component in the last bit.
//!
//! Every slipping cell is thus stored to 2e-9 of its direction, and a sticking cell is rounded
//! (to 2e-5 of the grid's largest limit) only when it starts to stick.

use super::LinePiece;
use bytemuck::{Pod, Zeroable};
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// History of a `mindlin-deresiewicz` contact; `Default` is a fresh contact (or a pair out of
/// contact), which holds nothing. 16 bytes a pair; a contact's header and field are one
/// allocation (module docs).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MdHistory {
    rec: Option<Box<[u64]>>,
}

/// Flags and counts common to both forms (first word of every record).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(super) struct Meta {
    /// [`GRID`] and [`COARSE`].
    pub(super) flags: u8,
    /// Steps since the last full pass.
    pub(super) age: u8,
    /// Inner cells (on a line: pieces) of the lazy prefix.
    pub(super) lazy: u16,
    /// Grid: the cells M of the law; line: the pieces held.
    pub(super) m: u16,
    /// Cells (line: pieces) the allocation has room for.
    pub(super) cap: u16,
}

/// [`Meta::flags`]: the field is on the grid.
pub(super) const GRID: u8 = 1;
/// [`Meta::flags`]: the grid's cells are held in pairs (full sliding).
pub(super) const COARSE: u8 = 2;

/// Header of a history on the grid.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(super) struct GridHead {
    pub(super) meta: Meta,
    /// First axis of the tangent-plane frame (unit); t2 = n × t1.
    pub(super) t1: [f64; 3],
    /// Extent X of the cell grid (m).
    pub(super) extent: f64,
    /// Overlap δ at the last step (m): the contact radius then, min(√(R*δ), X), and the limits
    /// of the cells on their limit.
    pub(super) d: f64,
    /// Overlap at the last full pass (m).
    pub(super) d_ref: f64,
    /// Displacement common to every fixed cell, in the frame (m). Each full pass folds its whole
    /// quanta into the fixed cells, so from one full pass to the next it is the contact's
    /// motion to within half a quantum.
    pub(super) shift: [f64; 2],
    /// Σ of the fixed parts (quantum × integers) of the lazy cells (m).
    pub(super) lazy_sum: [f64; 2],
}

impl GridHead {
    /// Contact radius a at the last step (m): √(R*δ), within the grid.
    #[inline(always)]
    pub(super) fn radius(&self, c: &crate::law::PairConst) -> f64 {
        (c.r_star * self.d).sqrt().min(self.extent)
    }
}

/// Header of a history on a line.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
struct LineHead {
    meta: Meta,
    t1: [f64; 3],
    a: f64,
    d_ref: f64,
    dir: [f64; 2],
    pending: f64,
    lazy_sum: f64,
}

const GRID_WORDS: usize = std::mem::size_of::<GridHead>() / 8;
const LINE_WORDS: usize = std::mem::size_of::<LineHead>() / 8;

/// Words of the mask of `m` cells.
fn mask_words(m: usize) -> usize {
    m.div_ceil(64)
}

/// A history on a line, taken out of its record to be stepped (its pieces in a vector reused
/// from step to step).
#[derive(Clone, Debug, Default)]
pub(super) struct Line {
    /// First axis of the tangent-plane frame (unit).
    pub(super) t1: DVec3,
    /// Contact radius a at the last step (m).
    pub(super) a: f64,
    /// Overlap at the last full pass (m).
    pub(super) d_ref: f64,
    /// Direction (unit, in the frame) of every displacement; zero while the field is zero.
    pub(super) dir: [f64; 2],
    /// Displacement not yet applied to the lazy pieces, along `dir` (m).
    pub(super) pending: f64,
    /// ∫ s dx over the lazy pieces, without `pending` (m²).
    pub(super) lazy_sum: f64,
    /// Pieces of the lazy prefix.
    pub(super) lazy: u32,
    /// Steps since the last full pass.
    pub(super) age: u32,
    /// The field, innermost piece first.
    pub(super) line: Vec<LinePiece>,
}

thread_local! {
    /// The vector a line's pieces are stepped in (reused: no allocation per step).
    static PIECES: std::cell::RefCell<Vec<LinePiece>> = const { std::cell::RefCell::new(Vec::new()) };
}

impl Line {
    /// Returns the pieces' vector for reuse.
    pub(super) fn recycle(self) {
        let mut v = self.line;
        v.clear();
        PIECES.with_borrow_mut(|p| {
            if p.capacity() < v.capacity() {
                *p = v;
            }
        });
    }
}

/// The parts of a grid record: header, mask (bit k: cell k is on its limit) and cells.
pub(super) struct GridMut<'a> {
    pub(super) head: &'a mut GridHead,
    pub(super) mask: &'a mut [u64],
    pub(super) cells: &'a mut [u32],
}

impl GridMut<'_> {
    /// Whether cell `k` is on its limit.
    #[inline(always)]
    pub(super) fn on_limit(&self, k: usize) -> bool {
        (self.mask[k >> 6] >> (k & 63)) & 1 != 0
    }
    /// Sets whether cell `k` is on its limit.
    #[inline(always)]
    pub(super) fn set_on_limit(&mut self, k: usize, on: bool) {
        let bit = 1u64 << (k & 63);
        let w = &mut self.mask[k >> 6];
        *w = if on { *w | bit } else { *w & !bit };
    }
}

/// The parts of a grid record, read only.
pub(super) struct GridRef<'a> {
    pub(super) head: &'a GridHead,
    pub(super) mask: &'a [u64],
    pub(super) cells: &'a [u32],
}

impl GridRef<'_> {
    /// Whether cell `k` is on its limit.
    #[inline(always)]
    pub(super) fn on_limit(&self, k: usize) -> bool {
        (self.mask[k >> 6] >> (k & 63)) & 1 != 0
    }
}

impl MdHistory {
    /// The record's first word, if any.
    fn meta(&self) -> Option<Meta> {
        self.rec
            .as_ref()
            .map(|r| bytemuck::cast_slice::<u64, Meta>(&r[..1])[0])
    }

    /// Whether the history holds nothing (a fresh contact).
    pub fn is_fresh(&self) -> bool {
        self.rec.is_none()
    }

    /// Whether the field is held on the cell grid.
    pub fn on_grid(&self) -> bool {
        self.meta().is_some_and(|m| m.flags & GRID != 0)
    }

    /// Whether the grid's cells are held in pairs (full sliding).
    pub fn coarse(&self) -> bool {
        self.meta().is_some_and(|m| m.flags & COARSE != 0)
    }

    /// Cells M of the grid (0 when not on the grid).
    pub fn cells(&self) -> usize {
        match self.meta() {
            Some(m) if m.flags & GRID != 0 => m.m as usize,
            _ => 0,
        }
    }

    /// Steps since the last full pass.
    pub fn age(&self) -> u32 {
        self.meta().map_or(0, |m| m.age as u32)
    }

    /// Pieces held on a line (0 when not on a line).
    pub fn pieces(&self) -> usize {
        match self.meta() {
            Some(m) if m.flags & GRID == 0 => m.m as usize,
            _ => 0,
        }
    }

    /// Bytes the record occupies (0 for a fresh history).
    pub fn record_bytes(&self) -> usize {
        self.rec.as_ref().map_or(0, |r| 8 * r.len())
    }

    /// Forgets everything: a fresh contact.
    pub(super) fn clear(&mut self) {
        self.rec = None;
    }

    /// The line, taken out to be stepped (fresh: an empty line).
    pub(super) fn take_line(&self) -> Line {
        let mut v = PIECES.with_borrow_mut(std::mem::take);
        v.clear();
        let Some(r) = self.rec.as_ref() else {
            return Line {
                line: v,
                ..Line::default()
            };
        };
        let h: LineHead = bytemuck::cast_slice::<u64, LineHead>(&r[..LINE_WORDS])[0];
        let n = h.meta.m as usize;
        v.extend_from_slice(&bytemuck::cast_slice::<u64, LinePiece>(&r[LINE_WORDS..])[..n]);
        Line {
            t1: DVec3::from_array(h.t1),
            a: h.a,
            d_ref: h.d_ref,
            dir: h.dir,
            pending: h.pending,
            lazy_sum: h.lazy_sum,
            lazy: h.meta.lazy as u32,
            age: h.meta.age as u32,
            line: v,
        }
    }

    /// Stores a stepped line back (its vector returned for reuse).
    pub(super) fn put_line(&mut self, l: Line) {
        let n = l.line.len();
        let fits = self
            .meta()
            .is_some_and(|m| m.flags & GRID == 0 && m.cap as usize >= n);
        if !fits {
            // Room for a few more pieces, so that a growing line is not re-allocated each step.
            let cap = (n + 3) & !3;
            self.rec = Some(vec![0u64; LINE_WORDS + 3 * cap].into_boxed_slice());
            let r = self.rec.as_mut().expect("just made");
            bytemuck::cast_slice_mut::<u64, Meta>(&mut r[..1])[0].cap = cap as u16;
        }
        let r = self.rec.as_mut().expect("a record");
        let (head, rest) = r.split_at_mut(LINE_WORDS);
        let h = &mut bytemuck::cast_slice_mut::<u64, LineHead>(head)[0];
        h.meta = Meta {
            flags: 0,
            age: l.age.min(255) as u8,
            lazy: l.lazy as u16,
            m: n as u16,
            cap: h.meta.cap,
        };
        (h.t1, h.a, h.d_ref, h.dir) = (l.t1.to_array(), l.a, l.d_ref, l.dir);
        (h.pending, h.lazy_sum) = (l.pending, l.lazy_sum);
        bytemuck::cast_slice_mut::<u64, LinePiece>(rest)[..n].copy_from_slice(&l.line);
        l.recycle();
    }

    /// Makes the history a grid of `m` cells (all fixed at zero, nothing on its limit) with room
    /// for `cap` of them, and the header `head` (its flags and counts are set here).
    pub(super) fn make_grid(&mut self, m: usize, cap: usize, head: GridHead) {
        let cap = cap.min(m).next_multiple_of(2);
        let mut r = vec![0u64; GRID_WORDS + mask_words(m) + cap / 2].into_boxed_slice();
        let h = &mut bytemuck::cast_slice_mut::<u64, GridHead>(&mut r[..GRID_WORDS])[0];
        *h = head;
        h.meta.flags |= GRID;
        h.meta.m = m as u16;
        h.meta.cap = cap as u16;
        self.rec = Some(r);
    }

    /// Grows (or shrinks) the room of a grid to `cap` cells (kept within M, even); the cells
    /// that are kept keep their words, new ones are fixed at zero.
    pub(super) fn set_cap(&mut self, cap: usize) {
        let g = self.grid();
        let m = g.head.meta.m as usize;
        let cap = cap.clamp(2, m).next_multiple_of(2);
        if cap == g.head.meta.cap as usize {
            return;
        }
        let keep = (g.head.meta.cap as usize).min(cap);
        let mw = mask_words(m);
        let mut r = vec![0u64; GRID_WORDS + mw + cap / 2].into_boxed_slice();
        let old = self.rec.as_ref().expect("a grid");
        r[..GRID_WORDS + mw + keep / 2].copy_from_slice(&old[..GRID_WORDS + mw + keep / 2]);
        bytemuck::cast_slice_mut::<u64, GridHead>(&mut r[..GRID_WORDS])[0]
            .meta
            .cap = cap as u16;
        self.rec = Some(r);
    }

    /// The grid's parts (the history must be on the grid).
    #[inline(always)]
    pub(super) fn grid_mut(&mut self) -> GridMut<'_> {
        let r = self.rec.as_mut().expect("a grid");
        let (head, rest) = r.split_at_mut(GRID_WORDS);
        let head = &mut bytemuck::cast_slice_mut::<u64, GridHead>(head)[0];
        let (mask, cells) = rest.split_at_mut(mask_words(head.meta.m as usize));
        GridMut {
            head,
            mask,
            cells: bytemuck::cast_slice_mut(cells),
        }
    }

    /// The grid's parts, read only (the history must be on the grid).
    #[inline(always)]
    pub(super) fn grid(&self) -> GridRef<'_> {
        let r = self.rec.as_ref().expect("a grid");
        let (head, rest) = r.split_at(GRID_WORDS);
        let head = &bytemuck::cast_slice::<u64, GridHead>(head)[0];
        let (mask, cells) = rest.split_at(mask_words(head.meta.m as usize));
        GridRef {
            head,
            mask,
            cells: bytemuck::cast_slice(cells),
        }
    }

    /// The record's words, if any (for prefetching).
    #[inline(always)]
    pub(super) fn record(&self) -> Option<&[u64]> {
        self.rec.as_deref()
    }

    /// The frame's first axis t1, in either form (both headers hold it after the first word).
    pub(super) fn t1_mut(&mut self) -> Option<&mut [f64; 3]> {
        let r = self.rec.as_mut()?;
        Some(&mut bytemuck::cast_slice_mut::<u64, [f64; 3]>(&mut r[1..4])[0])
    }

    /// The history of the same contact seen from the other particle (n → −n): t2 = n × t1
    /// changes sign with t1 kept, so every first component in the frame changes sign (a line's
    /// pieces are along its direction, which alone changes).
    pub(super) fn mirror(&mut self) {
        if self.is_fresh() {
            return;
        }
        if !self.on_grid() {
            let mut l = self.take_line();
            l.dir[0] = -l.dir[0];
            self.put_line(l);
            return;
        }
        let g = self.grid_mut();
        let n = g.cells.len();
        for k in 0..n {
            let w = g.cells[k];
            g.cells[k] = if g.on_limit(k) {
                w ^ (1 << 31)
            } else {
                let x = (w as u16 as i16).wrapping_neg() as u16 as u32;
                x | (w & 0xffff_0000)
            };
        }
        let h = &mut *g.head;
        for x in [&mut h.shift, &mut h.lazy_sum] {
            x[0] = -x[0];
        }
    }

    /// Whether the record is well formed for a law of `cells` cells: its sizes agree with its
    /// counts, the lazy prefix lies inside the field, and its numbers are finite.
    pub(crate) fn is_consistent(&self, cells: usize) -> bool {
        let Some(r) = self.rec.as_ref() else {
            return true;
        };
        if r.is_empty() {
            return false;
        }
        let meta = bytemuck::cast_slice::<u64, Meta>(&r[..1])[0];
        let finite = |xs: &[f64]| xs.iter().all(|x| x.is_finite());
        if meta.flags & GRID != 0 {
            let (m, cap) = (meta.m as usize, meta.cap as usize);
            if m != cells
                || r.len() != GRID_WORDS + mask_words(m) + cap / 2
                || cap % 2 != 0
                || cap > m
                || meta.lazy as usize > cap
            {
                return false;
            }
            let h = self.grid().head;
            finite(&h.t1)
                && finite(&[h.extent, h.d, h.d_ref])
                && finite(&h.shift)
                && finite(&h.lazy_sum)
        } else {
            let (n, cap) = (meta.m as usize, meta.cap as usize);
            if meta.flags != 0
                || r.len() != LINE_WORDS + 3 * cap
                || n > cap
                || n > super::LINE_PIECES + 1
                || meta.lazy as usize > n
            {
                return false;
            }
            let l = self.take_line();
            let ok = finite(&l.t1.to_array())
                && finite(&[l.a, l.d_ref, l.pending, l.lazy_sum])
                && finite(&l.dir)
                && l.line
                    .iter()
                    .all(|p| p.x1.is_finite() && p.p.is_finite() && p.q.is_finite());
            l.recycle();
            ok
        }
    }
}
