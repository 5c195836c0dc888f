//! Neighbour search: a Verlet list with skin built on a bin grid in fractional coordinates, so it
//! is O(N) and correct in sheared (non-orthogonal) cells. A pure function of the cell, the
//! positions and the radii: it returns the pairs it found and changes nothing.
//!
//! Bins are cells of the fractional grid; bin widths across faces are at least the cutoff, so the
//! 3^d neighbouring bins hold every partner, and wrapping a bin index gives the periodic image.
//! Cells with fewer than three bins along a periodic axis fall back to an all-pairs search over
//! every image in range (tiny cells such as one-particle lattices, including a particle touching
//! its own images).

use super::{canonical_self_image, Pair};
use crate::cell::Cell;
use crate::math::Dim;
use crate::LEAF;
use glam::{DMat3, DVec3, IVec3};
use rayon::prelude::*;

/// Reusable buffers of the search.
#[derive(Default)]
pub struct Scratch {
    bin_of: Vec<u32>,
    bin_start: Vec<u32>,
    order: Vec<u32>,
    /// Whether the occupied bins are kept sparse; `None` (always, outside the tests): when the
    /// cell has more than [`SPARSE_BINS_PER_PARTICLE`] bins per particle searched.
    sparse: Option<bool>,
}

/// Bins of the cell per particle searched above which the occupied bins are kept sparse: a part
/// of a world spread over many ranks fills a small share of the cell's bins, whose dense table
/// would cost memory and time in proportion to the whole cell on every rank.
const SPARSE_BINS_PER_PARTICLE: usize = 16;

/// Every pair closer than the sum of its radii plus `skin` (m), sorted and canonical, for
/// particles at `pos` (wrapped into the cell, `h_inv` = H⁻¹) with radii `rad`.
pub fn search(
    cell: &Cell,
    h_inv: &DMat3,
    pos: &[DVec3],
    rad: &[f64],
    skin: f64,
    s: &mut Scratch,
) -> Vec<Pair> {
    let r_max = rad.iter().cloned().fold(0.0, f64::max);
    search_within(cell, h_inv, pos, rad, skin, r_max, s)
}

/// [`search`] with the bins made for radii up to `r_max` (m; at least the largest of `rad`): a
/// rank searching its part of a world bins it as the whole world would be binned. The occupied
/// bins are kept sparse when the cell has many bins per particle: the same pairs either way.
pub fn search_within(
    cell: &Cell,
    h_inv: &DMat3,
    pos: &[DVec3],
    rad: &[f64],
    skin: f64,
    r_max: f64,
    s: &mut Scratch,
) -> Vec<Pair> {
    let cut = 2.0 * r_max + skin;
    let widths = cell.widths();
    let nd = cell.dim.n();
    let mut nbin = [1usize; 3];
    let mut small = false;
    for a in 0..nd {
        let b = (widths[a] / cut).floor();
        // Fewer than three bins, or a width that is not a number: every image in range.
        if b.is_nan() || b < 3.0 {
            small = true;
        }
        nbin[a] = b.clamp(1.0, 2048.0) as usize;
    }
    let near = Near {
        cell,
        pos,
        rad,
        skin,
    };
    if small {
        return near.every_image(cut);
    }
    let bins = Bins::fill(cell, h_inv, pos, nbin, s);
    near.in_bins(&bins, s)
}

/// The particles searched, and when two of them are a pair.
struct Near<'a> {
    cell: &'a Cell,
    pos: &'a [DVec3],
    rad: &'a [f64],
    skin: f64,
}

impl Near<'_> {
    /// Whether j's image at `shift` = H k is within the sum of the radii plus the skin of i.
    fn close(&self, i: usize, j: usize, shift: DVec3) -> bool {
        let l = self.pos[j] + shift - self.pos[i];
        let c = self.rad[i] + self.rad[j] + self.skin;
        l.length_squared() < c * c
    }

    /// Every pair over every image within the cutoff `cut` (m): the search of a cell of fewer
    /// than three bins along an axis.
    fn every_image(&self, cut: f64) -> Vec<Pair> {
        let widths = self.cell.widths();
        let mut range = IVec3::ZERO;
        for a in 0..self.cell.dim.n() {
            range[a] = (cut / widths[a]).ceil() as i32 + 1;
        }
        let n = self.pos.len();
        let mut pairs = Vec::new();
        for i in 0..n {
            for j in i..n {
                for kx in -range.x..=range.x {
                    for ky in -range.y..=range.y {
                        for kz in -range.z..=range.z {
                            let k = IVec3::new(kx, ky, kz);
                            if i == j && !canonical_self_image(k) {
                                continue;
                            }
                            if self.close(i, j, self.cell.shift(k)) {
                                pairs.push(pair(i, j, k));
                            }
                        }
                    }
                }
            }
        }
        pairs.sort_unstable();
        pairs
    }

    /// Every pair from the particles' bins and their neighbours: particles in parallel blocks;
    /// the list is the same set whatever the blocks, and sorted.
    fn in_bins(&self, bins: &Bins, s: &Scratch) -> Vec<Pair> {
        let zr: i32 = if self.cell.dim == Dim::Three { 1 } else { 0 };
        let (order, bin_start) = (&s.order, &s.bin_start);
        let nbin = bins.nbin;
        let found: Vec<Vec<Pair>> = bins
            .coords
            .par_chunks(LEAF)
            .enumerate()
            .map(|(ci, block)| {
                let mut pairs = Vec::new();
                for (k0, &b) in block.iter().enumerate() {
                    let i = ci * LEAF + k0;
                    for dz in -zr..=zr {
                        for dy in -1i32..=1 {
                            for dx in -1i32..=1 {
                                let off = [dx, dy, dz];
                                let mut k = IVec3::ZERO;
                                let mut c = [0usize; 3];
                                for a in 0..3 {
                                    let nb = nbin[a] as i32;
                                    let v = b[a] as i32 + off[a];
                                    k[a] = v.div_euclid(nb);
                                    c[a] = v.rem_euclid(nb) as usize;
                                }
                                let Some(q) = bins.slot(c) else { continue };
                                let shift = self.cell.shift(k);
                                let (lo, hi) = (bin_start[q] as usize, bin_start[q + 1] as usize);
                                for &j in &order[lo..hi] {
                                    let j = j as usize;
                                    if j > i && self.close(i, j, shift) {
                                        pairs.push(pair(i, j, k));
                                    }
                                }
                            }
                        }
                    }
                }
                pairs
            })
            .collect();
        // Each block's list is freed as soon as it is copied: never two whole lists at once.
        let mut pairs: Vec<Pair> = Vec::with_capacity(found.iter().map(Vec::len).sum());
        for block in found {
            pairs.extend(block);
        }
        pairs.par_sort_unstable();
        pairs
    }
}

/// The pair of i and j's image k.
fn pair(i: usize, j: usize, k: IVec3) -> Pair {
    Pair {
        i: i as u32,
        j: j as u32,
        k: [k.x as i8, k.y as i8, k.z as i8],
    }
}

/// The particles binned by fractional coordinate: each one's bin, and the bins' particles in
/// the scratch's `order` from each bin's start in `bin_start`.
struct Bins {
    nbin: [usize; 3],
    coords: Vec<[usize; 3]>,
    /// Sparse: the occupied bins, sorted, each with its start, found by binary search (empty
    /// when dense: the start of every bin of the cell).
    occupied: Vec<u64>,
    sparse: bool,
}

impl Bins {
    /// Bins `pos` (`h_inv` = H⁻¹) on `nbin` bins per axis. Dense: the start of every bin of the
    /// cell (counting sort); sparse: the occupied bins only. Either way a bin's particles are in
    /// ascending order.
    fn fill(cell: &Cell, h_inv: &DMat3, pos: &[DVec3], nbin: [usize; 3], s: &mut Scratch) -> Bins {
        let nd = cell.dim.n();
        let n = pos.len();
        let total = nbin[0] * nbin[1] * nbin[2];
        let mut coords = Vec::with_capacity(n);
        for x in pos {
            let f = *h_inv * *x;
            let mut b = [0usize; 3];
            for a in 0..nd {
                b[a] = ((f[a] * nbin[a] as f64).floor().max(0.0) as usize).min(nbin[a] - 1);
            }
            coords.push(b);
        }
        let sparse = s
            .sparse
            .unwrap_or(total > SPARSE_BINS_PER_PARTICLE * n.max(1));
        let mut bins = Bins {
            nbin,
            coords,
            occupied: Vec::new(),
            sparse,
        };
        s.bin_start.clear();
        s.order.clear();
        if sparse {
            let mut keyed: Vec<(u64, u32)> = bins
                .coords
                .iter()
                .enumerate()
                .map(|(i, &b)| (bins.index(b) as u64, i as u32))
                .collect();
            keyed.par_sort_unstable();
            for (q, &(b, i)) in keyed.iter().enumerate() {
                if bins.occupied.last() != Some(&b) {
                    bins.occupied.push(b);
                    s.bin_start.push(q as u32);
                }
                s.order.push(i);
            }
            s.bin_start.push(n as u32);
        } else {
            s.bin_of.clear();
            s.bin_of
                .extend(bins.coords.iter().map(|&b| bins.index(b) as u32));
            s.bin_start.resize(total + 1, 0);
            for &b in &s.bin_of {
                s.bin_start[b as usize + 1] += 1;
            }
            for b in 0..total {
                s.bin_start[b + 1] += s.bin_start[b];
            }
            let mut fill = s.bin_start.clone();
            s.order.resize(n, 0);
            for (i, &b) in s.bin_of.iter().enumerate() {
                s.order[fill[b as usize] as usize] = i as u32;
                fill[b as usize] += 1;
            }
        }
        bins
    }

    /// The bin's index in the cell.
    fn index(&self, c: [usize; 3]) -> usize {
        c[0] + self.nbin[0] * (c[1] + self.nbin[1] * c[2])
    }

    /// Where the bin's start is in `bin_start`: its index when dense, its place among the
    /// occupied bins when sparse (`None`: empty).
    fn slot(&self, c: [usize; 3]) -> Option<usize> {
        let bin = self.index(c);
        if self.sparse {
            self.occupied.binary_search(&(bin as u64)).ok()
        } else {
            Some(bin)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::lcg;
    use glam::DMat3;

    /// A cluster of particles in a corner of a large sheared cell, as a rank's part fills a
    /// small share of the whole cell: the sparse bins find the same pairs as the dense ones, and
    /// as every pair tried.
    #[test]
    fn sparse_bins_find_the_pairs_of_dense_bins() {
        for dim in [Dim::Three, Dim::Two] {
            let mut seed = 9u64;
            let l = 0.05;
            let h = DMat3::from_cols(
                DVec3::new(l, 0.0, 0.0),
                DVec3::new(0.3 * l, 1.1 * l, 0.0),
                DVec3::new(0.1 * l, -0.2 * l, 0.9 * l),
            );
            let h = if dim == Dim::Two {
                DMat3::from_cols(h.x_axis, h.y_axis, DVec3::new(0.0, 0.0, 1e-3))
            } else {
                h
            };
            let cell = Cell {
                dim,
                h,
                l: DMat3::ZERO,
                thickness: 1e-3,
            };
            let h_inv = cell.h.inverse();
            let nd = dim.n();
            let mut pos = Vec::new();
            let mut rad = Vec::new();
            for _ in 0..1000 {
                // Fractional coordinates near the corner, across the periodic faces.
                let mut f = DVec3::ZERO;
                for a in 0..nd {
                    f[a] = ((lcg(&mut seed) + 0.5) * 0.16 + 0.92) % 1.0;
                }
                pos.push(cell.h * f);
                rad.push(2e-4 + 1e-4 * (lcg(&mut seed) + 0.5));
            }
            let r_max = rad.iter().cloned().fold(0.0, f64::max);
            let skin = 5e-5;
            let pairs_with = |sparse| {
                let mut s = Scratch {
                    sparse: Some(sparse),
                    ..Scratch::default()
                };
                search_within(&cell, &h_inv, &pos, &rad, skin, r_max, &mut s)
            };
            let (dense, sparse) = (pairs_with(false), pairs_with(true));
            assert!(dense.len() > 300, "{dim:?}: {} pairs", dense.len());
            assert!(dense == sparse, "{dim:?}");
            // Every pair tried over the images in range.
            let mut all = Vec::new();
            for i in 0..pos.len() {
                for j in i + 1..pos.len() {
                    let (zr, c) = (if nd == 3 { 1 } else { 0 }, rad[i] + rad[j] + skin);
                    for kz in -zr..=zr {
                        for ky in -1..=1 {
                            for kx in -1..=1 {
                                let k = IVec3::new(kx, ky, kz);
                                if (pos[j] + cell.shift(k) - pos[i]).length_squared() < c * c {
                                    all.push(Pair {
                                        i: i as u32,
                                        j: j as u32,
                                        k: [kx as i8, ky as i8, kz as i8],
                                    });
                                }
                            }
                        }
                    }
                }
            }
            all.sort_unstable();
            assert!(
                all == sparse,
                "{dim:?}: {} against {}",
                all.len(),
                sparse.len()
            );
        }
    }
}
