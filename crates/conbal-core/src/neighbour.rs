//! Neighbour search (steps 3–4 of the flow): a Verlet list with skin built on a bin grid in
//! fractional coordinates, so it is O(N) and correct in sheared (non-orthogonal) cells.
//!
//! Bins are cells of the fractional grid; bin widths across faces are at least the cutoff, so the
//! 3^d neighbouring bins hold every partner, and wrapping a bin index gives the periodic image.
//! Cells with fewer than three bins along a periodic axis fall back to an all-pairs search over
//! every image in range (tiny cells such as one-particle lattices, including a particle touching its
//! own images). At a rebuild, a cell sheared past ½ of a cell vector gets a reduced basis of the
//! same lattice (`Cell::reduce`), particles are wrapped into the cell and renumbered along a Morton
//! (Z-order) curve of their fractional coordinates, so that neighbours in space are neighbours in
//! memory; the keys (i, j, image) of existing pairs are re-expressed in the new numbering (a pair
//! whose ends swap has its history mirrored by the law) and histories are carried over by key.

use crate::law::Law;
use crate::math::Dim;
use crate::world::CHUNK;
use crate::world::{Histories, LawSpec, Pair, World};
use glam::{DVec3, IVec3};
use rayon::prelude::*;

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
    // A cell sheared far from rectangular gets an equivalent reduced basis; images follow.
    let m = w.cell.reduce();
    if m != [[1, 0, 0], [0, 1, 0], [0, 0, 1]] {
        for p in w.nb.pairs.iter_mut() {
            let k = p.image();
            let r = |row: [i32; 3]| (row[0] * k.x + row[1] * k.y + row[2] * k.z) as i8;
            p.k = [r(m[0]), r(m[1]), r(m[2])];
        }
    }
    let h_inv = w.cell.h.inverse();
    s.shifts.clear();
    for x in w.particles.pos.iter_mut() {
        let (xw, m) = w.cell.wrap(&h_inv, *x);
        *x = xw;
        s.shifts.push(m);
    }
    // x_new = x_old + H m, so the image of j seen from i becomes k − m_j + m_i.
    let remapped: Vec<(u32, u32, IVec3)> =
        w.nb.pairs
            .iter()
            .map(|p| {
                let k = p.image() - s.shifts[p.j as usize] + s.shifts[p.i as usize];
                (p.i, p.j, k)
            })
            .collect();
    let inv = renumber(w, &h_inv);
    // Old keys in the new numbering, canonical (i < j, or i = j with a positive image); the flag
    // says the pair's ends swapped.
    let mut old: Vec<(Pair, usize, bool)> = remapped
        .iter()
        .enumerate()
        .map(|(idx, &(i, j, k))| {
            let (a, b) = (inv[i as usize], inv[j as usize]);
            let swap = a > b || (a == b && !canonical_self_image(k));
            let (a, b, k) = if swap { (b, a, -k) } else { (a, b, k) };
            let key = Pair {
                i: a,
                j: b,
                k: [k.x as i8, k.y as i8, k.z as i8],
            };
            (key, idx, swap)
        })
        .collect();
    // Keys are unique: the order does not depend on the sort or the threads.
    old.par_sort_unstable_by_key(|o| o.0);
    let pairs = search(w, s, &h_inv);
    match (&w.law, &mut w.hist) {
        (LawSpec::Spring(l), Histories::Spring(h)) => *h = carry_over(l, &old, h, &pairs),
        (LawSpec::Md(l), Histories::Md(h)) => *h = carry_over(l, &old, h, &pairs),
        // A mismatch (a corrupted state): start fresh histories of the law's type.
        (law, h) => *h = law.fresh_histories(pairs.len()),
    }
    w.nb.pairs = pairs;
    w.nb.disp.clear();
    w.nb.disp.resize(n, DVec3::ZERO);
    w.nb.h_ref = w.cell.h;
    w.nb.pending = false;
    w.nb.rebuilds += 1;
}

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

/// Renumbers the particles of `w` along a Morton curve of their (wrapped) fractional coordinates
/// on a 2^21 grid per axis; ties keep the old order, so the result depends only on the state.
/// Returns the new index of each old index.
fn renumber(w: &mut World, h_inv: &glam::DMat3) -> Vec<u32> {
    let n = w.particles.len();
    let q = |f: f64| ((f.clamp(0.0, 1.0) * 2_097_151.0) as u64).min(2_097_151);
    let key: Vec<u64> = w
        .particles
        .pos
        .iter()
        .map(|x| {
            let f = *h_inv * *x;
            spread3(q(f.x)) | (spread3(q(f.y)) << 1) | (spread3(q(f.z)) << 2)
        })
        .collect();
    let mut perm: Vec<u32> = (0..n as u32).collect();
    perm.sort_by_key(|&i| (key[i as usize], i));
    let mut inv = vec![0u32; n];
    for (new, &old) in perm.iter().enumerate() {
        inv[old as usize] = new as u32;
    }
    fn apply<T: Copy>(v: &mut Vec<T>, perm: &[u32]) {
        *v = perm.iter().map(|&o| v[o as usize]).collect();
    }
    let p = &mut w.particles;
    apply(&mut p.pos, &perm);
    apply(&mut p.vel, &perm);
    apply(&mut p.spin, &perm);
    apply(&mut p.radius, &perm);
    apply(&mut p.id, &perm);
    apply(&mut w.mass, &perm);
    apply(&mut w.inertia, &perm);
    inv
}

/// New histories for `new` pairs: the old history where the key matches (mirrored if the pair's
/// ends swapped), a fresh one elsewhere.
fn carry_over<L: Law>(
    law: &L,
    old: &[(Pair, usize, bool)],
    hist: &[L::History],
    new: &[Pair],
) -> Vec<L::History> {
    let mut out = Vec::with_capacity(new.len());
    let mut o = 0;
    for p in new {
        while o < old.len() && old[o].0 < *p {
            o += 1;
        }
        if o < old.len() && old[o].0 == *p {
            let mut h = hist[old[o].1].clone();
            if old[o].2 {
                law.mirror(&mut h);
            }
            out.push(h);
        } else {
            out.push(L::History::default());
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
    // Within the cutoff of their sum of radii plus the skin; `shift` = H k, the image of j.
    let close = |i: usize, j: usize, shift: DVec3| -> bool {
        let l = pos[j] + shift - pos[i];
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
                            if close(i, j, w.cell.shift(k)) {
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
    let (order, bin_start) = (&s.order, &s.bin_start);
    // Particles in parallel blocks; the list is the same set whatever the blocks, and sorted.
    let found: Vec<Vec<Pair>> = coords
        .par_chunks(CHUNK)
        .enumerate()
        .map(|(ci, block)| {
            let mut pairs = Vec::new();
            for (k0, &b) in block.iter().enumerate() {
                let i = ci * CHUNK + k0;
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
                            let shift = w.cell.shift(k);
                            let (lo, hi) = (bin_start[bin] as usize, bin_start[bin + 1] as usize);
                            for &j in &order[lo..hi] {
                                let j = j as usize;
                                if j > i && close(i, j, shift) {
                                    push(&mut pairs, i, j, k);
                                }
                            }
                        }
                    }
                }
            }
            pairs
        })
        .collect();
    let mut pairs: Vec<Pair> = found.concat();
    pairs.par_sort_unstable();
    pairs
}
