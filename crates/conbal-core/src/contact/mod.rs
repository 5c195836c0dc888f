//! Contacts (steps 3–4 of the flow): the keys of listed pairs, the Verlet list that holds them,
//! a pure neighbour [`search`] and the [`carry`]-over of contact histories across rebuilds.

pub mod carry;
pub mod search;

use glam::{DMat3, DVec3, IVec3};
use serde::{Deserialize, Serialize};

/// A listed pair: particles i ≤ j and the periodic image k of j (branch l = x_j + H k − x_i).
/// Canonical: i < j, or i = j with k lexicographically positive. Pairs are kept sorted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Pair {
    /// First particle.
    pub i: u32,
    /// Second particle.
    pub j: u32,
    /// Image of j.
    pub k: [i8; 3],
}

impl Pair {
    /// Image index as an integer vector.
    #[inline]
    pub fn image(&self) -> IVec3 {
        IVec3::new(self.k[0] as i32, self.k[1] as i32, self.k[2] as i32)
    }
}

/// Verlet neighbour list with skin, and what decides when it is rebuilt.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Neighbours {
    /// Listed pairs, sorted.
    pub pairs: Vec<Pair>,
    /// Fluctuating displacement of each particle since the last rebuild (m).
    pub disp: Vec<DVec3>,
    /// Cell matrix at the last rebuild.
    pub h_ref: DMat3,
    /// A rebuild is due at the start of the next step.
    pub pending: bool,
    /// Number of rebuilds so far.
    pub rebuilds: u64,
}

impl Neighbours {
    /// Takes `pairs` as the list of a rebuild made in cell `h` for `n` particles: displacements
    /// since the rebuild zero, no rebuild pending, one more counted.
    pub(crate) fn install(&mut self, pairs: Vec<Pair>, n: usize, h: DMat3) {
        self.pairs = pairs;
        self.disp.clear();
        self.disp.resize(n, DVec3::ZERO);
        self.h_ref = h;
        self.pending = false;
        self.rebuilds += 1;
    }
}

/// Whether image `k` of a particle's own copy is the canonical one of the pair (k, −k): the
/// lexicographically positive one.
pub(crate) fn canonical_self_image(k: IVec3) -> bool {
    k.x > 0 || (k.x == 0 && (k.y > 0 || (k.y == 0 && k.z > 0)))
}
