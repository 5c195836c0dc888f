//! The seam between the step pipeline (and the programme) and the decomposition: [`Ranks`], what
//! a world knows of the ranks it is stepped on. One process holding the whole world is one rank
//! with no neighbours (as LAMMPS makes a serial run a communicator of one); a rank of several
//! holds its [`Part`]. The pipeline and the programme call the same methods either way — a sum
//! over the owned pieces, the ghosts' update, an agreement, a rebuild — and never ask which.

mod part;

pub use part::Part;
pub(crate) use part::{any_on, chain_on, decode, encode, min_max_on};

use crate::particles::Particles;
use serde::{de::DeserializeOwned, Deserialize, Serialize};
use std::ops::Range;

/// Sums and extremes over every particle of a world (of the whole world, for a part of one).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Whole {
    /// Particles.
    pub count: u64,
    /// Σ 4/3 π r³ in label order (m³).
    pub volume: f64,
    /// Σ π r² in label order (m²): the area on the plane x3 = 0 of a 2D monolayer.
    pub area: f64,
    /// Smallest radius (m).
    pub r_min: f64,
    /// Largest radius (m).
    pub r_max: f64,
}

/// The ranks a world is stepped on: one (the whole world, in one process) or several (this
/// rank's [`Part`]). Not saved: a checkpoint holds whole worlds.
#[derive(Clone, Debug, Default)]
pub struct Ranks(Option<Part>);

impl Ranks {
    /// The ranks of a part held by one of several ranks.
    pub(crate) fn of(part: Part) -> Ranks {
        Ranks(Some(part))
    }

    /// The part held by this rank, when the world is spread over several (for the outputs that
    /// stream through rank 0 and the decomposition itself).
    pub fn part(&self) -> Option<&Part> {
        self.0.as_ref()
    }

    /// Takes the part out (a rebuild or a re-cut that makes a new one).
    pub(crate) fn take(&mut self) -> Option<Part> {
        self.0.take()
    }

    /// This rank, from 0.
    pub fn rank(&self) -> usize {
        self.0.as_ref().map_or(0, Part::rank)
    }

    /// Number of ranks.
    pub fn count(&self) -> usize {
        self.0.as_ref().map_or(1, Part::ranks)
    }

    /// Whether this is rank 0 (the rank that writes the files).
    pub fn is_root(&self) -> bool {
        self.rank() == 0
    }

    /// Local indices of the owned particles of a world holding `n` (the others are ghosts).
    pub fn own(&self, n: usize) -> Range<usize> {
        self.0.as_ref().map_or(0..n, |p| p.own.clone())
    }

    /// Particles of the whole world, for a world holding `n` here.
    pub fn total(&self, n: usize) -> u64 {
        self.0.as_ref().map_or(n as u64, |p| p.total)
    }

    /// The value [`crate::reduce::fold`] gives over the values of every piece of `len`
    /// particles ([`crate::CHUNK`] or [`crate::LEAF`]) of the whole world, from `own`, those of
    /// the owned pieces in order. Collective.
    pub(crate) fn fold<T>(&self, own: &[T], len: usize, f: impl Fn(T, T) -> T + Copy) -> Option<T>
    where
        T: Copy + Serialize + DeserializeOwned,
    {
        match &self.0 {
            Some(p) => p.fold(own, len, f),
            None => crate::reduce::fold(own, f),
        }
    }

    /// `f` on an accumulator starting at `init`, over every rank's owned items in the whole
    /// world's order: applied once on one rank, rank after rank on several. Collective.
    pub fn chain<T: Serialize + DeserializeOwned>(&self, init: T, f: impl FnOnce(T) -> T) -> T {
        match &self.0 {
            Some(p) => p.chain(init, f),
            None => f(init),
        }
    }

    /// The sums over every rank of each of `xs`. Collective.
    pub fn sum_u64s(&self, xs: &[u64]) -> Vec<u64> {
        match &self.0 {
            Some(p) => p.sum_u64s(xs),
            None => xs.to_vec(),
        }
    }

    /// Whether `mine` holds on any rank. Collective.
    pub fn any(&self, mine: bool) -> bool {
        self.0.as_ref().map_or(mine, |p| p.any(mine))
    }

    /// The largest of every rank's `mine`. Collective.
    pub fn max_u8(&self, mine: u8) -> u8 {
        self.0.as_ref().map_or(mine, |p| p.max_u8(mine))
    }

    /// The smallest of every rank's `x`. Collective.
    pub(crate) fn min(&self, x: f64) -> f64 {
        self.0.as_ref().map_or(x, |p| p.min(x))
    }

    /// Gives the ghosts their owners' positions, velocities and spins (none on one rank).
    /// Collective among neighbours.
    pub(crate) fn update_ghosts(&self, p: &mut Particles) {
        if let Some(part) = &self.0 {
            part.update_ghosts(p);
        }
    }

    /// Sums and extremes over every particle of the whole world, `p` being this rank's (on
    /// several ranks, as the part was last made). The sums run in label order, so that they do
    /// not change when particles are renumbered.
    pub fn whole(&self, p: &Particles) -> Whole {
        match &self.0 {
            Some(part) => part.whole,
            None => whole_of(p),
        }
    }

    /// Smallest radius of the whole world (m), `radius` this rank's.
    pub fn r_min(&self, radius: &[f64]) -> f64 {
        match &self.0 {
            Some(p) => p.whole.r_min,
            None => radius.iter().cloned().fold(f64::INFINITY, f64::min),
        }
    }

    /// Largest radius of the whole world (m), `radius` this rank's.
    pub fn r_max(&self, radius: &[f64]) -> f64 {
        match &self.0 {
            Some(p) => p.whole.r_max,
            None => radius.iter().cloned().fold(0.0, f64::max),
        }
    }

    /// Wall time spent in exchanges with other ranks so far (s; 0 on one rank).
    pub fn exchange_seconds(&self) -> f64 {
        self.0.as_ref().map_or(0.0, Part::exchange_seconds)
    }

    /// `f` on each of `items`, the results in their order: in parallel on one rank, one after
    /// the other on several (each item is a copy of the part that steps collectively, so every
    /// rank must take the copies in the same order).
    pub fn each<T: Sync, R: Send, E: Send>(
        &self,
        items: &[T],
        f: impl Fn(&T) -> Result<R, E> + Sync + Send,
    ) -> Result<Vec<R>, E> {
        use rayon::prelude::*;
        match &self.0 {
            Some(_) => items.iter().map(f).collect(),
            None => items.par_iter().map(f).collect(),
        }
    }
}

/// [`Ranks::whole`] of a world held whole.
fn whole_of(p: &Particles) -> Whole {
    let r = &p.radius;
    whole_in_order(label_order(p).into_iter().map(|i| r[i]))
}

/// Every index of `p` once, in label order (labels are 0..n each once in a valid state; the
/// indices of any other labels come after).
pub(crate) fn label_order(p: &Particles) -> Vec<usize> {
    let n = p.id.len();
    let mut order = vec![usize::MAX; n];
    for (i, &id) in p.id.iter().enumerate() {
        if let Some(o) = order.get_mut(id as usize) {
            *o = i;
        }
    }
    let stray: Vec<usize> = (0..n)
        .filter(|&i| order.get(p.id[i] as usize) != Some(&i))
        .collect();
    order.retain(|&i| i != usize::MAX);
    order.extend(stray);
    order
}

/// [`Whole`] of the particles of radii `radii` (m), given in label order.
pub(crate) fn whole_in_order(radii: impl Iterator<Item = f64>) -> Whole {
    let pi = std::f64::consts::PI;
    let mut w = Whole {
        count: 0,
        volume: 0.0,
        area: 0.0,
        r_min: f64::INFINITY,
        r_max: 0.0,
    };
    for r in radii {
        w.count += 1;
        w.volume += 4.0 / 3.0 * pi * r * r * r;
        w.area += pi * r * r;
        w.r_min = w.r_min.min(r);
        w.r_max = w.r_max.max(r);
    }
    w
}
