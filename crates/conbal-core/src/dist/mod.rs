//! A world spread over several ranks (docs/parallel.md): each rank holds a *part* of the world —
//! the particles it owns, a contiguous stretch of the global Morton order cut at whole chunks,
//! and ghost copies of the other ranks' particles its pairs reach — and steps it with the same
//! pipeline as a whole world. [`Part`] is what a part knows about the whole; [`split`] makes the
//! parts of a world every rank holds, [`gather`] makes the whole world again (for outputs and
//! checkpoints, in the one-process format). The rebuild of the neighbour list of a part, which
//! renumbers, migrates particles and their contact histories and finds the new ghosts, is in
//! [`rebuild`].
//!
//! Every sum is taken by chunk and folded along the tree of [`crate::reduce`], per-particle force
//! sums see their pairs in the same order, and a pair with ends on two ranks is computed on both
//! from the same inputs: a part steps to the same bits as the whole world.

pub mod assemble;
pub mod load;
pub mod rebuild;
pub mod stream;

use crate::comm::Comm;
use crate::contact::Pair;
use crate::domain::Partition;
use crate::law::with_law;
use crate::ranks::{decode, encode};
use crate::state::{Particles, World};
use crate::CHUNK;
use glam::DVec3;
use serde::{de::DeserializeOwned, Deserialize, Serialize};
use std::ops::Range;
use std::sync::Arc;

pub use crate::ranks::{Part, Ranks};

/// One particle's whole state, as it travels between ranks.
#[derive(Clone, Serialize, Deserialize)]
pub(crate) struct Body {
    /// Global index.
    pub g: u64,
    pub pos: DVec3,
    pub vel: DVec3,
    pub spin: DVec3,
    pub disp: DVec3,
    pub radius: f64,
    pub mass: f64,
    pub inertia: f64,
    pub id: u32,
}

impl Body {
    fn of(w: &World, i: usize, g: u64) -> Body {
        let p = &w.particles;
        Body {
            g,
            pos: p.pos[i],
            vel: p.vel[i],
            spin: p.spin[i],
            disp: w.nb.disp[i],
            radius: p.radius[i],
            mass: w.mass[i],
            inertia: w.inertia[i],
            id: p.id[i],
        }
    }
}

/// Replaces the particles of `w` by `bodies` (in their order).
fn set_bodies(w: &mut World, bodies: &[Body]) {
    let p = &mut w.particles;
    p.pos = bodies.iter().map(|b| b.pos).collect();
    p.vel = bodies.iter().map(|b| b.vel).collect();
    p.spin = bodies.iter().map(|b| b.spin).collect();
    p.radius = bodies.iter().map(|b| b.radius).collect();
    p.id = bodies.iter().map(|b| b.id).collect();
    w.mass = bodies.iter().map(|b| b.mass).collect();
    w.inertia = bodies.iter().map(|b| b.inertia).collect();
    w.nb.disp = bodies.iter().map(|b| b.disp).collect();
}

/// The world `w` without particles or pairs (the rest copied, the part left out).
fn shell(w: &World) -> World {
    World {
        cell: w.cell.clone(),
        particles: Particles::default(),
        mass: Vec::new(),
        inertia: Vec::new(),
        params: w.params.clone(),
        law: crate::law::ContactLaw::new(w.law.spec()),
        nb: crate::contact::Neighbours {
            pairs: Vec::new(),
            disp: Vec::new(),
            h_ref: w.nb.h_ref,
            pending: w.nb.pending,
            rebuilds: w.nb.rebuilds,
        },
        control: w.control.clone(),
        servo: w.servo,
        step: w.step,
        time: w.time,
        dt: w.dt,
        dt_prev: w.dt_prev,
        strain: w.strain,
        energy: w.energy,
        measures: w.measures,
        ranks: Default::default(),
    }
}

/// Work of each particle for the partition: one plus its listed pairs.
fn work(w: &World) -> Vec<u64> {
    let mut work = vec![1u64; w.particles.len()];
    for p in &w.nb.pairs {
        work[p.i as usize] += 1;
        work[p.j as usize] += 1;
    }
    work
}

/// A rank's part without the communicator: the part's world and what it knows of the whole, as
/// [`scatter`] sends it.
#[derive(Serialize, Deserialize)]
struct Piece {
    world: World,
    own: Range<usize>,
    global: Vec<u64>,
    total: u64,
    whole: crate::state::Whole,
    send: Vec<(usize, Vec<u32>)>,
    recv: Vec<(usize, Vec<u32>)>,
}

impl Piece {
    /// The part's world, on the ranks of `comm`.
    fn attach(self, comm: Arc<dyn Comm>) -> World {
        let mut w = self.world;
        w.ranks = Ranks::of(Part {
            comm,
            own: self.own,
            global: self.global,
            total: self.total,
            whole: self.whole,
            waited: Default::default(),
            send: self.send,
            recv: self.recv,
        });
        w
    }
}

/// The cut of a whole world over the ranks: each rank's stretch of the current order, balanced
/// by work, the ghosts its listed pairs reach and those pairs (a list due to be rebuilt is carried
/// over by the next step, as in one process).
struct Cut<'a> {
    w: &'a World,
    cut: Partition,
    /// Per rank, the global indices of its ghosts, ascending.
    ghosts: Vec<Vec<u64>>,
    /// Per rank, the pairs with an end it owns, ascending.
    keep: Vec<Vec<usize>>,
    /// The whole world's sums and extremes (once: a sum over every particle).
    whole: crate::state::Whole,
}

impl<'a> Cut<'a> {
    fn new(w: &'a World, size: usize) -> Cut<'a> {
        let n = w.particles.len();
        let chunk_work: Vec<u64> = work(w).chunks(CHUNK).map(|c| c.iter().sum()).collect();
        let cut = Partition::from_chunk_work(&chunk_work, size, CHUNK, n);
        let mut ghosts = vec![Vec::new(); size];
        let mut keep = vec![Vec::new(); size];
        for (q, p) in w.nb.pairs.iter().enumerate() {
            let (a, b) = (cut.owner(p.i as usize), cut.owner(p.j as usize));
            keep[a].push(q);
            if a != b {
                keep[b].push(q);
                ghosts[a].push(p.j as u64);
                ghosts[b].push(p.i as u64);
            }
        }
        for g in &mut ghosts {
            g.sort_unstable();
            g.dedup();
        }
        Cut {
            w,
            cut,
            ghosts,
            keep,
            whole: w.whole(),
        }
    }

    /// Rank r's part: its owned particles and ghosts in global order, its pairs and their
    /// histories, and the ghost routing (each neighbour's list in ascending global order, on
    /// both sides).
    fn piece(&self, r: usize) -> Piece {
        let w = self.w;
        let own = self.cut.range(r);
        let (lo, hi) = (own.start as u64, own.end as u64);
        let gh = &self.ghosts[r];
        let below = gh.partition_point(|&g| g < lo);
        let global: Vec<u64> = gh[..below]
            .iter()
            .copied()
            .chain(lo..hi)
            .chain(gh[below..].iter().copied())
            .collect();
        let mut recv: Vec<(usize, Vec<u32>)> = Vec::new();
        for (l, &g) in global.iter().enumerate() {
            if (lo..hi).contains(&g) {
                continue;
            }
            // Owners are ascending stretches of the order: each owner's ghosts come together.
            let o = self.cut.owner(g as usize);
            match recv.last_mut() {
                Some((q, list)) if *q == o => list.push(l as u32),
                _ => recv.push((o, vec![l as u32])),
            }
        }
        let send = (0..self.ghosts.len())
            .filter(|&q| q != r)
            .filter_map(|q| {
                let gq = &self.ghosts[q];
                let (a, b) = (
                    gq.partition_point(|&g| g < lo),
                    gq.partition_point(|&g| g < hi),
                );
                (a < b).then(|| {
                    let list = gq[a..b]
                        .iter()
                        .map(|&g| (below as u64 + g - lo) as u32)
                        .collect();
                    (q, list)
                })
            })
            .collect();
        let mut world = shell(w);
        let bodies: Vec<Body> = global.iter().map(|&g| Body::of(w, g as usize, g)).collect();
        set_bodies(&mut world, &bodies);
        let at = |g: u32| {
            global
                .binary_search(&(g as u64))
                .expect("a listed partner is local") as u32
        };
        let keep = &self.keep[r];
        world.nb.pairs = keep
            .iter()
            .map(|&q| {
                let p = w.nb.pairs[q];
                Pair {
                    i: at(p.i),
                    j: at(p.j),
                    k: p.k,
                }
            })
            .collect();
        world.law = w.law.pick(keep);
        Piece {
            world,
            own: below..below + own.len(),
            global,
            total: w.particles.len() as u64,
            whole: self.whole,
            send,
            recv,
        }
    }
}

/// The part of the whole world `w` (the same on every rank) that this rank of `comm` owns, as
/// [`scatter`] would send it. Not collective: for a whole world every rank holds anyway.
pub fn split(w: &World, comm: Arc<dyn Comm>) -> World {
    Cut::new(w, comm.size()).piece(comm.rank()).attach(comm)
}

/// Spreads the whole world rank 0 holds over the ranks of `comm`, with `extra` (what else the
/// ranks need of rank 0): rank 0 passes `Some((world, extra))`, the others `None`; each rank
/// gets its part (as [`split`] makes it) and rank 0's `extra`. Rank 0 makes and sends one part
/// after the other, so that no other rank ever holds the whole world. Collective.
pub fn scatter<X: Serialize + DeserializeOwned + Clone>(
    whole: Option<(&World, &X)>,
    comm: Arc<dyn Comm>,
) -> (World, X) {
    let (rank, size) = (comm.rank(), comm.size());
    let cut = whole.map(|(w, x)| (Cut::new(w, size), x));
    let mut mine = cut.as_ref().map(|(c, x)| (c.piece(rank), (*x).clone()));
    for r in (0..size).filter(|&r| r != 0) {
        let out: Vec<(usize, Vec<u8>)> = match &cut {
            Some((c, x)) => vec![(r, encode(&(c.piece(r), x)))],
            None => Vec::new(),
        };
        let from: Vec<usize> = if rank == r { vec![0] } else { Vec::new() };
        if let Some(b) = comm.exchange(out, &from).pop() {
            mine = Some(decode(&b));
        }
    }
    let (piece, x): (Piece, X) = mine.expect("rank 0 holds the whole world and sends every part");
    (piece.attach(comm), x)
}

/// One pair as it travels to the rank that gathers: global indices, image, history.
#[derive(Serialize, Deserialize)]
struct PairRecord {
    i: u64,
    j: u64,
    k: [i8; 3],
    hist: Vec<u8>,
}

/// What a rank sends to the one that gathers: its owned particles and the pairs whose first
/// particle it owns.
#[derive(Serialize, Deserialize)]
struct Share {
    bodies: Vec<Body>,
    pairs: Vec<PairRecord>,
}

fn share_of<H: Serialize>(w: &World, part: &Part, hist: &[H]) -> Share {
    let bodies = part
        .own
        .clone()
        .map(|i| Body::of(w, i, part.global[i]))
        .collect();
    let pairs =
        w.nb.pairs
            .iter()
            .zip(hist)
            .filter(|(p, _)| part.own.contains(&(p.i as usize)))
            .map(|(p, h)| PairRecord {
                i: part.global[p.i as usize],
                j: part.global[p.j as usize],
                k: p.k,
                hist: encode(h),
            })
            .collect();
    Share { bodies, pairs }
}

fn assemble<H: DeserializeOwned>(shares: Vec<Share>, whole: &mut World, hist: &mut Vec<H>) {
    let mut bodies = Vec::new();
    let mut pairs = Vec::new();
    hist.clear();
    for s in shares {
        bodies.extend(s.bodies);
        for p in s.pairs {
            pairs.push(Pair {
                i: p.i as u32,
                j: p.j as u32,
                k: p.k,
            });
            hist.push(decode(&p.hist));
        }
    }
    bodies.sort_by_key(|b| b.g);
    set_bodies(whole, &bodies);
    whole.nb.pairs = pairs;
}

/// The whole world of a part, on rank `root` (`None` on the others), in the one-process format:
/// particles in the global order, the pairs sorted, their histories. Collective. A world that is
/// not a part is returned as it is, on every rank.
pub fn gather_to(w: &World, root: Option<usize>) -> Option<World> {
    let Some(part) = w.ranks.part() else {
        return Some(w.clone());
    };
    let share = with_law!(&w.law, |_l, hist| encode(&share_of(w, part, hist)));
    let got = match root {
        Some(r) => {
            let mut out = vec![Vec::new(); part.ranks()];
            out[r] = share;
            part.comm.all_to_all(out)
        }
        None => part.comm.all_gather(&share),
    };
    if root.is_some_and(|r| r != part.rank()) {
        return None;
    }
    let shares: Vec<Share> = got.iter().map(|b| decode(b)).collect();
    let mut whole = shell(w);
    let mut law = whole.law.clone();
    with_law!(&mut law, |_l, hist| assemble(shares, &mut whole, hist));
    whole.law = law;
    Some(whole)
}
