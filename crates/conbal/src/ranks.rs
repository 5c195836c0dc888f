//! Runs spread over several ranks (docs/parallel.md): rank 0 builds the run (or reads its
//! checkpoint) and sends every rank its part of the world ([`spread`]), which it steps; rank 0
//! alone writes the run folder, from the whole world gathered whenever an output needs it, so
//! that every file is the one a single process writes.

use crate::io::writer::Writer;
use anyhow::Result;
use conbal_core::comm::Comm;
use conbal_core::dist;
use conbal_core::program::{Flow, Observer, Run};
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

/// The run rank 0 built or read (`Some` there, `None` on the other ranks), spread over the
/// ranks: each gets its part of the world and the program, and only rank 0 ever holds the whole
/// world. Collective.
pub fn spread(comm: Arc<dyn Comm>, run: Option<Run>) -> Run {
    let program = run.as_ref().map(|r| (r.stages.clone(), r.progress.clone()));
    let whole = run.as_ref().map(|r| &r.world).zip(program.as_ref());
    let (world, (stages, progress)) = dist::scatter(whole, comm);
    Run {
        world,
        stages,
        progress,
    }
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
    let own = w
        .part
        .as_ref()
        .map_or(0..w.particles.len(), |p| p.own.clone());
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
        exchange: w.part.as_ref().map_or(0.0, |p| p.exchange_seconds()),
    };
    let bytes = postcard::to_allocvec(&mine).expect("encoding to memory");
    comm.all_gather(&bytes)
        .iter()
        .map(|b| postcard::from_bytes(b).expect("a load from the same build"))
        .collect()
}

/// The run `run` with the whole world `world` in place of its part.
fn view(run: &Run, world: conbal_core::state::World) -> Run {
    Run {
        world,
        stages: run.stages.clone(),
        progress: run.progress.clone(),
    }
}

/// The observer of every rank of a spread run: on rank 0 it drives the [`Writer`] with the whole
/// world whenever the writer needs one (gathered from every rank), and every rank stops where
/// rank 0 stops.
pub struct Spread<'a> {
    comm: Arc<dyn Comm>,
    writer: Option<&'a mut Writer>,
    probes: Option<crate::io::loci::ProbesOnly>,
}

impl<'a> Spread<'a> {
    /// The observer of rank `comm.rank()`: `writer` on rank 0; on the others, `probes` writes the
    /// branches of the yield-locus probes they run.
    pub fn new(
        comm: Arc<dyn Comm>,
        writer: Option<&'a mut Writer>,
        probes: Option<crate::io::loci::ProbesOnly>,
    ) -> Spread<'a> {
        Spread {
            comm,
            writer,
            probes,
        }
    }

    /// Calls `f` with the whole run when `whole` (gathered) or the part, on rank 0; then every
    /// rank agrees on how to go on.
    fn call(
        &mut self,
        run: &Run,
        whole: bool,
        f: impl FnOnce(&mut Writer, &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>>,
    ) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        let gathered = if whole {
            dist::gather_to(&run.world, Some(0))
        } else {
            None
        };
        let mut status = 0u8;
        let mut error = None;
        if let Some(w) = self.writer.as_deref_mut() {
            let r = match gathered {
                Some(g) => f(w, &view(run, g)),
                None => f(w, run),
            };
            match r {
                Ok(Flow::Stop) => status = 1,
                Ok(Flow::Continue) => {}
                Err(e) => {
                    status = 2;
                    error = Some(e);
                }
            }
        }
        if crate::interrupt::received().is_some() {
            status = status.max(1);
        }
        match agree(&*self.comm, status) {
            2 => Err(error.unwrap_or_else(|| "rank 0 could not write the outputs".into())),
            1 => Ok(Flow::Stop),
            _ => Ok(Flow::Continue),
        }
    }
}

impl Spread<'_> {
    /// `f` on rank 0's writer with `run` (the whole run: experiments get it on every rank); then
    /// every rank agrees whether it succeeded.
    fn on_root(
        &mut self,
        run: &Run,
        f: impl FnOnce(&mut Writer, &Run) -> Result<(), Box<dyn std::error::Error + Send + Sync>>,
    ) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        let r = match self.writer.as_deref_mut() {
            Some(w) => f(w, run),
            None => Ok(()),
        };
        match (agree(&*self.comm, r.is_err() as u8), r) {
            (_, Err(e)) => Err(e),
            (0, Ok(())) => Ok(()),
            _ => Err("rank 0 could not write the outputs".into()),
        }
    }
}

/// The test suite's fault on one rank alone: with `CONBAL_TEST_FAIL_RANK=R` (the MPI tests
/// only), rank R panics after step 100, so that a failure the other ranks do not share can be
/// checked to end every rank instead of leaving them waiting.
fn fail_point(comm: &dyn Comm, step: u64) {
    static RANK: std::sync::OnceLock<Option<usize>> = std::sync::OnceLock::new();
    let fail = RANK.get_or_init(|| {
        std::env::var("CONBAL_TEST_FAIL_RANK")
            .ok()
            .and_then(|v| v.parse().ok())
    });
    if *fail == Some(comm.rank()) && step > 100 {
        panic!(
            "CONBAL_TEST_FAIL_RANK: a failure on rank {} alone",
            comm.rank()
        );
    }
}

impl Observer for Spread<'_> {
    fn stop(&self) -> conbal_core::program::Stop {
        crate::interrupt::STOP
    }

    fn branches(&self) -> Option<&dyn conbal_core::program::locus::LocusObserver> {
        match self.writer.as_deref() {
            Some(w) => w.branches(),
            None => self
                .probes
                .as_ref()
                .map(|p| p as &dyn conbal_core::program::locus::LocusObserver),
        }
    }

    fn experiment(
        &mut self,
        run: &Run,
        index: usize,
        result: &conbal_core::program::Experiment,
    ) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        self.on_root(run, |w, r| w.experiment(r, index, result))
    }

    fn loci(
        &mut self,
        run: &Run,
        index: usize,
        loci: &[conbal_core::program::locus::Locus],
    ) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        self.on_root(run, |w, r| w.loci(r, index, loci))
    }

    fn step(&mut self, run: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        fail_point(&*self.comm, run.world.step);
        let wants = self
            .writer
            .as_deref_mut()
            .is_some_and(|w| w.wants_world(run));
        let whole = agree(&*self.comm, wants as u8) > 0;
        self.call(run, whole, |w, r| w.step(r))
    }

    fn stage_end(
        &mut self,
        run: &Run,
        index: usize,
    ) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        self.call(run, true, |w, r| w.stage_end(r, index))
    }
}
