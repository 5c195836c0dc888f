//! Re-estimates of the time step and of the servo stiffnesses from the current contacts (at every
//! neighbour rebuild and every `retune_every` steps): Hertz stiffness grows with overlap, so the
//! critical step shrinks as a packing densifies.

use crate::contact::Pair;
use crate::law::{with_law, Law};
use crate::math::VOIGT;
use crate::state::{TimeStep, World};
use crate::CHUNK;
use glam::DVec3;
use rayon::prelude::*;

/// Pairs whose stiffnesses are computed at once (in parallel) before they are summed in order.
const RETUNE_BLOCK: usize = 1 << 16;

/// What a re-estimate needs of one touching pair: the pair, its stiffnesses k_n, k_t (N/m), its
/// branch vector (m) and its overlap (m).
type PairStiffness = Option<(Pair, f64, f64, DVec3, f64)>;

/// Reusable buffers of a re-estimate (per pair, per particle).
#[derive(Default)]
pub(super) struct Retune {
    pairs: Vec<PairStiffness>,
    k_trans: Vec<f64>,
    k_rot: Vec<f64>,
    /// Per chunk of particles: the servo stiffness of its pairs (those whose i is in it).
    parts: Vec<[f64; 6]>,
}

impl World {
    /// The [`PairStiffness`] of each of `pairs` (with their histories `hist`), in pair order
    /// (computed in parallel).
    fn stiffnesses<L: Law>(
        &self,
        law: &L,
        pairs: &[Pair],
        hist: &[L::History],
        out: &mut Vec<PairStiffness>,
    ) {
        pairs
            .par_iter()
            .zip(hist.par_iter())
            .with_min_len(CHUNK)
            .map(|(pair, h)| {
                let (l, _, overlap, c) = self.touching(pair)?;
                let s = law.stiffness(&c, overlap, h);
                Some((*pair, s.kn, s.kt, l, overlap))
            })
            .collect_into_vec(out);
    }

    /// Re-estimates the time step (per [`TimeStep`]) and the servo stiffnesses from the current
    /// contacts. Called at defined points of the step so that results stay reproducible.
    pub fn retune(&mut self) {
        self.retune_with(&mut Retune::default());
    }

    /// [`World::retune`] with reusable buffers.
    pub(super) fn retune_with(&mut self, scratch: &mut Retune) {
        let n = self.particles.len();
        let Retune {
            pairs: views,
            k_trans,
            k_rot,
            parts,
        } = scratch;
        k_trans.clear();
        k_trans.resize(n, 0.0);
        k_rot.clear();
        k_rot.resize(n, 0.0);
        let own = self.ranks.own(n);
        parts.clear();
        parts.resize(own.len().div_ceil(CHUNK), [0.0; 6]);
        let radius = &self.particles.radius;
        // Block by block, the stiffnesses in parallel, then their sums in pair order, as the sums
        // must not depend on the number of threads: the same sums as over the whole list at
        // once, with a buffer of one block instead of 64 B per listed pair. The servo stiffness
        // is summed per chunk of particles (the pairs whose i is in it) and then over the chunks
        // along the tree of `crate::reduce`, as the force stage sums the stress (docs/parallel.md).
        let all = &self.nb.pairs;
        for b0 in (0..all.len()).step_by(RETUNE_BLOCK) {
            let b1 = (b0 + RETUNE_BLOCK).min(all.len());
            with_law!(&self.law, |law, hist| self.stiffnesses(
                law,
                &all[b0..b1],
                &hist[b0..b1],
                views
            ));
            for &(pair, kn, kt, l, overlap) in views.iter().flatten() {
                let (i, j) = (pair.i as usize, pair.j as usize);
                let kmax = kn.max(kt);
                k_trans[i] += kmax;
                k_trans[j] += kmax;
                let (di, dj) = (radius[i] - 0.5 * overlap, radius[j] - 0.5 * overlap);
                k_rot[i] += kt * di * di;
                k_rot[j] += kt * dj * dj;
                // A part sums the servo stiffness of the pairs whose first particle it owns.
                let Some(part) = i
                    .checked_sub(own.start)
                    .and_then(|o| parts.get_mut(o / CHUNK))
                else {
                    continue;
                };
                for (c, &(a, b)) in VOIGT.iter().enumerate() {
                    part[c] += if a == b {
                        kn * l[a] * l[a]
                    } else {
                        0.25 * (kn + kt) * (l[a] * l[a] + l[b] * l[b])
                    };
                }
            }
        }
        let mut stiff = self.ranks.fold(parts, CHUNK, add6).unwrap_or([0.0; 6]);
        let v = self.cell.volume();
        for s in stiff.iter_mut() {
            *s /= v;
        }
        self.measures.stiffness = stiff;
        let cap = self.rayleigh_cap();
        self.dt = match self.params.dynamics.time_step {
            TimeStep::Fixed(dt) => dt,
            TimeStep::Rayleigh(_) => cap,
            TimeStep::Stiffness(safety) => {
                let mut t2 = f64::INFINITY;
                for i in own.clone() {
                    if k_trans[i] > 0.0 {
                        t2 = t2.min(self.mass[i] / k_trans[i]);
                    }
                    if self.params.dynamics.rotation && k_rot[i] > 0.0 {
                        t2 = t2.min(self.inertia[i] / k_rot[i]);
                    }
                }
                (safety * self.ranks.min(t2).sqrt()).min(cap)
            }
        };
    }
}

/// The component-wise sum of two servo stiffnesses.
fn add6(a: [f64; 6], b: [f64; 6]) -> [f64; 6] {
    std::array::from_fn(|c| a[c] + b[c])
}
