//! Measurements of a state: the last step's stress and counts ([`Measures`]), and views of its
//! contacts for statistics, energies and pictures ([`ContactView`]).

use crate::contact::Pair;
use crate::law::{with_law, Law, PairConst};
pub use crate::state::Measures;
use crate::state::World;
use glam::DVec3;

/// One contact as seen by measurements and statistics.
#[derive(Clone, Copy, Debug)]
pub struct ContactView {
    /// The pair.
    pub pair: Pair,
    /// Branch vector x_j + H k − x_i (m).
    pub branch: DVec3,
    /// Unit normal from i to j.
    pub normal: DVec3,
    /// Overlap (m).
    pub overlap: f64,
    /// Elastic normal force (N).
    pub fn_el: f64,
    /// Tangential force on j (N).
    pub ft: DVec3,
    /// Normal stiffness (N/m).
    pub kn: f64,
    /// Tangential stiffness (N/m).
    pub kt: f64,
    /// At the Coulomb limit.
    pub sliding: bool,
    /// Stored elastic energy (J).
    pub elastic_energy: f64,
}

/// Counts and sums over the contacts that the outputs report, of the whole world (for a part of
/// a world spread over ranks, every rank gets the whole world's).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactTotals {
    /// Particles.
    pub particles: u64,
    /// Pairs in contact.
    pub contacts: u64,
    /// Particles with at least d + 1 contacts (not rattlers).
    pub coordinated: u64,
    /// The contacts of those particles, summed.
    pub coordinated_contacts: u64,
    /// Elastic energy stored in the contacts (J), summed in pair order.
    pub elastic_energy: f64,
}

impl ContactTotals {
    /// Coordination number 2 Nc / Np.
    pub fn cn(&self) -> f64 {
        if self.particles > 0 {
            2.0 * self.contacts as f64 / self.particles as f64
        } else {
            0.0
        }
    }

    /// Mechanical coordination number: the mean over the particles with at least d + 1
    /// contacts.
    pub fn cn_mech(&self) -> f64 {
        if self.coordinated > 0 {
            self.coordinated_contacts as f64 / self.coordinated as f64
        } else {
            0.0
        }
    }
}

impl World {
    /// The contact counts and sums of the outputs ([`ContactTotals`]); for a part, collective.
    pub fn contact_totals(&self) -> ContactTotals {
        let need = self.dim().n() as u32 + 1;
        let n = self.particles.len();
        let own = self.ranks.own(n);
        let mut per = vec![0u32; n];
        let mut contacts = 0u64;
        self.for_each_contact(|c| {
            per[c.pair.i as usize] += 1;
            per[c.pair.j as usize] += 1;
            if own.contains(&(c.pair.i as usize)) {
                contacts += 1;
            }
        });
        let (mut coordinated, mut coordinated_contacts) = (0u64, 0u64);
        for &z in per[own.clone()].iter().filter(|&&z| z >= need) {
            coordinated += 1;
            coordinated_contacts += z as u64;
        }
        let ranks = &self.ranks;
        let sums = ranks.sum_u64s(&[contacts, coordinated, coordinated_contacts]);
        // The energy summed in pair order across the ranks, as one process sums it.
        let elastic_energy = ranks.chain(0.0, |mut e: f64| {
            self.for_each_contact(|c| {
                if own.contains(&(c.pair.i as usize)) {
                    e += c.elastic_energy;
                }
            });
            e
        });
        ContactTotals {
            particles: ranks.total(n),
            contacts: sums[0],
            coordinated: sums[1],
            coordinated_contacts: sums[2],
            elastic_energy,
        }
    }

    /// Number of listed pairs in contact and, per particle, its contact count.
    pub fn contact_counts(&self) -> (usize, Vec<u32>) {
        let mut per = vec![0u32; self.particles.len()];
        let mut n = 0;
        self.for_each_contact(|c| {
            n += 1;
            per[c.pair.i as usize] += 1;
            per[c.pair.j as usize] += 1;
        });
        (n, per)
    }

    /// Calls `f` for every pair in contact, in pair order, with its geometry and forces.
    pub fn for_each_contact(&self, f: impl FnMut(ContactView)) {
        with_law!(&self.law, |law, hist| self.contacts_of(law, hist, f))
    }

    /// Branch vector (m), distance (m), overlap (m) and constants of a pair, if it touches.
    pub(crate) fn touching(&self, pair: &Pair) -> Option<(DVec3, f64, f64, PairConst)> {
        let p = &self.particles;
        let (i, j) = (pair.i as usize, pair.j as usize);
        let l = p.pos[j] + self.cell.shift(pair.image()) - p.pos[i];
        let d = l.length();
        let overlap = p.radius[i] + p.radius[j] - d;
        if overlap <= 0.0 {
            return None;
        }
        let c = PairConst::new(p.radius[i], p.radius[j], self.mass[i], self.mass[j]);
        Some((l, d, overlap, c))
    }

    /// The contact of listed pair `idx`, if it touches.
    pub fn contact(&self, idx: usize) -> Option<ContactView> {
        with_law!(&self.law, |law, hist| self.view(law, hist, idx))
    }

    fn view<L: Law>(&self, law: &L, hist: &[L::History], idx: usize) -> Option<ContactView> {
        let pair = self.nb.pairs.get(idx)?;
        let (l, d, overlap, c) = self.touching(pair)?;
        let h = &hist[idx];
        let s = law.stiffness(&c, overlap, h);
        let fn_el = law.normal_force(&c, overlap, h);
        let normal = l / d;
        let ft = law.tangential_force(&c, h, normal);
        Some(ContactView {
            pair: *pair,
            branch: l,
            normal,
            overlap,
            fn_el,
            ft,
            kn: s.kn,
            kt: s.kt,
            sliding: ft.length() >= law.friction() * fn_el * (1.0 - 1e-9) && fn_el > 0.0,
            elastic_energy: law.elastic_energy(&c, overlap, h),
        })
    }

    fn contacts_of<L: Law>(&self, law: &L, hist: &[L::History], mut f: impl FnMut(ContactView)) {
        for idx in 0..self.nb.pairs.len() {
            if let Some(v) = self.view(law, hist, idx) {
                f(v);
            }
        }
    }

    /// Elastic energy stored in all contacts (J).
    pub fn elastic_energy(&self) -> f64 {
        let mut e = 0.0;
        self.for_each_contact(|c| e += c.elastic_energy);
        e
    }
}
