//! conbal-stats: micromechanical statistics of a state (docs/physics.md, "Micromechanical
//! statistics"): contact-angle distribution, normalized mobilized angle, coordination numbers,
//! contact normal-force distribution and mean force by direction, fabric tensor, sliding fraction.
//!
//! Conventions: a contact's normal n points from particle i to particle j and its tangential
//! force ft is the force on j; both change sign together when i and j swap, so every statistic
//! below is independent of the labelling.
#![warn(missing_docs)]

pub mod critical;
pub mod dynamic;
pub mod figure;
pub mod history;
pub mod picture;
pub mod plot;
pub mod table;
pub mod vtk;

/// An error of the statistics, figures, pictures or VTK files.
#[derive(Debug, thiserror::Error)]
pub enum StatsError {
    /// A drawing backend failed.
    #[error("{0}")]
    Draw(String),
    /// A file could not be written.
    #[error("{}: {reason}", path.display())]
    Output {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        reason: String,
    },
    /// A table (CSV) is not what a figure needs: malformed, or a column missing.
    #[error("{0}")]
    Table(String),
}

use conbal_core::glam::DVec3;
use conbal_core::math::Dim;
use conbal_core::state::World;
use serde::Serialize;

/// A histogram over `edges` (K + 1 bin edges) with counts, a density and, where it applies, the
/// mean normal force of the contacts in each bin over the mean of all contacts.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Histogram {
    /// Bin edges (K + 1), in the unit of the quantity (degrees for angles).
    pub edges: Vec<f64>,
    /// Contacts per bin.
    pub counts: Vec<u64>,
    /// Density: for angles, the share of contacts in the bin over the share an isotropic fabric
    /// would put there (1 everywhere when isotropic; solid-angle weighted in 3D); otherwise the
    /// probability density (integrates to 1 over the edges).
    pub density: Vec<f64>,
    /// Mean normal force in the bin over ⟨fn⟩ (angle histograms only; 0 for an empty bin).
    pub mean_force: Vec<f64>,
}

/// Statistics of one state.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Stats {
    /// 2 or 3.
    pub dimension: usize,
    /// Particles.
    pub particles: usize,
    /// Contacts (pairs with positive overlap).
    pub contacts: usize,
    /// Coordination number 2 Nc / Np.
    pub cn: f64,
    /// Mechanical coordination number: mean over particles with at least d + 1 contacts.
    pub cn_mech: f64,
    /// Particles with fewer than d + 1 contacts.
    pub rattlers: usize,
    /// Particles with z contacts, z = 0, 1, ...
    pub coordination: Vec<u64>,
    /// Share of contacts at the Coulomb limit.
    pub sliding_fraction: f64,
    /// Mean normal force ⟨fn⟩ (N).
    pub mean_normal_force: f64,
    /// Fabric tensor F_ij = ⟨n_i n_j⟩ (rows).
    pub fabric: [[f64; 3]; 3],
    /// Deviatoric fabric F − (tr F / d) I, in-plane in 2D (rows).
    pub fabric_deviator: [[f64; 3]; 3],
    /// Contact angle: 2D angle of n from x1 folded into [0°, 180°); 3D angle of the contact line
    /// from x1, in [0°, 90°], with solid-angle weighting.
    pub contact_angle: Histogram,
    /// Normalized mobilized angle atan(|ft|/fn) / atan(μ): in [0, 1] in 3D, signed by ft · t in
    /// 2D (t = n turned +90° about x3), in [−1, 1].
    pub mobilized: Histogram,
    /// Normal force over its mean, fn / ⟨fn⟩, on [0, `force_max`].
    pub normal_force: Histogram,
}

/// Options of [`stats`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Options {
    /// Bins of the contact-angle histogram.
    pub angle_bins: usize,
    /// Bins of the mobilized-angle histogram.
    pub mobilized_bins: usize,
    /// Bins of the force histogram.
    pub force_bins: usize,
    /// Upper edge of the force histogram, in units of ⟨fn⟩ (larger forces go to the last bin).
    pub force_max: f64,
}

impl Default for Options {
    fn default() -> Options {
        Options {
            angle_bins: 18,
            mobilized_bins: 20,
            force_bins: 30,
            force_max: 3.0,
        }
    }
}

fn edges(lo: f64, hi: f64, k: usize) -> Vec<f64> {
    (0..=k)
        .map(|i| lo + (hi - lo) * i as f64 / k as f64)
        .collect()
}

fn bin(x: f64, lo: f64, hi: f64, k: usize) -> usize {
    (((x - lo) / (hi - lo) * k as f64).floor().max(0.0) as usize).min(k - 1)
}

/// Angle bin of a contact normal and its angle (degrees), per the convention of [`Stats`].
fn angle_of(n: DVec3, dim: Dim) -> f64 {
    match dim {
        Dim::Two => n.y.atan2(n.x).to_degrees().rem_euclid(180.0),
        Dim::Three => n.x.abs().min(1.0).acos().to_degrees(),
    }
}

/// The sums of the statistics over the contacts, taken in pair order (for a part of a world
/// spread over ranks, continued rank after rank: the sums one process takes).
#[derive(serde::Serialize, serde::Deserialize)]
struct Tally {
    nc: u64,
    fsum: f64,
    fab: [[f64; 3]; 3],
    acount: Vec<u64>,
    aforce: Vec<f64>,
    mcount: Vec<u64>,
    sliding: u64,
}

/// The indices of the particles this rank owns (every particle of a whole world).
fn owned(w: &World) -> std::ops::Range<usize> {
    w.ranks.own(w.particles.len())
}

/// Adds `add` to `into`, entry by entry, `into` lengthened as needed.
fn add_counts(into: &mut Vec<u64>, add: &[u64]) {
    if into.len() < add.len() {
        into.resize(add.len(), 0);
    }
    for (a, b) in into.iter_mut().zip(add) {
        *a += b;
    }
}

/// The first pass over the contacts this rank owns (the first particle of the pair): counts,
/// the sum of normal forces, the fabric's sum, the contact-angle and mobilized-friction counts
/// over `ka` and `km` bins of the ranges `angles` (degrees) and `mobilized`, the sliding ones.
fn tally(w: &World, angles: (f64, f64), mobilized: (f64, f64), ka: usize, km: usize) -> Tally {
    let dim = w.dim();
    let mu = w.law.friction();
    let own = owned(w);
    let first = |c: &conbal_core::measures::ContactView| own.contains(&(c.pair.i as usize));
    let ((alo, ahi), (mlo, mhi)) = (angles, mobilized);
    let start = Tally {
        nc: 0,
        fsum: 0.0,
        fab: [[0.0; 3]; 3],
        acount: vec![0; ka],
        aforce: vec![0.0; ka],
        mcount: vec![0; km],
        sliding: 0,
    };
    w.ranks.chain(start, |mut t| {
        w.for_each_contact(|c| {
            if !first(&c) {
                return;
            }
            t.nc += 1;
            t.fsum += c.fn_el;
            let n = c.normal.to_array();
            for (a, row) in t.fab.iter_mut().enumerate() {
                for (b, v) in row.iter_mut().enumerate() {
                    *v += n[a] * n[b];
                }
            }
            let k = bin(angle_of(c.normal, dim), alo, ahi, ka);
            t.acount[k] += 1;
            t.aforce[k] += c.fn_el;
            t.sliding += c.sliding as u64;
            let ft = c.ft.length();
            let mut m = if mu > 0.0 && c.fn_el > 0.0 {
                ((ft / c.fn_el).atan() / mu.atan()).min(1.0)
            } else {
                0.0
            };
            if dim == Dim::Two {
                let tan = DVec3::new(-c.normal.y, c.normal.x, 0.0);
                if c.ft.dot(tan) < 0.0 {
                    m = -m;
                }
            }
            t.mcount[bin(m, mlo, mhi, km)] += 1;
        });
        t
    })
}

/// The fabric tensor ⟨n ⊗ n⟩ from its sum over `nc` contacts, and its deviator in `d`
/// dimensions.
fn fabric(sum: [[f64; 3]; 3], nc: usize, d: usize) -> ([[f64; 3]; 3], [[f64; 3]; 3]) {
    let mut fab = sum;
    if nc > 0 {
        for row in fab.iter_mut() {
            for v in row.iter_mut() {
                *v /= nc as f64;
            }
        }
    }
    let tr: f64 = (0..d).map(|a| fab[a][a]).sum();
    let mut dev = fab;
    for (a, row) in dev.iter_mut().enumerate().take(d) {
        row[a] -= tr / d as f64;
    }
    (fab, dev)
}

/// The contact-angle histogram from its counts and force sums over the range `angles`
/// (degrees): the density against an isotropic fabric's and the mean normal force of each bin
/// against the mean `mean_fn` (N) over `nc` contacts.
fn angle_histogram(
    dim: Dim,
    angles: (f64, f64),
    acount: Vec<u64>,
    aforce: Vec<f64>,
    nc: usize,
    mean_fn: f64,
) -> Histogram {
    let ka = acount.len();
    let (alo, ahi) = angles;
    let aedges = edges(alo, ahi, ka);
    let adensity: Vec<f64> = (0..ka)
        .map(|k| {
            // Share an isotropic fabric puts in the bin: equal widths in 2D; in 3D the share of
            // the hemisphere between the two cones, cos θa − cos θb.
            let iso = match dim {
                Dim::Two => 1.0 / ka as f64,
                Dim::Three => aedges[k].to_radians().cos() - aedges[k + 1].to_radians().cos(),
            };
            if nc > 0 {
                acount[k] as f64 / nc as f64 / iso
            } else {
                0.0
            }
        })
        .collect();
    let amean: Vec<f64> = (0..ka)
        .map(|k| {
            if acount[k] > 0 && mean_fn > 0.0 {
                aforce[k] / acount[k] as f64 / mean_fn
            } else {
                0.0
            }
        })
        .collect();
    Histogram {
        edges: aedges,
        counts: acount,
        density: adensity,
        mean_force: amean,
    }
}

/// The second pass: the counts of normal forces over `kf` bins of fn / ⟨fn⟩ up to
/// `o.force_max`, the counts of particles by their contacts, and the sum and count of the
/// contacts of the particles with at least d + 1 (the mechanical coordination number's).
fn forces_and_coordination(
    w: &World,
    mean_fn: f64,
    o: &Options,
    kf: usize,
) -> (Vec<u64>, Vec<u64>, u64, u64) {
    let own = owned(w);
    let first = |c: &conbal_core::measures::ContactView| own.contains(&(c.pair.i as usize));
    let d = w.dim().n();
    let mut per = vec![0u32; w.particles.len()];
    w.for_each_contact(|c| {
        per[c.pair.i as usize] += 1;
        per[c.pair.j as usize] += 1;
    });
    let need = d as u32 + 1;
    w.ranks.chain(
        (vec![0u64; kf], Vec::<u64>::new(), 0u64, 0u64),
        |(mut fcount, mut coordination, mut zsum, mut zcount)| {
            if mean_fn > 0.0 {
                w.for_each_contact(|c| {
                    if first(&c) {
                        fcount[bin(c.fn_el / mean_fn, 0.0, o.force_max, kf)] += 1;
                    }
                });
            }
            let zmax = per[own.clone()].iter().copied().max().unwrap_or(0) as usize;
            let mut mine = vec![0u64; zmax + 1];
            for &z in &per[own.clone()] {
                mine[z as usize] += 1;
                if z >= need {
                    zsum += z as u64;
                    zcount += 1;
                }
            }
            add_counts(&mut coordination, &mine);
            (fcount, coordination, zsum, zcount)
        },
    )
}

/// Computes the statistics of the current state of `w` (of the whole world: for a part of one
/// spread over ranks, collective).
pub fn stats(w: &World, o: &Options) -> Stats {
    let dim = w.dim();
    let d = dim.n();
    let (ka, km, kf) = (
        o.angle_bins.max(1),
        o.mobilized_bins.max(1),
        o.force_bins.max(1),
    );
    let np = w.whole().count as usize;
    // The contacts are visited once per measure, never collected: at 10⁶ particles a list of
    // them would be a second copy of the state.
    let (alo, ahi) = match dim {
        Dim::Two => (0.0, 180.0),
        Dim::Three => (0.0, 90.0),
    };
    let (mlo, mhi) = match dim {
        Dim::Two => (-1.0, 1.0),
        Dim::Three => (0.0, 1.0),
    };
    let t = tally(w, (alo, ahi), (mlo, mhi), ka, km);
    let nc = t.nc as usize;
    let mean_fn = if nc > 0 { t.fsum / nc as f64 } else { 0.0 };
    let (fab, dev) = fabric(t.fab, nc, d);
    // Contact angles.
    let (acount, aforce) = (t.acount, t.aforce);
    let contact_angle = angle_histogram(dim, (alo, ahi), acount, aforce, nc, mean_fn);
    let (mcount, sliding) = (t.mcount, t.sliding as usize);
    let (fcount, coordination, zsum, zcount) = forces_and_coordination(w, mean_fn, o, kf);
    let coordination = if coordination.is_empty() {
        vec![0]
    } else {
        coordination
    };
    let pdf = |counts: &[u64], lo: f64, hi: f64| -> Vec<f64> {
        let w = (hi - lo) / counts.len() as f64;
        counts
            .iter()
            .map(|&c| {
                if nc > 0 {
                    c as f64 / nc as f64 / w
                } else {
                    0.0
                }
            })
            .collect()
    };
    Stats {
        dimension: d,
        particles: np,
        contacts: nc,
        cn: if np > 0 {
            2.0 * nc as f64 / np as f64
        } else {
            0.0
        },
        cn_mech: if zcount > 0 {
            zsum as f64 / zcount as f64
        } else {
            0.0
        },
        rattlers: np - zcount as usize,
        coordination,
        sliding_fraction: if nc > 0 {
            sliding as f64 / nc as f64
        } else {
            0.0
        },
        mean_normal_force: mean_fn,
        fabric: fab,
        fabric_deviator: dev,
        contact_angle,
        mobilized: Histogram {
            edges: edges(mlo, mhi, km),
            density: pdf(&mcount, mlo, mhi),
            counts: mcount,
            mean_force: Vec::new(),
        },
        normal_force: Histogram {
            edges: edges(0.0, o.force_max, kf),
            density: pdf(&fcount, 0.0, o.force_max),
            counts: fcount,
            mean_force: Vec::new(),
        },
    }
}

/// The characteristic diameters of the grains, by mass (of the whole world; for a part of one
/// spread over ranks, collective: the diameters travel to rank 0 in pieces, `None` on the other
/// ranks).
pub fn grading(w: &World) -> Option<conbal_core::packing::GradingStats> {
    let own = owned(w);
    let root = w.ranks.is_root();
    let mut bytes: Vec<u8> = Vec::new();
    conbal_core::dist::stream::emit(
        w,
        own.len(),
        8,
        |r, buf| {
            for i in r {
                buf.extend_from_slice(&(2.0 * w.particles.radius[own.start + i]).to_le_bytes());
            }
        },
        root.then_some(&mut bytes),
    )
    .expect("writing to memory does not fail");
    root.then(|| {
        let d: Vec<f64> = bytes
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect();
        conbal_core::packing::GradingStats::of(&d)
    })
}

/// Coordination number 2Nc/Np and the mechanical one (mean over particles with at least d + 1
/// contacts), without the rest of [`stats`].
pub fn coordination(w: &World) -> (f64, f64) {
    let t = w.contact_totals();
    (t.cn(), t.cn_mech())
}

/// A histogram as CSV: `lower, upper, count, density[, mean_force]`.
pub fn histogram_csv(h: &Histogram) -> String {
    let with_force = !h.mean_force.is_empty();
    let mut s = String::from(if with_force {
        "lower,upper,count,density,mean_force\n"
    } else {
        "lower,upper,count,density\n"
    });
    for k in 0..h.counts.len() {
        s.push_str(&format!(
            "{},{},{},{}",
            h.edges[k],
            h.edges[k + 1],
            h.counts[k],
            h.density[k]
        ));
        if with_force {
            s.push_str(&format!(",{}", h.mean_force[k]));
        }
        s.push('\n');
    }
    s
}
