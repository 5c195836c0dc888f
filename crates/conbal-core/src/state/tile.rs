//! Tiling a periodic state: K1 × K2 × K3 copies of the cell side by side make a larger periodic
//! state that is the same mechanical state (every copy in the same equilibrium, every contact with
//! the same force and history). It is how a large packing is made in seconds from a compacted
//! small one; its correlation length is the small cell's, until the copies drift apart at round-off
//! and the loading makes them differ.

use super::{Cell, Particles, World};
use crate::contact::{canonical_self_image, Pair};
use crate::law::{with_law, Law};
use crate::math::Dim;
use glam::{DVec3, IVec3};

/// Largest number of particles a tiled state may hold (labels are 32-bit).
pub const MAX_TILED: usize = 1 << 31;

/// Why a state cannot be tiled.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TileError {
    /// A count below 1, or more than one copy across a 2D monolayer.
    #[error("tile {k:?}: copies per cell vector must be ≥ 1 (and 1 along x3 of a 2D monolayer)")]
    Count {
        /// The copies asked for.
        k: [usize; 3],
    },
    /// Too many particles.
    #[error("tile {k:?}: {n} particles × {copies} copies is more than {MAX_TILED}")]
    TooMany {
        /// The copies asked for.
        k: [usize; 3],
        /// Particles of the state.
        n: usize,
        /// Copies.
        copies: usize,
    },
}

fn check(dim: Dim, n: usize, k: [usize; 3]) -> Result<usize, TileError> {
    if k.contains(&0) || (dim == Dim::Two && k[2] != 1) {
        return Err(TileError::Count { k });
    }
    let copies = k[0] * k[1] * k[2];
    match n.checked_mul(copies) {
        Some(t) if t <= MAX_TILED => Ok(copies),
        _ => Err(TileError::TooMany { k, n, copies }),
    }
}

/// Copy (a, b, c) of copy index a + K1 (b + K2 c).
fn copy_vector(c: usize, k: [usize; 3]) -> IVec3 {
    IVec3::new(
        (c % k[0]) as i32,
        (c / k[0] % k[1]) as i32,
        (c / (k[0] * k[1])) as i32,
    )
}

/// The copy index a + K1 (b + K2 c) of copy (a, b, c), and its shift H (a, b, c) (m).
fn copies(cell: &Cell, k: [usize; 3]) -> impl Iterator<Item = (usize, IVec3, DVec3)> + '_ {
    (0..k.iter().product()).map(move |c| {
        let v = copy_vector(c, k);
        (c, v, cell.shift(v))
    })
}

/// The cell K1 × K2 × K3 times larger: each cell vector (column of H) times its count; the
/// velocity gradient and the 2D thickness are kept.
fn tiled_cell(cell: &Cell, k: [usize; 3]) -> Cell {
    let mut t = cell.clone();
    t.h.x_axis *= k[0] as f64;
    t.h.y_axis *= k[1] as f64;
    t.h.z_axis *= k[2] as f64;
    t
}

/// A packing (cell and particles at rest or moving) tiled K1 × K2 × K3 times: copy (a, b, c) of
/// particle p is particle p + N (a + K1 (b + K2 c)) with label N (a + K1 (b + K2 c)) + label p.
pub fn tile_packing(
    cell: &Cell,
    p: &Particles,
    k: [usize; 3],
) -> Result<(Cell, Particles), TileError> {
    let n = p.len();
    let m = check(cell.dim, n, k)?;
    let (mut pos, mut id) = (Vec::with_capacity(n * m), Vec::with_capacity(n * m));
    for (c, _, s) in copies(cell, k) {
        pos.extend(p.pos.iter().map(|x| *x + s));
        id.extend(p.id.iter().map(|l| (c * n) as u32 + l));
    }
    let t = Particles {
        pos,
        vel: p.vel.repeat(m),
        spin: p.spin.repeat(m),
        radius: p.radius.repeat(m),
        id,
    };
    Ok((tiled_cell(cell, k), t))
}

/// The particles of global indices `range` of [`tile_packing`]'s tiling (the same order and
/// labels), without making the others: a rank's stretch of a tiled packing.
pub fn tile_range(
    cell: &Cell,
    p: &Particles,
    k: [usize; 3],
    range: std::ops::Range<usize>,
) -> Result<(Cell, Particles), TileError> {
    let n = p.len();
    check(cell.dim, n, k)?;
    let mut t = Particles::default();
    for (c, _, s) in copies(cell, k) {
        let lo = range.start.max(c * n);
        let hi = range.end.min((c + 1) * n);
        for q in lo..hi {
            let i = q - c * n;
            t.pos.push(p.pos[i] + s);
            t.vel.push(p.vel[i]);
            t.spin.push(p.spin[i]);
            t.radius.push(p.radius[i]);
            t.id.push((c * n) as u32 + p.id[i]);
        }
    }
    Ok((tiled_cell(cell, k), t))
}

/// The pairs of a state tiled K times with an end `keep` accepts (index in the tiled state),
/// and their histories: pair (i, j, k) of copy c joins copy c of i to copy c + k (modulo K) of
/// j, whose image in the large cell is ⌊(c + k) / K⌋; sorted and canonical, a history mirrored
/// where the pair's ends swap.
fn tile_pairs<L: Law>(
    law: &L,
    pairs: &[Pair],
    hist: &[L::History],
    n: usize,
    cell: &Cell,
    k: [usize; 3],
    keep: &impl Fn(u32) -> bool,
) -> (Vec<Pair>, Vec<L::History>) {
    let kk = IVec3::new(k[0] as i32, k[1] as i32, k[2] as i32);
    // The key of base pair `q` in copy `c`, and whether its ends swap.
    let key = |c: usize, v: IVec3, q: &Pair| {
        let w = v + q.image();
        let cj = IVec3::new(
            w.x.rem_euclid(kk.x),
            w.y.rem_euclid(kk.y),
            w.z.rem_euclid(kk.z),
        );
        let img = IVec3::new(
            w.x.div_euclid(kk.x),
            w.y.div_euclid(kk.y),
            w.z.div_euclid(kk.z),
        );
        let copy_j = (cj.x + kk.x * (cj.y + kk.y * cj.z)) as usize;
        let (a, b) = ((c * n) as u32 + q.i, (copy_j * n) as u32 + q.j);
        let swap = a > b || (a == b && !canonical_self_image(img));
        let (a, b, img) = if swap { (b, a, -img) } else { (a, b, img) };
        let pair = Pair {
            i: a,
            j: b,
            k: [img.x as i8, img.y as i8, img.z as i8],
        };
        (pair, swap)
    };
    let kept = || {
        copies(cell, k).flat_map(move |(c, v, _)| {
            pairs.iter().enumerate().filter_map(move |(idx, q)| {
                let (pair, swap) = key(c, v, q);
                (keep(pair.i) || keep(pair.j)).then_some((pair, idx, swap))
            })
        })
    };
    // Counted first, so that the list is allocated once at its size.
    let mut keyed: Vec<(Pair, usize, bool)> = Vec::with_capacity(kept().count());
    keyed.extend(kept());
    keyed.sort_unstable_by_key(|e| e.0);
    let mut out = Vec::with_capacity(keyed.len());
    let mut h = Vec::with_capacity(keyed.len());
    for (key, idx, swap) in keyed {
        let mut x = hist[idx].clone();
        if swap {
            law.mirror(&mut x);
        }
        out.push(key);
        h.push(x);
    }
    (out, h)
}

impl World {
    /// This state tiled K1 × K2 × K3 times (`k`, 1 along x3 in 2D): particles, velocities, spins,
    /// contacts and their histories copied, extensive energies times the number of copies, stress
    /// and strain unchanged. The neighbour list is rebuilt at the next step.
    pub fn tiled(&self, k: [usize; 3]) -> Result<World, TileError> {
        let (_, particles) = tile_packing(&self.cell, &self.particles, k)?;
        let m: usize = k.iter().product();
        let mut w = self.tiled_without_particles(k, |_| true)?;
        w.particles = particles;
        w.mass = self.mass.repeat(m);
        w.inertia = self.inertia.repeat(m);
        w.nb.disp = self.nb.disp.repeat(m);
        Ok(w)
    }

    /// [`World::tiled`] without its particles (no masses, inertias or displacements either):
    /// the cell, the clock, the scaled energies and measures, and the tiled state's pairs with
    /// an end `keep` accepts (by index in the tiled state, ends as those indices) with their
    /// histories. What a rank needs besides its own particles to make its part of a tiling.
    pub(crate) fn tiled_without_particles(
        &self,
        k: [usize; 3],
        keep: impl Fn(u32) -> bool,
    ) -> Result<World, TileError> {
        let n = self.particles.len();
        let m = check(self.cell.dim, n, k)?;
        let old = &self.cell;
        let mut law = self.law.clone();
        let pairs = with_law!(&mut law, |l, hist| {
            let (p, h) = tile_pairs(l, &self.nb.pairs, hist, n, old, k, &keep);
            *hist = h;
            p
        });
        let mut nb = self.nb.clone();
        nb.pairs = pairs;
        nb.disp = Vec::new();
        nb.h_ref = tiled_cell(
            &Cell {
                h: self.nb.h_ref,
                ..old.clone()
            },
            k,
        )
        .h;
        nb.pending = true;
        let mf = m as f64;
        let mut energy = self.energy;
        energy.boundary_work *= mf;
        energy.friction *= mf;
        energy.local_damping *= mf;
        energy.viscous *= mf;
        energy.rolling *= mf;
        energy.kinetic *= mf;
        let mut measures = self.measures;
        measures.contacts *= m;
        measures.sliding *= m;
        Ok(World {
            cell: tiled_cell(old, k),
            particles: Particles::default(),
            mass: Vec::new(),
            inertia: Vec::new(),
            params: self.params.clone(),
            law,
            nb,
            control: self.control.clone(),
            servo: self.servo,
            step: self.step,
            time: self.time,
            dt: self.dt,
            dt_prev: self.dt_prev,
            strain: self.strain,
            energy,
            measures,
            ranks: Default::default(),
        })
    }
}
