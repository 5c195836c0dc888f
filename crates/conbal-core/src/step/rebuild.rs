//! Neighbour-list rebuild (steps 3–4 of the flow, when the skin has been used up): a cell sheared
//! past ½ of a cell vector gets a reduced basis of the same lattice ([`Cell::reduce`](crate::state::Cell::reduce)), particles
//! are wrapped into the cell and renumbered along a Morton (Z-order) curve of their fractional
//! coordinates, so that neighbours in space are neighbours in memory; then the pure
//! [`search`](crate::contact::search::search) lists the pairs and the histories are carried over
//! by key ([`crate::contact::carry`]).

use crate::contact::{carry, search};
use crate::law::with_law;
use crate::state::World;
use glam::IVec3;

/// Reusable buffers of a rebuild.
#[derive(Default)]
pub(super) struct Rebuild {
    shifts: Vec<IVec3>,
    search: search::Scratch,
}

impl Rebuild {
    /// Rebuilds the neighbour list of `w`, keeping the history of every pair that stays listed.
    pub(super) fn run(&mut self, w: &mut World) {
        if w.part.is_some() {
            crate::dist::rebuild::rebuild(w, &mut self.search);
            return;
        }
        let n = w.particles.len();
        let basis = w.cell.reduce();
        let h_inv = w.cell.h.inverse();
        self.shifts.clear();
        for x in w.particles.pos.iter_mut() {
            let (xw, m) = w.cell.wrap(&h_inv, *x);
            *x = xw;
            self.shifts.push(m);
        }
        let inv = renumber(w, &h_inv);
        let old = carry::old_keys(&w.nb.pairs, basis, &self.shifts, &inv);
        let p = &w.particles;
        let pairs = search::search(
            &w.cell,
            &h_inv,
            &p.pos,
            &p.radius,
            w.dynamics.skin,
            &mut self.search,
        );
        with_law!(&mut w.law, |law, hist| *hist =
            carry::carry_over(law, &old, hist, &pairs));
        w.nb.install(pairs, n, w.cell.h);
    }
}

/// Renumbers the particles of `w` along a Morton curve of their (wrapped) fractional coordinates
/// on a 2^21 grid per axis; ties keep the old order, so the result depends only on the state.
/// Returns the new index of each old index.
fn renumber(w: &mut World, h_inv: &glam::DMat3) -> Vec<u32> {
    let n = w.particles.len();
    let key: Vec<u64> = w
        .particles
        .pos
        .iter()
        .map(|x| crate::domain::morton_key(*h_inv * *x))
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
