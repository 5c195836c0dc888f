//! Runs spread over several ranks (docs/parallel.md): every rank builds or reads its own part
//! of the world and steps it; every rank drives its own [`crate::io::writer::Writer`], whose
//! outputs are collective (rank 0 writes the files from the pieces the others send), so that
//! every file is the one a single process writes and no rank holds the whole state.

use anyhow::Result;
use conbal_core::comm::Comm;
use std::cell::RefCell;
use std::sync::Arc;

thread_local! {
    /// The ranks of the run this thread drives (the main thread's, in the MPI build).
    static COMM: RefCell<Option<Arc<dyn Comm>>> = const { RefCell::new(None) };
}

/// The ranks of the run this thread drives, when there are more than one.
pub fn comm() -> Option<Arc<dyn Comm>> {
    COMM.with_borrow(|c| c.clone()).filter(|c| c.size() > 1)
}

/// Sets the ranks of the run this thread drives: the MPI build's start-up, or a test that runs
/// ranks as threads.
pub fn set_comm(c: Option<Arc<dyn Comm>>) {
    COMM.with_borrow_mut(|slot| *slot = c);
}

/// Whether this process writes the outputs: rank 0, or the only process.
pub fn is_root() -> bool {
    comm().is_none_or(|c| c.rank() == 0)
}

/// Every rank's flag, combined: the largest.
fn agree(comm: &dyn Comm, mine: u8) -> u8 {
    comm.all_gather(&[mine])
        .iter()
        .filter_map(|b| b.first().copied())
        .max()
        .unwrap_or(mine)
}

/// Whether every rank succeeded at a step that only some of them may fail (rank 0's set-up):
/// `Err` on every rank if one failed, with that rank's message where it is this one; an
/// [`InputError`](crate::InputError) on one rank is one on every rank (the exit status agrees).
pub fn agree_ok<T>(comm: &dyn Comm, r: Result<T>) -> Result<T> {
    let mine = match &r {
        Ok(_) => 0,
        Err(e) if e.downcast_ref::<crate::InputError>().is_some() => 2,
        Err(_) => 1,
    };
    match (agree(comm, mine), r) {
        (_, Err(e)) => Err(e),
        (0, Ok(v)) => Ok(v),
        (2, Ok(_)) => Err(crate::InputError("another rank failed (rank 0 says why)".into()).into()),
        (_, Ok(_)) => Err(anyhow::anyhow!("another rank failed (rank 0 says why)")),
    }
}

/// Rank 0's `v` on every rank (rank 0 passes `Some`, the others `None`). Collective.
pub fn from_root<T: serde::Serialize + serde::de::DeserializeOwned>(
    comm: &dyn Comm,
    v: Option<&T>,
) -> T {
    let out = match v {
        Some(v) => vec![postcard::to_allocvec(v).expect("encoding to memory"); comm.size()],
        None => vec![Vec::new(); comm.size()],
    };
    postcard::from_bytes(&comm.all_to_all(out)[0]).expect("rank 0's value, from the same build")
}

/// What one rank held at the end of a spread run and what its steps cost: the load balance
/// (`summary.json` `rank_load`).
#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
pub struct Load {
    /// Particles owned.
    pub particles: usize,
    /// Ghosts held.
    pub ghosts: usize,
    /// Listed pairs (those with an owned end).
    pub pairs: usize,
    /// Pairs whose first particle is owned (the rank's share of the pair sums).
    pub own_pairs: usize,
    /// Wall time of the steps (s), waiting for the other ranks included.
    pub seconds: f64,
    /// Of it, the force stage (s), its reduction included.
    pub forces: f64,
    /// Of it, the exchanges with the other ranks (s), waiting for them included: the time this
    /// rank had no work while the others finished theirs, and the messages.
    pub exchange: f64,
}

/// Every rank's [`Load`], in rank order (on every rank). Collective.
pub fn loads(
    comm: &dyn Comm,
    w: &conbal_core::state::World,
    profile: &conbal_core::step::Profile,
) -> Vec<Load> {
    let own = w.ranks.own(w.particles.len());
    let mine = Load {
        particles: own.len(),
        ghosts: w.particles.len() - own.len(),
        pairs: w.nb.pairs.len(),
        own_pairs: w
            .nb
            .pairs
            .iter()
            .filter(|p| own.contains(&(p.i as usize)))
            .count(),
        seconds: profile.total(),
        forces: profile.forces,
        exchange: w.ranks.exchange_seconds(),
    };
    let bytes = postcard::to_allocvec(&mine).expect("encoding to memory");
    comm.all_gather(&bytes)
        .iter()
        .map(|b| postcard::from_bytes(b).expect("a load from the same build"))
        .collect()
}
