//! Neighbour search (steps 3–4 of the flow): a Verlet list with skin built on a bin grid in
//! fractional coordinates, so it is O(N) and correct in sheared (non-orthogonal) cells.
//!
//! Bins are cells of the fractional grid; bin widths across faces are at least the cutoff, so the
//! 3^d neighbouring bins hold every partner, and wrapping a bin index gives the periodic image.
//! Cells with fewer than three bins along a periodic axis fall back to an all-pairs search over
//! every image in range (tiny cells such as one-particle lattices, including a particle touching its
//! own images). At a rebuild, particles are wrapped into the cell, the images of existing pairs are
//! re-expressed, and histories are carried over to the new list by key (i, j, image).

use crate::math::Dim;
use crate::world::{Histories, Pair, World};
use glam::{DVec3, IVec3};

/// Reusable buffers of the search.
#[derive(Default)]
pub struct Scratch {
    shifts: Vec<IVec3>,
    bin_of: Vec<u32>,
    bin_start: Vec<u32>,
    order: Vec<u32>,
}

/// Rebuilds the neighbour list of `w`, keeping the history of every pair that stays listed.
pub fn rebuild(w: &mut World, s: &mut Scratch) {
    let n = w.particles.len();
    let h_inv = w.cell.h.inverse();
    s.shifts.clear();
    for x in w.particles.pos.iter_mut() {
        let (xw, m) = w.cell.wrap(&h_inv, *x);
        *x = xw;
        s.shifts.push(m);
    }
    // x_new = x_old + H m, so the image of j seen from i becomes k − m_j + m_i.
    let mut old: Vec<(Pair, usize)> =
        w.nb.pairs
            .iter()
            .enumerate()
            .map(|(idx, p)| {
                let k = p.image() - s.shifts[p.j as usize] + s.shifts[p.i as usize];
                (
                    Pair {
                        i: p.i,
                        j: p.j,
                        k: [k.x as i8, k.y as i8, k.z as i8],
                    },
                    idx,
                )
            })
            .collect();
    old.sort_unstable();
    let pairs = search(w, s, &h_inv);
    match &mut w.hist {
        Histories::Spring(h) => *h = carry_over(&old, h, &pairs),
    }
    w.nb.pairs = pairs;
    w.nb.disp.clear();
    w.nb.disp.resize(n, DVec3::ZERO);
    w.nb.h_ref = w.cell.h;
    w.nb.pending = false;
    w.nb.rebuilds += 1;
}

/// New histories for `new` pairs: the old history where the key matches, a fresh one elsewhere.
fn carry_over<H: Clone + Default>(old: &[(Pair, usize)], hist: &[H], new: &[Pair]) -> Vec<H> {
    let mut out = Vec::with_capacity(new.len());
    let mut o = 0;
    for p in new {
        while o < old.len() && old[o].0 < *p {
            o += 1;
        }
        if o < old.len() && old[o].0 == *p {
            out.push(hist[old[o].1].clone());
        } else {
            out.push(H::default());
        }
    }
    out
}

fn canonical_self_image(k: IVec3) -> bool {
    k.x > 0 || (k.x == 0 && (k.y > 0 || (k.y == 0 && k.z > 0)))
}

fn search(w: &World, s: &mut Scratch, h_inv: &glam::DMat3) -> Vec<Pair> {
    let skin = w.dynamics.skin;
    let cut = 2.0 * w.r_max() + skin;
    let widths = w.cell.widths();
    let dim = w.dim();
    let nd = dim.n();
    let mut nbin = [1usize; 3];
    let mut small = false;
    for a in 0..nd {
        let b = (widths[a] / cut).floor();
        if b < 3.0 {
            small = true;
        }
        nbin[a] = b.clamp(1.0, 2048.0) as usize;
    }
    let pos = &w.particles.pos;
    let rad = &w.particles.radius;
    let n = pos.len();
    let mut pairs = Vec::new();
    let close = |i: usize, j: usize, k: IVec3| -> bool {
        let l = pos[j] + w.cell.shift(k) - pos[i];
        let c = rad[i] + rad[j] + skin;
        l.length_squared() < c * c
    };
    let push = |pairs: &mut Vec<Pair>, i: usize, j: usize, k: IVec3| {
        pairs.push(Pair {
            i: i as u32,
            j: j as u32,
            k: [k.x as i8, k.y as i8, k.z as i8],
        })
    };
    if small {
        let mut range = IVec3::ZERO;
        for a in 0..nd {
            range[a] = (cut / widths[a]).ceil() as i32 + 1;
        }
        for i in 0..n {
            for j in i..n {
                for kx in -range.x..=range.x {
                    for ky in -range.y..=range.y {
                        for kz in -range.z..=range.z {
                            let k = IVec3::new(kx, ky, kz);
                            if i == j && !canonical_self_image(k) {
                                continue;
                            }
                            if close(i, j, k) {
                                push(&mut pairs, i, j, k);
                            }
                        }
                    }
                }
            }
        }
        pairs.sort_unstable();
        return pairs;
    }
    // Bin particles by fractional coordinate (counting sort).
    let total = nbin[0] * nbin[1] * nbin[2];
    s.bin_of.clear();
    let mut coords = Vec::with_capacity(n);
    for x in pos {
        let f = *h_inv * *x;
        let mut b = [0usize; 3];
        for a in 0..nd {
            b[a] = ((f[a] * nbin[a] as f64).floor().max(0.0) as usize).min(nbin[a] - 1);
        }
        coords.push(b);
        s.bin_of
            .push((b[0] + nbin[0] * (b[1] + nbin[1] * b[2])) as u32);
    }
    s.bin_start.clear();
    s.bin_start.resize(total + 1, 0);
    for &b in &s.bin_of {
        s.bin_start[b as usize + 1] += 1;
    }
    for b in 0..total {
        s.bin_start[b + 1] += s.bin_start[b];
    }
    let mut fill = s.bin_start.clone();
    s.order.clear();
    s.order.resize(n, 0);
    for (i, &b) in s.bin_of.iter().enumerate() {
        s.order[fill[b as usize] as usize] = i as u32;
        fill[b as usize] += 1;
    }
    let zr: i32 = if dim == Dim::Three { 1 } else { 0 };
    for (i, &b) in coords.iter().enumerate() {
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
                    let bin = c[0] + nbin[0] * (c[1] + nbin[1] * c[2]);
                    for &j in &s.order[s.bin_start[bin] as usize..s.bin_start[bin + 1] as usize] {
                        let j = j as usize;
                        if j > i && close(i, j, k) {
                            push(&mut pairs, i, j, k);
                        }
                    }
                }
            }
        }
    }
    pairs.sort_unstable();
    pairs
}
