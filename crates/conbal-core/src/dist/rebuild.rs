//! The neighbour-list rebuild (steps 3–4 of the flow of [`crate::step`], when the skin has been
//! used up): a cell sheared past ½ of a cell vector gets a reduced basis of the same lattice
//! ([`Cell::reduce`](crate::state::Cell::reduce)), particles are wrapped into the cell and
//! renumbered along a Morton (Z-order) curve of their fractional coordinates, so that neighbours
//! in space are neighbours in memory; the pure [`search`] lists the pairs and the histories are
//! carried over by key. On one rank that is all ([`rebuild`] with no part); on several the ranks
//! find the same list, order and histories together (docs/parallel.md):
//!
//! 1. Every rank wraps its particles and ghosts (the cell and its reduced basis are the same on
//!    every rank) and turns the history of each pair whose first particle it owns into a record
//!    keyed by the labels of both ends and the pair's image after the wrap, which travels with
//!    that particle.
//! 2. The owned particles, keyed by (Morton key, old global index), are sorted across ranks: sent
//!    to the rank whose key range holds them (the ranges start at each rank's smallest key), each
//!    rank sorts what it holds, and the counts give every particle its new global index.
//! 3. The new order is cut by work (one plus the listed pairs of each particle) at whole chunks,
//!    and the particles move to their new owners.
//! 4. Each rank sends every other rank the particles within the search cutoff of its boxes
//!    ([`crate::domain::Ghosts`]); the pure search runs over the owned particles and ghosts and
//!    keeps the pairs with an owned end.
//! 5. Each new pair takes the record of its key (mirrored if its ends swapped), from the rank
//!    that holds it when its other end is a ghost there.

use super::{decode, encode, set_bodies, Body, Part};
use crate::comm::Comm;
use crate::contact::carry::{self, carried_image};
use crate::contact::{search, Pair};
use crate::domain::{morton_key, Ghosts, Partition};
use crate::law::{with_law, Law};
use crate::state::World;
use crate::CHUNK;
use glam::{DMat3, IVec3};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// A contact history travelling with its pair's first particle: the labels of the ends a → b,
/// the image of b seen from a after the rebuild's wrap and basis change, the history's bytes.
#[derive(Clone, Serialize, Deserialize)]
struct Record {
    a: u32,
    b: u32,
    k: [i8; 3],
    hist: Vec<u8>,
}

/// An owned particle on its way through the sort: its Morton key, its state, its work and the
/// records of the pairs it was the first particle of.
#[derive(Serialize, Deserialize)]
struct Traveller {
    key: u64,
    body: Body,
    work: u64,
    records: Vec<Record>,
}

/// Reusable buffers of a rebuild.
#[derive(Default)]
pub(crate) struct Scratch {
    shifts: Vec<IVec3>,
    search: search::Scratch,
}

/// Rebuilds the neighbour list of `w`, keeping the history of every pair that stays listed: on
/// one rank ([`one_rank`]) the steps of the module docs with nothing to send, on several the
/// rebuild of the part (collective).
pub(crate) fn rebuild(w: &mut World, scratch: &mut Scratch) {
    match w.ranks.take() {
        None => one_rank(w, scratch),
        Some(part) => {
            spread(w, part, &mut scratch.search);
            rebalance(w);
        }
    }
}

/// The rebuild on one rank: the wrap, the renumbering along the Morton curve (keyed by (Morton
/// key, old index), the order of step 2), the pure search over the whole cell, and the histories
/// carried by key ([`carry`]: step 5 with every record at hand, matched in the old list's order
/// instead of by bytes).
fn one_rank(w: &mut World, s: &mut Scratch) {
    let n = w.particles.len();
    let basis = w.cell.reduce();
    let h_inv = w.cell.h.inverse();
    s.shifts.clear();
    for x in w.particles.pos.iter_mut() {
        let (xw, m) = w.cell.wrap(&h_inv, *x);
        *x = xw;
        s.shifts.push(m);
    }
    let inv = renumber(w, &h_inv);
    let old = carry::old_keys(&w.nb.pairs, basis, &s.shifts, &inv);
    let p = &w.particles;
    let pairs = search::search(
        &w.cell,
        &h_inv,
        &p.pos,
        &p.radius,
        w.params.dynamics.skin,
        &mut s.search,
    );
    with_law!(&mut w.law, |law, hist| *hist =
        carry::carry_over(law, &old, hist, &pairs));
    w.nb.install(pairs, n, w.cell.h);
}

/// Renumbers the particles of `w` along a Morton curve of their (wrapped) fractional coordinates
/// on a 2^21 grid per axis; ties keep the old order, so the result depends only on the state.
/// Returns the new index of each old index.
fn renumber(w: &mut World, h_inv: &DMat3) -> Vec<u32> {
    let n = w.particles.len();
    let key: Vec<u64> = w
        .particles
        .pos
        .iter()
        .map(|x| morton_key(*h_inv * *x))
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

/// The rebuild of the part `w` (module docs): its phases in turn. Collective.
fn spread(w: &mut World, part: Part, scratch: &mut search::Scratch) {
    let comm = part.comm.clone();
    let basis = w.cell.reduce();
    let h_inv = w.cell.h.inverse();
    let mine = travellers(w, &part, basis, &h_inv);
    let (mine, total) = sort_across(&*comm, mine);
    let mine = move_to_owners(&*comm, mine, total);
    let cutoff = 2.0 * part.whole.r_max + w.params.dynamics.skin;
    let (send, got) = find_ghosts(w, &*comm, &mine, cutoff, &h_inv);
    let layout = install_bodies(w, comm.rank(), mine, got, send);
    let p = &w.particles;
    let own = layout.own.clone();
    let owned = |i: u32| own.contains(&(i as usize));
    let mut pairs = search::search_within(
        &w.cell,
        &h_inv,
        &p.pos,
        &p.radius,
        w.params.dynamics.skin,
        part.whole.r_max,
        scratch,
    );
    pairs.retain(|q| owned(q.i) || owned(q.j));
    carry_records(w, &*comm, &pairs, layout.records, &layout.owner);
    w.nb.install(pairs, w.particles.len(), w.cell.h);
    w.ranks = super::Ranks::of(Part {
        own: layout.own,
        global: layout.global,
        total,
        send: layout.send,
        recv: layout.recv,
        ..part
    });
}

/// Step 1: wraps the particles and ghosts of `w` into the cell (`h_inv` the inverse of its
/// reduced matrix, `basis` the change of basis [`Cell::reduce`](crate::cell::Cell::reduce)
/// made) and makes a traveller of each owned particle, with the records of the pairs it is the
/// first particle of, sorted by (key, global index); the old arrays and list are freed (the
/// travellers hold them).
fn travellers(w: &mut World, part: &Part, basis: [[i32; 3]; 3], h_inv: &DMat3) -> Vec<Traveller> {
    let n = w.particles.len();
    let mut shifts = Vec::with_capacity(n);
    for x in w.particles.pos.iter_mut() {
        let (xw, m) = w.cell.wrap(h_inv, *x);
        *x = xw;
        shifts.push(m);
    }
    let mut work = vec![1u64; n];
    for p in &w.nb.pairs {
        work[p.i as usize] += 1;
        work[p.j as usize] += 1;
    }
    let mut records: Vec<Vec<Record>> = (0..n).map(|_| Vec::new()).collect();
    let id = &w.particles.id;
    with_law!(&w.law, |_l, hist| {
        for (p, h) in w.nb.pairs.iter().zip(hist.iter()) {
            let (i, j) = (p.i as usize, p.j as usize);
            if part.own.contains(&i) {
                let k = carried_image(p, basis, shifts[i], shifts[j]);
                records[i].push(Record {
                    a: id[i],
                    b: id[j],
                    k: [k.x as i8, k.y as i8, k.z as i8],
                    hist: encode(h),
                });
            }
        }
    });
    let mut mine: Vec<Traveller> = part
        .own
        .clone()
        .map(|i| Traveller {
            key: morton_key(*h_inv * w.particles.pos[i]),
            body: Body::of(w, i, part.global[i]),
            work: work[i],
            records: std::mem::take(&mut records[i]),
        })
        .collect();
    drop(records);
    drop(work);
    // The old arrays and list now live in the travellers: free them before the exchanges (the
    // new ones are made from the travellers).
    release(w);
    mine.sort_by_key(order);
    mine
}

/// The order of the sort: (Morton key, old global index), every particle's its own (so that an
/// unstable sort, which needs no buffer, gives the one order).
fn order(t: &Traveller) -> (u64, u64) {
    (t.key, t.body.g)
}

/// Step 2: the sort across ranks, and each particle's new global index. Returns this rank's
/// sorted travellers and the whole world's count. Collective.
///
/// Sorting by regular samples: each rank sorts its own and offers `size` evenly spaced keys;
/// rank r takes the keys from the r-th splitter of all the offers in order, so that no rank
/// receives much more than twice its share (about 2 n / size), however the particles were
/// ordered before (a packing file, a tiling, or the last order after a large deformation).
/// The splitters decide only where the pieces of one sorted order are held: the order, and so
/// the results, do not depend on them.
fn sort_across(comm: &dyn Comm, mut mine: Vec<Traveller>) -> (Vec<Traveller>, u64) {
    let (rank, size) = (comm.rank(), comm.size());
    mine.sort_unstable_by_key(order);
    let offer: Vec<(u64, u64)> = if mine.is_empty() {
        Vec::new()
    } else {
        (0..size)
            .map(|q| order(&mine[q * mine.len() / size]))
            .collect()
    };
    let mut samples: Vec<(u64, u64)> = comm
        .all_gather(&encode(&offer))
        .iter()
        .flat_map(|b| decode::<Vec<(u64, u64)>>(b))
        .collect();
    samples.sort_unstable();
    // starts[r]: the first key rank r takes (rank 0 takes everything below starts[1]).
    let starts: Vec<(u64, u64)> = (0..size)
        .map(|r| match r {
            0 => (0, 0),
            _ => samples
                .get(r * samples.len() / size)
                .copied()
                .unwrap_or((u64::MAX, u64::MAX)),
        })
        .collect();
    let mut mine = exchange_travellers(comm, mine, |t| {
        starts.partition_point(|s| *s <= order(t)).max(1) - 1
    });
    mine.sort_unstable_by_key(order);
    let counts: Vec<u64> = comm
        .all_gather(&(mine.len() as u64).to_le_bytes())
        .iter()
        .map(|b| u64::from_le_bytes(b[..8].try_into().expect("8 bytes")))
        .collect();
    let total: u64 = counts.iter().sum();
    let offset: u64 = counts[..rank].iter().sum();
    for (q, t) in mine.iter_mut().enumerate() {
        t.body.g = offset + q as u64;
    }
    (mine, total)
}

/// Step 3: the cut of the new order by work at whole chunks, and the move of every particle to
/// its new owner. Ranks hold ascending ranges: the concatenation in rank order is in global
/// order. Collective.
fn move_to_owners(comm: &dyn Comm, mine: Vec<Traveller>, total: u64) -> Vec<Traveller> {
    let chunks = total.div_ceil(CHUNK as u64) as usize;
    let mut partial: Vec<(u64, u64)> = Vec::new();
    for t in &mine {
        let c = t.body.g / CHUNK as u64;
        match partial.last_mut() {
            Some((pc, wsum)) if *pc == c => *wsum += t.work,
            _ => partial.push((c, t.work)),
        }
    }
    let mut chunk_work = vec![0u64; chunks];
    for b in comm.all_gather(&encode(&partial)) {
        for (c, wsum) in decode::<Vec<(u64, u64)>>(&b) {
            chunk_work[c as usize] += wsum;
        }
    }
    let cut = Partition::from_chunk_work(&chunk_work, comm.size(), CHUNK, total as usize);
    exchange_travellers(comm, mine, |t| cut.owner(t.body.g as usize))
}

/// The lists of a ghost exchange: per neighbour rank, the indices of the particles sent to it.
type Lists = Vec<(usize, Vec<u32>)>;

/// Step 4: every rank's key range, and the owned particles within `cutoff` of each other rank's
/// boxes. Returns, per rank that gets some, the indices in `mine` of those sent, and the bodies
/// every rank sent this one, in rank order. Collective.
fn find_ghosts(
    w: &World,
    comm: &dyn Comm,
    mine: &[Traveller],
    cutoff: f64,
    h_inv: &DMat3,
) -> (Lists, Vec<Vec<Body>>) {
    let (rank, size) = (comm.rank(), comm.size());
    let range = match (mine.first(), mine.last()) {
        (Some(a), Some(b)) => Some((a.key, b.key)),
        _ => None,
    };
    let ranges: Vec<Option<(u64, u64)>> = comm
        .all_gather(&encode(&range))
        .iter()
        .map(|b| decode(b))
        .collect();
    let widths = w.cell.widths();
    let dim = w.dim();
    let mut send = Vec::new();
    let mut out = vec![Vec::<Body>::new(); size];
    for (q, r) in ranges.iter().enumerate() {
        let Some((lo, hi)) = *r else { continue };
        if q == rank {
            continue;
        }
        let rule = Ghosts::new(lo..hi + 1, cutoff, widths, dim);
        let mut list = Vec::new();
        for (o, t) in mine.iter().enumerate() {
            if rule.images_of(*h_inv * t.body.pos).next().is_some() {
                list.push(o as u32);
                out[q].push(t.body.clone());
            }
        }
        if !list.is_empty() {
            send.push((q, list));
        }
    }
    let got = comm
        .all_to_all(out.iter().map(encode).collect())
        .iter()
        .map(|b| decode(b))
        .collect();
    (send, got)
}

/// What the new part is made of: the owned range, the global index and owner of each local
/// particle, the ghost lists, and the records the owned particles brought.
struct Layout {
    own: std::ops::Range<usize>,
    global: Vec<u64>,
    owner: Vec<u32>,
    send: Lists,
    recv: Lists,
    records: Vec<Vec<Record>>,
}

/// The part's particles, owned and ghosts in global order (the owned moved out of the
/// travellers, which keep their records), set in `w`; `send` from indices in the travellers to
/// local indices.
fn install_bodies(
    w: &mut World,
    rank: usize,
    mine: Vec<Traveller>,
    got: Vec<Vec<Body>>,
    mut send: Lists,
) -> Layout {
    let own_count = mine.len();
    let ghost_ids: Vec<(usize, Vec<u64>)> = got
        .iter()
        .enumerate()
        .filter(|(_, l)| !l.is_empty())
        .map(|(q, l)| (q, l.iter().map(|b| b.g).collect()))
        .collect();
    let mut records = Vec::with_capacity(own_count);
    let mut bodies: Vec<(Body, u32)> =
        Vec::with_capacity(own_count + got.iter().map(Vec::len).sum::<usize>());
    for t in mine {
        records.push(t.records);
        bodies.push((t.body, rank as u32));
    }
    for (q, list) in got.into_iter().enumerate() {
        bodies.extend(list.into_iter().map(|b| (b, q as u32)));
    }
    bodies.sort_by_key(|(b, _)| b.g);
    let global: Vec<u64> = bodies.iter().map(|(b, _)| b.g).collect();
    let owner: Vec<u32> = bodies.iter().map(|(_, o)| *o).collect();
    let start = owner.partition_point(|&o| (o as usize) < rank);
    let own = start..start + own_count;
    debug_assert!(owner[own.clone()].iter().all(|&o| o as usize == rank));
    let local = |g: u64| global.binary_search(&g).expect("a local particle") as u32;
    for (_, list) in send.iter_mut() {
        for o in list.iter_mut() {
            *o = (start + *o as usize) as u32;
        }
    }
    let recv = ghost_ids
        .into_iter()
        .map(|(q, l)| (q, l.into_iter().map(local).collect()))
        .collect();
    let plain: Vec<Body> = bodies.into_iter().map(|(b, _)| b).collect();
    set_bodies(w, &plain);
    Layout {
        own,
        global,
        owner,
        send,
        recv,
        records,
    }
}

/// Step 5: the history of each new pair from the record of its key (mirrored if its ends
/// swapped): ours, or from the rank that holds it when the other end is a ghost here. Records
/// stay where they are; the maps and the matches hold their indices. Collective.
fn carry_records(
    w: &mut World,
    comm: &dyn Comm,
    pairs: &[Pair],
    records: Vec<Vec<Record>>,
    owner: &[u32],
) {
    let (rank, size) = (comm.rank(), comm.size());
    let id = &w.particles.id;
    type Key = (u32, u32, [i8; 3]);
    let ours: Vec<Record> = records.into_iter().flatten().collect();
    let index = |rs: &[Record]| -> HashMap<Key, u32> {
        rs.iter()
            .enumerate()
            .map(|(x, r)| ((r.a, r.b, r.k), x as u32))
            .collect()
    };
    let held = index(&ours);
    // Same orientation and image: the pair as it was; else its ends swapped (for a pair with
    // its own image: the image changed sign), and the history is mirrored.
    let find = |map: &HashMap<Key, u32>, q: &Pair| -> Option<(u32, bool)> {
        let (a, b) = (id[q.i as usize], id[q.j as usize]);
        if let Some(&x) = map.get(&(a, b, q.k)) {
            return Some((x, false));
        }
        let x = *map.get(&(b, a, [-q.k[0], -q.k[1], -q.k[2]]))?;
        Some((x, true))
    };
    // Per pair: (from the other ranks' records, index, mirrored).
    let mut found: Vec<Option<(bool, u32, bool)>> = Vec::with_capacity(pairs.len());
    let mut out = vec![Vec::<&Record>::new(); size];
    for q in pairs {
        let f = find(&held, q);
        if let Some((x, _)) = f {
            // The other end's owner lists the pair too: send it the record.
            for e in [q.i, q.j] {
                let o = owner[e as usize] as usize;
                if o != rank {
                    out[o].push(&ours[x as usize]);
                }
            }
        }
        found.push(f.map(|(x, swap)| (false, x, swap)));
    }
    let bytes: Vec<Vec<u8>> = out.iter().map(encode).collect();
    drop(out);
    drop(held);
    let theirs: Vec<Record> = comm
        .all_to_all(bytes)
        .iter()
        .flat_map(|b| decode::<Vec<Record>>(b))
        .collect();
    let map = index(&theirs);
    for (q, f) in pairs.iter().zip(found.iter_mut()) {
        if f.is_none() {
            *f = find(&map, q).map(|(x, swap)| (true, x, swap));
        }
    }
    drop(map);
    with_law!(&mut w.law, |law, hist| {
        *hist = found
            .into_iter()
            .map(|f| match f {
                Some((other, x, swap)) => {
                    let r = if other {
                        &theirs[x as usize]
                    } else {
                        &ours[x as usize]
                    };
                    let mut h = decode(&r.hist);
                    if swap {
                        law.mirror(&mut h);
                    }
                    h
                }
                None => Default::default(),
            })
            .collect();
    });
}

/// Frees the particle arrays, the list and the histories of `w` (all held by the travellers of
/// a rebuild by then).
fn release(w: &mut World) {
    w.particles = Default::default();
    w.mass = Vec::new();
    w.inertia = Vec::new();
    w.nb.pairs = Vec::new();
    w.nb.disp = Vec::new();
    with_law!(&mut w.law, |_l, hist| *hist = Vec::new());
}

/// Sends each traveller to the rank `to` gives it and returns what this rank receives, in rank
/// order (its own kept in place, not encoded). Collective.
fn exchange_travellers(
    comm: &dyn Comm,
    mine: Vec<Traveller>,
    to: impl Fn(&Traveller) -> usize,
) -> Vec<Traveller> {
    let (rank, size) = (comm.rank(), comm.size());
    let mut kept = Vec::new();
    let mut out: Vec<Vec<Traveller>> = (0..size).map(|_| Vec::new()).collect();
    for t in mine {
        let r = to(&t);
        if r == rank {
            kept.push(t);
        } else {
            out[r].push(t);
        }
    }
    let bytes: Vec<Vec<u8>> = out.iter().map(encode).collect();
    drop(out);
    let got = comm.all_to_all(bytes);
    let mut all = Vec::with_capacity(kept.len());
    for (q, b) in got.into_iter().enumerate() {
        if q == rank {
            all.append(&mut kept);
        } else {
            all.extend(decode::<Vec<Traveller>>(&b));
        }
    }
    all
}

/// Work of a rank above this factor of the best cut's makes the parts be cut again.
const IMBALANCE: f64 = 1.05;

/// Cuts the world again where the work of the new list (one plus the listed pairs of each
/// particle) is spread worse than a new cut would spread it: the cut of a rebuild comes from the
/// pairs of the list before it, which may be empty (a packing just read) or stale (a band
/// forming). The order and the lists stay as they are, so results do not change. Collective.
fn rebalance(w: &mut World) {
    let Some(part) = w.ranks.part() else { return };
    let comm = part.comm.clone();
    let size = comm.size();
    let mut degree = vec![0u64; w.particles.len()];
    for p in &w.nb.pairs {
        degree[p.i as usize] += 1;
        degree[p.j as usize] += 1;
    }
    let first = part.global.get(part.own.start).copied().unwrap_or(0) / CHUNK as u64;
    let mine: Vec<u64> = degree[part.own.clone()]
        .chunks(CHUNK)
        .map(|c| c.iter().map(|d| 1 + d).sum())
        .collect();
    let mut chunk_work = vec![0u64; part.total.div_ceil(CHUNK as u64) as usize];
    let mut rank_work = vec![0u64; size];
    for (r, b) in comm.all_gather(&encode(&(first, mine))).iter().enumerate() {
        let (c0, works): (u64, Vec<u64>) = decode(b);
        for (k, wk) in works.iter().enumerate() {
            chunk_work[c0 as usize + k] = *wk;
            rank_work[r] += wk;
        }
    }
    let cut = Partition::from_chunk_work(&chunk_work, size, CHUNK, part.total as usize);
    let best = (0..size)
        .map(|r| {
            let c = cut.range(r);
            chunk_work[c.start / CHUNK..c.end.div_ceil(CHUNK)]
                .iter()
                .sum::<u64>()
        })
        .max()
        .unwrap_or(0);
    let now = rank_work.iter().copied().max().unwrap_or(0);
    if (now as f64) > IMBALANCE * best as f64 {
        super::assemble::recut(w, &cut);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::comm::Threads;
    use glam::DVec3;
    use rand_core::{RngCore, SeedableRng};

    fn traveller(key: u64, g: u64) -> Traveller {
        Traveller {
            key,
            body: Body {
                g,
                pos: DVec3::ZERO,
                vel: DVec3::ZERO,
                spin: DVec3::ZERO,
                disp: DVec3::ZERO,
                radius: 1.0,
                mass: 1.0,
                inertia: 1.0,
                id: g as u32,
            },
            work: 1,
            records: Vec::new(),
        }
    }

    /// However the particles are spread before the sort (here: random keys, and the worst case
    /// for splitting at each rank's first key, every rank starting with a large key), the sort
    /// gives the one ascending order and no rank more than twice its share (n / size) plus the
    /// samples' granularity.
    #[test]
    fn the_sort_across_ranks_is_one_order_and_balanced() {
        for size in [2, 3, 4] {
            let got = Threads::run(size, |comm| {
                let r = comm.rank() as u64;
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(r);
                let n = 2000 + 500 * r;
                let mut mine: Vec<Traveller> = (0..n)
                    .map(|q| traveller(rng.next_u64() >> 8, r * 10_000 + q))
                    .collect();
                mine[0].key = u64::MAX - r;
                let (sorted, total) = sort_across(&*comm, mine);
                let keys: Vec<(u64, u64)> = sorted.iter().map(order).collect();
                let g: Vec<u64> = sorted.iter().map(|t| t.body.g).collect();
                (keys, g, total)
            });
            let total = got[0].2;
            let n: u64 = (0..size as u64).map(|r| 2000 + 500 * r).sum();
            assert_eq!(total, n);
            let all: Vec<(u64, u64)> = got.iter().flat_map(|x| x.0.clone()).collect();
            assert!(
                all.windows(2).all(|w| w[0] < w[1]),
                "{size} ranks: one order"
            );
            let g: Vec<u64> = got.iter().flat_map(|x| x.1.clone()).collect();
            assert!(
                g.iter().copied().eq(0..n),
                "{size} ranks: new global indices"
            );
            for (r, x) in got.iter().enumerate() {
                let most = 2 * n / size as u64 + (n / size as u64) / 2;
                assert!(
                    (x.0.len() as u64) <= most,
                    "{size} ranks: rank {r} holds {} of {n}",
                    x.0.len()
                );
            }
        }
    }
}
