//! Domain decomposition of the periodic cell, for runs spread over several processes (ranks).
//!
//! Every neighbour rebuild renumbers the particles along a Morton curve of their fractional
//! coordinates ([`morton_key`]); a [`Partition`] cuts that order into contiguous ranges of whole
//! chunks, one per rank, balanced by work. So every sum taken chunk by chunk in particle order
//! (the stress, the energies, the per-particle force sums) is made of the same terms in the same
//! order whatever the number of ranks. A range of the curve covers a set of dyadic boxes of the
//! fractional unit cube ([`morton_boxes`]); since the boxes live in fractional coordinates they
//! follow the cell as it strains and shears, and a rank's ghosts are the particles of other ranks
//! (and the periodic images of any particle) within the search cutoff of its boxes
//! ([`Ghosts`]). All of it is a pure function of the state, which every rank holds the same
//! description of, so the ranks agree on it without talking.

use crate::math::Dim;
use glam::{DVec3, IVec3};
use std::ops::Range;

/// Bits of the Morton grid per axis: 2^21 cells of the fractional unit interval.
pub const KEY_BITS: u32 = 21;

/// Largest grid coordinate, 2^21 − 1; a fractional coordinate f maps to ⌊f (2^21 − 1)⌋.
const GRID_MAX: u64 = (1 << KEY_BITS) - 1;

/// Spreads the low 21 bits of `v` to every third bit (for a 3D Morton key).
fn spread3(v: u64) -> u64 {
    let mut x = v & 0x1f_ffff;
    x = (x | (x << 32)) & 0x1f00000000ffff;
    x = (x | (x << 16)) & 0x1f0000ff0000ff;
    x = (x | (x << 8)) & 0x100f00f00f00f00f;
    x = (x | (x << 4)) & 0x10c30c30c30c30c3;
    x = (x | (x << 2)) & 0x1249249249249249;
    x
}

/// Grid coordinate of a fractional coordinate (clamped to [0, 1]).
fn grid(f: f64) -> u64 {
    ((f.clamp(0.0, 1.0) * GRID_MAX as f64) as u64).min(GRID_MAX)
}

/// Morton (Z-order) key of fractional coordinates `f` (each in [0, 1), wrapped), on a 2^21 grid
/// per axis: x in bit 0 of each triple, y in bit 1, z in bit 2.
pub fn morton_key(f: DVec3) -> u64 {
    spread3(grid(f.x)) | (spread3(grid(f.y)) << 1) | (spread3(grid(f.z)) << 2)
}

/// Contiguous ranges of the particles (in Morton order), one per rank; every boundary but the
/// last is a multiple of the chunk length it was made with.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Partition {
    /// Start of each rank's range, and the particle count last (`ranks + 1` entries).
    starts: Vec<usize>,
}

impl Partition {
    /// Cuts `work.len()` particles into `ranks` ranges of whole chunks of `align` particles, the
    /// work of each (the sum of its particles' `work`, e.g. one plus their listed pairs) as near
    /// the mean as whole chunks allow: boundary k is the chunk boundary nearest to where the work
    /// before it reaches k/ranks of the total. Integer arithmetic only, so every rank finds the
    /// same cut. A rank may get no particles when there are fewer chunks than ranks.
    pub fn balanced(work: &[u64], ranks: usize, align: usize) -> Partition {
        let n = work.len();
        let ranks = ranks.max(1);
        let align = align.max(1);
        let total: u128 = work.iter().map(|&w| w as u128).sum();
        let mut starts = Vec::with_capacity(ranks + 1);
        starts.push(0);
        let (mut at, mut done) = (0usize, 0u128);
        for k in 1..ranks {
            let target = total * k as u128 / ranks as u128;
            let floor = at;
            while at < n && done < target {
                let end = (at + align).min(n);
                let w = work[at..end].iter().map(|&w| w as u128).sum::<u128>();
                // The boundary before the chunk that crosses the target when it is the nearer,
                // unless that leaves this rank nothing.
                if done + w > target && target - done < done + w - target && at > floor {
                    break;
                }
                done += w;
                at = end;
            }
            starts.push(at);
        }
        starts.push(n);
        Partition { starts }
    }

    /// [`Partition::balanced`] from the work of each chunk of `align` particles (`n` particles in
    /// all): the same cut, from one number per chunk.
    pub fn from_chunk_work(chunk_work: &[u64], ranks: usize, align: usize, n: usize) -> Partition {
        let mut p = Partition::balanced(chunk_work, ranks, 1);
        for s in p.starts.iter_mut() {
            *s = (*s * align.max(1)).min(n);
        }
        if let Some(last) = p.starts.last_mut() {
            *last = n;
        }
        p
    }

    /// Ranks.
    pub fn ranks(&self) -> usize {
        self.starts.len() - 1
    }

    /// The particles of rank `r`.
    pub fn range(&self, r: usize) -> Range<usize> {
        self.starts[r]..self.starts[r + 1]
    }

    /// The rank that owns particle `i`.
    pub fn owner(&self, i: usize) -> usize {
        // The last start ≤ i; empty ranges before it are skipped.
        self.starts[1..]
            .partition_point(|&s| s <= i)
            .min(self.ranks() - 1)
    }
}

/// An axis-aligned box of the Morton grid: cells `lo[a] .. lo[a] + side` along each axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GridBox {
    /// First cell along x, y, z.
    pub lo: [u64; 3],
    /// Cells along each axis (a power of two).
    pub side: u64,
}

impl GridBox {
    /// The box in fractional coordinates: [lo, hi) per axis (hi may exceed 1 for the last cell).
    pub fn fractional(&self) -> (DVec3, DVec3) {
        let f = |c: u64| c as f64 / GRID_MAX as f64;
        (
            DVec3::new(f(self.lo[0]), f(self.lo[1]), f(self.lo[2])),
            DVec3::new(
                f(self.lo[0] + self.side),
                f(self.lo[1] + self.side),
                f(self.lo[2] + self.side),
            ),
        )
    }
}

/// The dyadic boxes whose Morton keys make up exactly the keys `keys` (a range of the curve):
/// at most 7 per level and end, some 300 for any range.
pub fn morton_boxes(keys: Range<u64>) -> Vec<GridBox> {
    let mut out = Vec::new();
    let levels = 3 * KEY_BITS;
    // A node of the octree at `shift` (bits below its prefix) covers [base, base + 2^shift).
    fn visit(base: u64, shift: u32, keys: &Range<u64>, out: &mut Vec<GridBox>) {
        let end = base + (1u64 << shift);
        if end <= keys.start || base >= keys.end {
            return;
        }
        if keys.start <= base && end <= keys.end {
            let compact = |k: u64, a: u32| {
                let mut c = 0u64;
                for b in 0..KEY_BITS {
                    c |= ((k >> (3 * b + a)) & 1) << b;
                }
                c
            };
            out.push(GridBox {
                lo: [compact(base, 0), compact(base, 1), compact(base, 2)],
                side: 1 << (shift / 3),
            });
            return;
        }
        for child in 0..8u64 {
            visit(base + (child << (shift - 3)), shift - 3, keys, out);
        }
    }
    visit(0, levels, &keys, &mut out);
    out
}

/// The ghosts of one rank: particles of other ranks, and periodic images of any particle, that
/// lie within the search cutoff of the rank's boxes.
pub struct Ghosts {
    /// The rank's boxes in fractional coordinates, widened by the cutoff across each face.
    boxes: Vec<(DVec3, DVec3)>,
    /// The images to try: every shift of −1, 0, 1 along the periodic axes.
    images: Vec<IVec3>,
    /// The box around every widened box: a point outside it is outside them all (the quick
    /// test that lets a rank try its particles against far ranks cheaply).
    bound: (DVec3, DVec3),
}

impl Ghosts {
    /// The ghost rule of the rank whose particles have the Morton keys `keys` (a range of the
    /// curve), for a search cutoff `cut` (m: twice the largest radius plus the skin) in a cell
    /// whose distances across faces are `widths` (m). Two points closer than `cut` differ by
    /// less than `cut / width` in each fractional coordinate, so a widened box holds every point
    /// within `cut` of the box, in any cell shape.
    pub fn new(keys: Range<u64>, cut: f64, widths: DVec3, dim: Dim) -> Ghosts {
        let nd = dim.n();
        // A margin of round-off on top of the cutoff: the test must never miss a partner.
        let mut pad = DVec3::ZERO;
        for a in 0..nd {
            pad[a] = cut / widths[a] * (1.0 + 1e-9) + 1e-12;
        }
        let boxes = morton_boxes(keys)
            .into_iter()
            .map(|b| {
                let (mut lo, mut hi) = b.fractional();
                for a in 0..3 {
                    if a < nd {
                        lo[a] -= pad[a];
                        hi[a] += pad[a];
                    } else {
                        // Not periodic (2D): every value of the third coordinate is inside.
                        lo[a] = f64::NEG_INFINITY;
                        hi[a] = f64::INFINITY;
                    }
                }
                (lo, hi)
            })
            .collect::<Vec<(DVec3, DVec3)>>();
        let bound = boxes.iter().fold(
            (DVec3::INFINITY, DVec3::NEG_INFINITY),
            |(lo, hi), (a, b)| (lo.min(*a), hi.max(*b)),
        );
        let r = |a: usize| if a < nd { -1..=1 } else { 0..=0 };
        let mut images = Vec::new();
        for z in r(2) {
            for y in r(1) {
                for x in r(0) {
                    images.push(IVec3::new(x, y, z));
                }
            }
        }
        Ghosts {
            boxes,
            images,
            bound,
        }
    }

    /// The images m (of −1, 0, 1 per periodic axis) under which a particle at wrapped fractional
    /// coordinates `s` lies within the cutoff of the rank's boxes, in a fixed order.
    pub fn images_of(&self, s: DVec3) -> impl Iterator<Item = IVec3> + '_ {
        self.images.iter().copied().filter(move |m| {
            let p = s + m.as_dvec3();
            let (lo, hi) = self.bound;
            p.cmpge(lo).all()
                && p.cmplt(hi).all()
                && self
                    .boxes
                    .iter()
                    .any(|(lo, hi)| p.cmpge(*lo).all() && p.cmplt(*hi).all())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::search;
    use crate::math::lcg;
    use crate::state::Cell;
    use glam::DMat3;

    #[test]
    fn morton_boxes_tile_the_range_exactly() {
        let mut seed = 5u64;
        let top = 1u64 << (3 * KEY_BITS);
        for trial in 0..200 {
            // lcg gives [−0.5, 0.5).
            let a = ((lcg(&mut seed) + 0.5) * top as f64) as u64;
            let b = ((lcg(&mut seed) + 0.5) * top as f64) as u64;
            let keys = if trial == 0 {
                0..top
            } else {
                a.min(b)..a.max(b) + 1
            };
            let boxes = morton_boxes(keys.clone());
            // Their cells add up to the range's length, and each box is a whole range of keys.
            let cells: u128 = boxes.iter().map(|b| (b.side as u128).pow(3)).sum();
            assert_eq!(cells, (keys.end - keys.start) as u128, "trial {trial}");
            assert!(boxes.len() <= 2 * 7 * KEY_BITS as usize, "{}", boxes.len());
            // A key is in the range exactly when its cell is in one of the boxes.
            for _ in 0..50 {
                let g = [0, 1, 2].map(|_| ((lcg(&mut seed) + 0.5) * (GRID_MAX + 1) as f64) as u64);
                let key = spread3(g[0]) | (spread3(g[1]) << 1) | (spread3(g[2]) << 2);
                let inside = boxes
                    .iter()
                    .filter(|b| (0..3).all(|a| g[a] >= b.lo[a] && g[a] < b.lo[a] + b.side))
                    .count();
                assert_eq!(inside, keys.contains(&key) as usize, "trial {trial}");
            }
        }
    }

    #[test]
    fn partitions_are_balanced_aligned_and_cover_every_particle() {
        let mut seed = 9u64;
        for ranks in [1, 2, 3, 4, 7, 16] {
            let n = 10_000 + ((lcg(&mut seed) + 0.5) * 5000.0) as usize;
            // Uneven work, as in a shear band: a dense stretch in the middle.
            let work: Vec<u64> = (0..n)
                .map(|i| {
                    let band = if i > n / 3 && i < n / 2 { 40 } else { 0 };
                    1 + ((lcg(&mut seed) + 0.5) * 12.0) as u64 + band
                })
                .collect();
            let p = Partition::balanced(&work, ranks, 64);
            assert_eq!(p.ranks(), ranks);
            let total: u64 = work.iter().sum();
            let chunk_max: u64 = work.chunks(64).map(|c| c.iter().sum()).max().unwrap();
            let mut next = 0;
            for r in 0..ranks {
                let range = p.range(r);
                assert_eq!(range.start, next);
                assert!(range.start.is_multiple_of(64) || range.start == n);
                let w: u64 = work[range.clone()].iter().sum();
                // Within one chunk of the mean (the cut falls on chunk boundaries).
                let mean = total as f64 / ranks as f64;
                assert!(
                    (w as f64 - mean).abs() <= chunk_max as f64 + 1.0,
                    "rank {r}: {w} vs {mean}"
                );
                for i in [range.start, range.end.saturating_sub(1)] {
                    if range.contains(&i) {
                        assert_eq!(p.owner(i), r);
                    }
                }
                next = range.end;
            }
            assert_eq!(next, n);
        }
        // More ranks than chunks: the last ranks are empty, nothing is lost.
        let p = Partition::balanced(&[1; 100], 4, 64);
        assert_eq!((0..4).map(|r| p.range(r).len()).sum::<usize>(), 100);
    }

    /// Every pair of the global search that has an end on a rank finds its other end among that
    /// rank's particles or ghosts, at the image the pair needs: so a search over a rank's
    /// particles and ghosts lists every pair it must compute.
    fn ghosts_cover_every_pair(dim: Dim, h: DMat3, n: usize, ranks: usize, seed: u64) {
        let mut seed = seed;
        let mut cell = Cell::orthogonal(dim, DVec3::ONE, 1e-3);
        cell.h = h;
        let h_inv = cell.h.inverse();
        let nd = dim.n();
        let mut frac: Vec<DVec3> = (0..n)
            .map(|_| {
                // Wrapped fractional coordinates in [0, 1) (lcg gives [−0.5, 0.5)).
                let mut f = DVec3::new(lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)) + 0.5;
                if nd == 2 {
                    f.z = 0.0;
                }
                f
            })
            .collect();
        frac.sort_by_key(|f| morton_key(*f));
        let pos: Vec<DVec3> = frac.iter().map(|f| cell.h * *f).collect();
        let rad: Vec<f64> = (0..n)
            .map(|i| if i % 2 == 0 { 5e-4 } else { 7.5e-4 })
            .collect();
        let skin = 2e-4;
        let pairs = search::search(
            &cell,
            &h_inv,
            &pos,
            &rad,
            skin,
            &mut search::Scratch::default(),
        );
        assert!(pairs.len() > n, "a dense enough packing");
        let cut = 2.0 * 7.5e-4 + skin;
        let keys: Vec<u64> = frac.iter().map(|f| morton_key(*f)).collect();
        let work: Vec<u64> = vec![1; n];
        let part = Partition::balanced(&work, ranks, 64);
        let mut ghosts_total = 0;
        for r in 0..ranks {
            let range = part.range(r);
            if range.is_empty() {
                continue;
            }
            // The rank's stretch of the curve: from its first key to the next rank's first.
            let lo = keys[range.start];
            let hi = keys.get(range.end).copied().unwrap_or(1 << (3 * KEY_BITS));
            let g = Ghosts::new(lo..hi.max(lo + 1), cut, cell.widths(), dim);
            let near = |p: usize, m: IVec3| g.images_of(frac[p]).any(|x| x == m);
            for q in &pairs {
                let (i, j, k) = (q.i as usize, q.j as usize, q.image());
                if range.contains(&i) && !(range.contains(&j) && k == IVec3::ZERO) {
                    assert!(
                        near(j, k),
                        "rank {r}: pair {i}-{j} image {k}: j not a ghost"
                    );
                }
                if range.contains(&j) && !(range.contains(&i) && k == IVec3::ZERO) {
                    assert!(
                        near(i, -k),
                        "rank {r}: pair {i}-{j} image {k}: i not a ghost"
                    );
                }
            }
            ghosts_total += (0..n)
                .filter(|&p| !range.contains(&p))
                .filter(|&p| g.images_of(frac[p]).next().is_some())
                .count();
        }
        // Ghosts are a halo, not a copy of everything (but for tiny subdomains).
        if ranks > 1 && n >= 4000 {
            assert!(
                ghosts_total < n * ranks / 2,
                "{ghosts_total} ghosts for {n} particles"
            );
        }
        eprintln!("{dim:?}, {ranks} ranks: {ghosts_total} ghosts for {n} particles");
    }

    #[test]
    fn ghosts_cover_every_pair_in_3d_sheared_cells() {
        let l = 0.03;
        let sheared = DMat3::from_cols(
            DVec3::new(l, 0.0, 0.0),
            DVec3::new(0.4 * l, l, 0.0),
            DVec3::new(-0.2 * l, 0.3 * l, 1.1 * l),
        );
        for (ranks, seed) in [(2, 1), (3, 2), (4, 3), (7, 4)] {
            ghosts_cover_every_pair(Dim::Three, sheared, 6000, ranks, seed);
        }
        ghosts_cover_every_pair(
            Dim::Three,
            DMat3::from_diagonal(DVec3::splat(l)),
            6000,
            5,
            8,
        );
    }

    #[test]
    fn ghosts_cover_every_pair_in_2d() {
        let l = 0.05;
        let h = DMat3::from_cols(
            DVec3::new(l, 0.0, 0.0),
            DVec3::new(0.45 * l, l, 0.0),
            DVec3::new(0.0, 0.0, 1e-3),
        );
        for (ranks, seed) in [(2, 11), (3, 12), (6, 13)] {
            ghosts_cover_every_pair(Dim::Two, h, 1500, ranks, seed);
        }
    }
}
