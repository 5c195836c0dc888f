//! The per-particle views of the pair list that the force sums read (step 6 of the flow): for each
//! particle, the pairs where it is i (contiguous, the list being sorted by i) and the pairs where
//! it is j, in pair order. Summing over them in this fixed order, not by scattering from several
//! threads, is what makes the sums independent of the number of threads (the one-thread force
//! loop scatters in pair order, which is the same order).

use crate::state::World;

/// Compressed rows of the pair list by particle (rebuilt with the list).
#[derive(Default)]
pub(super) struct Csr {
    /// Per particle x: the first listed pair with i = x, n + 1 entries.
    pub(super) i_start: Vec<u32>,
    /// Per particle x: where its pairs with j = x, i ≠ x start in `j_pairs`, n + 1 entries.
    pub(super) j_start: Vec<u32>,
    /// Indices of the pairs with j = x, i ≠ x, by particle x and then in pair order.
    pub(super) j_pairs: Vec<u32>,
    /// Some pair joins a particle to its own image (a cell narrower than a contact).
    pub(super) self_pairs: bool,
}

impl Csr {
    /// Rebuilds the views from the (sorted) pair list of `w`.
    pub(super) fn build(&mut self, w: &World) {
        let n = w.particles.len();
        let pairs = &w.nb.pairs;
        debug_assert!(
            pairs.windows(2).all(|p| p[0] <= p[1]),
            "pairs must be sorted"
        );
        let mut count = vec![0u32; n + 1];
        let mut first = vec![0u32; n + 1];
        self.self_pairs = false;
        for p in pairs {
            first[p.i as usize + 1] += 1;
            if p.i != p.j {
                count[p.j as usize + 1] += 1;
            } else {
                self.self_pairs = true;
            }
        }
        for x in 0..n {
            count[x + 1] += count[x];
            first[x + 1] += first[x];
        }
        let mut fill = count.clone();
        self.j_pairs.resize(count[n] as usize, 0);
        for (idx, p) in pairs.iter().enumerate() {
            if p.i != p.j {
                let j = p.j as usize;
                self.j_pairs[fill[j] as usize] = idx as u32;
                fill[j] += 1;
            }
        }
        self.j_start = count;
        self.i_start = first;
    }
}
