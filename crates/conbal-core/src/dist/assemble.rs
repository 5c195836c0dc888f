//! Parts made without a whole world anywhere: from each rank's owned particles and the pairs
//! with an owned end, the ghosts asked of their owners. A packing made on the ranks, a
//! checkpoint read in pieces and a re-cut all end here ([`assemble`]).

use super::{decode, encode, set_bodies, Body, Part};
use crate::comm::Comm;
use crate::contact::Pair;
use crate::domain::Partition;
use crate::law::with_law;
use crate::state::{Whole, World};
use crate::CHUNK;
use std::sync::Arc;

/// The cut of `n` particles into `ranks` stretches of whole chunks by count alone: the cut of a
/// world without a list (a packing just made or read), and of a checkpoint read in pieces
/// before its pairs are known.
pub fn count_cut(n: u64, ranks: usize) -> Partition {
    let chunks = n.div_ceil(CHUNK as u64) as usize;
    let work: Vec<u64> = (0..chunks)
        .map(|c| (n - (c * CHUNK) as u64).min(CHUNK as u64))
        .collect();
    Partition::from_chunk_work(&work, ranks, CHUNK, n as usize)
}

/// A world of this rank's stretch of a packing without a list (made or read on every rank, each
/// keeping `count_cut(whole.count, ranks)`'s range of it, in order): `w` holds those particles
/// and no pairs, `whole` the whole packing's sums. The time step is that of the whole packing's
/// smallest sphere. Not collective.
pub fn fresh(mut w: World, comm: Arc<dyn Comm>, whole: Whole) -> World {
    let cut = count_cut(whole.count, comm.size());
    let r = cut.range(comm.rank());
    assert_eq!(
        w.particles.len(),
        r.len(),
        "this rank's stretch of the packing"
    );
    assert!(w.nb.pairs.is_empty(), "a packing without a list");
    w.nb.pending = true;
    w.ranks = super::Ranks::of(Part {
        comm,
        own: 0..r.len(),
        global: (r.start as u64..r.end as u64).collect(),
        total: whole.count,
        whole,
        waited: Default::default(),
        send: Vec::new(),
        recv: Vec::new(),
    });
    w.dt = w.rayleigh_cap();
    w
}

/// Rank `comm.rank()`'s part under `cut`: `shell` (a world without particles or pairs: the
/// cell, the law with the histories of `pairs`, the settings and the clock), `own` (the bodies
/// of its stretch `cut.range(rank)`, in order), `pairs` (the pairs with an owned end in the
/// whole list's order, ends by global index, parallel to the histories in `shell.law`) and
/// `whole` (the whole world's sums). The other ends of the pairs become ghosts, asked of their
/// owners together with the routing of their updates. Collective.
pub(crate) fn assemble(
    mut shell: World,
    cut: &Partition,
    comm: Arc<dyn Comm>,
    own: Vec<Body>,
    pairs: Vec<Pair>,
    whole: Whole,
) -> World {
    let (rank, size) = (comm.rank(), comm.size());
    let mine = cut.range(rank);
    let (lo, hi) = (mine.start as u64, mine.end as u64);
    debug_assert_eq!(own.len(), mine.len());
    let mut ghosts: Vec<u64> = pairs
        .iter()
        .flat_map(|p| [p.i as u64, p.j as u64])
        .filter(|g| !(lo..hi).contains(g))
        .collect();
    ghosts.sort_unstable();
    ghosts.dedup();
    // Ask each owner for its particles we hold as ghosts (ascending), and answer the others.
    let mut asks = vec![Vec::<u64>::new(); size];
    for &g in &ghosts {
        asks[cut.owner(g as usize)].push(g);
    }
    let asked: Vec<Vec<u64>> = comm
        .all_to_all(asks.iter().map(encode).collect())
        .iter()
        .map(|b| decode(b))
        .collect();
    let below = ghosts.partition_point(|&g| g < lo);
    let mut send = Vec::new();
    let mut replies = vec![encode(&Vec::<Body>::new()); size];
    for (q, list) in asked.iter().enumerate() {
        if q == rank || list.is_empty() {
            continue;
        }
        let bodies: Vec<&Body> = list.iter().map(|&g| &own[(g - lo) as usize]).collect();
        replies[q] = encode(&bodies);
        send.push((
            q,
            list.iter()
                .map(|&g| (below as u64 + g - lo) as u32)
                .collect(),
        ));
    }
    drop(asked);
    let got: Vec<Vec<Body>> = comm.all_to_all(replies).iter().map(|b| decode(b)).collect();
    let global: Vec<u64> = ghosts[..below]
        .iter()
        .copied()
        .chain(lo..hi)
        .chain(ghosts[below..].iter().copied())
        .collect();
    let local = |g: u64| global.binary_search(&g).expect("a listed end is local") as u32;
    let mut recv: Vec<(usize, Vec<u32>)> = Vec::new();
    for (q, list) in got.iter().enumerate() {
        if !list.is_empty() {
            recv.push((q, list.iter().map(|b| local(b.g)).collect()));
        }
    }
    // Owners hold ascending stretches: their ghosts in rank order are in global order.
    let mut theirs = got.into_iter().flatten();
    let mut bodies: Vec<Body> = Vec::with_capacity(global.len());
    bodies.extend(theirs.by_ref().take(below));
    bodies.extend(own);
    bodies.extend(theirs);
    debug_assert!(bodies.iter().map(|b| b.g).eq(global.iter().copied()));
    set_bodies(&mut shell, &bodies);
    drop(bodies);
    shell.nb.pairs = pairs
        .iter()
        .map(|p| Pair {
            i: local(p.i as u64),
            j: local(p.j as u64),
            k: p.k,
        })
        .collect();
    shell.ranks = super::Ranks::of(Part {
        comm,
        own: below..below + mine.len(),
        global,
        total: cut.range(size - 1).end as u64,
        whole,
        waited: Default::default(),
        send,
        recv,
    });
    shell
}

/// Cuts the part `w` again along `cut` (the same order and list: results do not change): each
/// rank sends its owned particles to their new owners, and each pair whose first particle it
/// owns, with its history, to the new owners of both ends; then the parts are assembled.
/// Collective.
pub(crate) fn recut(w: &mut World, cut: &Partition) {
    let part = w.ranks.take().expect("a part to cut again");
    let comm = part.comm.clone();
    let (rank, size) = (comm.rank(), comm.size());
    let mut by_owner: Vec<Vec<Body>> = (0..size).map(|_| Vec::new()).collect();
    for i in part.own.clone() {
        let g = part.global[i];
        by_owner[cut.owner(g as usize)].push(Body::of(w, i, g));
    }
    let mut kept = std::mem::take(&mut by_owner[rank]);
    let out = by_owner.iter().map(encode).collect();
    drop(by_owner);
    let mut own: Vec<Body> = Vec::new();
    for (q, b) in comm.all_to_all(out).iter().enumerate() {
        if q == rank {
            own.append(&mut kept);
        } else {
            own.extend(decode::<Vec<Body>>(b));
        }
    }
    // Each pair whose first particle is owned, to the new owners of its ends (once each).
    let out: Vec<Vec<u8>> = with_law!(&w.law, |_l, hist| {
        let mut lists: Vec<Vec<(Pair, _)>> = (0..size).map(|_| Vec::new()).collect();
        for (p, h) in w.nb.pairs.iter().zip(hist.iter()) {
            if !part.own.contains(&(p.i as usize)) {
                continue;
            }
            let (gi, gj) = (part.global[p.i as usize], part.global[p.j as usize]);
            let global = Pair {
                i: gi as u32,
                j: gj as u32,
                k: p.k,
            };
            let (a, b) = (cut.owner(gi as usize), cut.owner(gj as usize));
            lists[a].push((global, h));
            if b != a {
                lists[b].push((global, h));
            }
        }
        lists.iter().map(encode).collect()
    });
    let got = comm.all_to_all(out);
    let mut shell = super::shell(w);
    *w = super::shell(&shell);
    let mut pairs = Vec::new();
    // Senders own ascending stretches, so their lists in rank order keep the whole list's order.
    with_law!(&mut shell.law, |_l, hist| {
        for b in &got {
            for (p, h) in decode::<Vec<(Pair, _)>>(b) {
                pairs.push(p);
                hist.push(h);
            }
        }
    });
    drop(got);
    *w = assemble(shell, cut, comm, own, pairs, part.whole);
}

/// Rank `comm.rank()`'s part of `base.tiled(k)` ([`World::tiled`]; `base` whole and the same on
/// every rank, its labels 0..N each once), made without the whole tiled state anywhere: the
/// rank's stretch of the copies (cut by count), the tiled pairs with an end in it and their
/// histories, and its ghosts asked of their owners. Gathered, the parts are `base.tiled(k)`.
/// Collective.
pub fn tiled(
    base: &World,
    k: [usize; 3],
    comm: Arc<dyn Comm>,
) -> Result<World, crate::state::TileError> {
    assert!(base.ranks.part().is_none(), "a whole world to tile");
    let n = base.particles.len();
    let copies: usize = k.iter().product();
    let total = (n * copies) as u64;
    let cut = count_cut(total, comm.size());
    let mine = cut.range(comm.rank());
    let (lo, hi) = (mine.start as u32, mine.end as u32);
    // The same checks, and so the same answer, on every rank.
    let mut shell = base.tiled_without_particles(k, |g| (lo..hi).contains(&g))?;
    let (_, p) = crate::state::tile_range(&base.cell, &base.particles, k, mine.clone())?;
    // Copy c of base particle i: its state, shifted, under its new label.
    let own: Vec<Body> = mine
        .clone()
        .zip(0..)
        .map(|(g, q)| Body {
            pos: p.pos[q],
            id: p.id[q],
            ..Body::of(base, g % n, g as u64)
        })
        .collect();
    drop(p);
    // The whole tiling's sums in label order: label N c + l is copy c of the base's label l.
    let r = &base.particles.radius;
    let order = crate::ranks::label_order(&base.particles);
    let whole = crate::ranks::whole_in_order((0..copies).flat_map(|_| order.iter().map(|&i| r[i])));
    let pairs = std::mem::take(&mut shell.nb.pairs);
    Ok(assemble(shell, &cut, comm, own, pairs, whole))
}
