//! The part of a world one rank holds, as the step pipeline and the outputs use it: its owned
//! range and global order, what it knows of the whole, its ghost lists, and the collectives on
//! its communicator (sums folded along the tree of [`crate::reduce`], a value continued from rank
//! to rank, agreements). The rebuild, the cut and the streamed outputs that make and use parts
//! are in [`crate::dist`].

use super::Whole;
use crate::comm::Comm;
use crate::particles::Particles;
use glam::DVec3;
use serde::{de::DeserializeOwned, Serialize};
use std::ops::Range;
use std::sync::Arc;

/// What the part of a world held by one rank knows about the whole (not saved: a checkpoint
/// holds the whole world).
#[derive(Clone)]
pub struct Part {
    pub(crate) comm: Arc<dyn Comm>,
    /// Local indices of the particles this rank owns (the others are ghosts).
    pub own: Range<usize>,
    /// Global index (position in the whole world's order) of each local particle, ascending.
    pub global: Vec<u64>,
    /// Particles in the whole world.
    pub total: u64,
    /// Sums and extremes over the whole world's particles.
    pub whole: Whole,
    /// Wall time spent in the steps' exchanges with other ranks, waiting for them included
    /// (ns; shared by the copies of this part).
    pub(crate) waited: Arc<std::sync::atomic::AtomicU64>,
    /// Per rank that holds ghosts of ours: the local indices of the owned particles it holds, in
    /// the order they are sent.
    pub(crate) send: Vec<(usize, Vec<u32>)>,
    /// Per rank whose particles we hold as ghosts: their local indices, in the order it sends.
    pub(crate) recv: Vec<(usize, Vec<u32>)>,
}

impl std::fmt::Debug for Part {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Part")
            .field("rank", &self.comm.rank())
            .field("ranks", &self.comm.size())
            .field("own", &self.own)
            .field("particles", &self.global.len())
            .field("total", &self.total)
            .finish()
    }
}

/// A reduction message or record could not be decoded: a bug or a mismatched build on another
/// rank, never user input.
pub(crate) fn decode<T: DeserializeOwned>(b: &[u8]) -> T {
    postcard::from_bytes(b).expect("a message from another rank of the same build decodes")
}

pub(crate) fn encode<T: Serialize>(v: &T) -> Vec<u8> {
    postcard::to_allocvec(v).expect("encoding to memory does not fail")
}

impl Part {
    /// This rank.
    pub fn rank(&self) -> usize {
        self.comm.rank()
    }

    /// Number of ranks.
    pub fn ranks(&self) -> usize {
        self.comm.size()
    }

    /// The communicator.
    pub fn comm(&self) -> &Arc<dyn Comm> {
        &self.comm
    }

    /// Wall time spent in the steps' exchanges with other ranks so far (s), waiting for them
    /// included: what the other ranks' extra work and the network cost this one.
    pub fn exchange_seconds(&self) -> f64 {
        self.waited.load(std::sync::atomic::Ordering::Relaxed) as f64 * 1e-9
    }

    /// Runs `f` (an exchange) and counts its wall time.
    pub(crate) fn timed<T>(&self, f: impl FnOnce() -> T) -> T {
        let t = std::time::Instant::now();
        let r = f();
        let ns = t.elapsed().as_nanos() as u64;
        self.waited
            .fetch_add(ns, std::sync::atomic::Ordering::Relaxed);
        r
    }

    /// Index of the first chunk this rank owns.
    /// The global index of the first owned piece of `len` particles (a divisor of [`CHUNK`]).
    fn first_piece(&self, len: usize) -> u64 {
        self.global
            .get(self.own.start)
            .map_or(0, |g| g / len as u64)
    }

    /// Folds the values of the owned pieces of `len` particles ([`CHUNK`] or [`crate::LEAF`]),
    /// in order, with those of every other rank along the tree of [`crate::reduce`]: the value
    /// [`crate::reduce::fold`] gives over every piece of the whole world. Collective.
    pub(crate) fn fold<T>(&self, own: &[T], len: usize, f: impl Fn(T, T) -> T + Copy) -> Option<T>
    where
        T: Copy + Serialize + DeserializeOwned,
    {
        let n = self.total.div_ceil(len as u64);
        let nodes = if own.is_empty() {
            Vec::new()
        } else {
            crate::reduce::nodes(own, self.first_piece(len), n, f)
        };
        let merge = |a: Vec<u8>, b: Vec<u8>| {
            encode(&crate::reduce::merge(
                decode::<Vec<crate::reduce::Node<T>>>(&a),
                decode(&b),
                n,
                f,
            ))
        };
        let all: Vec<crate::reduce::Node<T>> =
            decode(&self.timed(|| self.comm.all_reduce(encode(&nodes), &merge)));
        crate::reduce::root(&all, n, f)
    }

    /// The largest of every rank's `mine`. Collective.
    pub fn max_u8(&self, mine: u8) -> u8 {
        let max = |a: Vec<u8>, b: Vec<u8>| vec![a[0].max(b[0])];
        self.timed(|| self.comm.all_reduce(vec![mine], &max))[0]
    }

    /// Whether `mine` holds on any rank. Collective.
    pub fn any(&self, mine: bool) -> bool {
        let or = |a: Vec<u8>, b: Vec<u8>| vec![a[0] | b[0]];
        self.timed(|| self.comm.all_reduce(vec![mine as u8], &or))[0] == 1
    }

    /// The smallest of every rank's `x` (exact, whatever the order). Collective.
    pub(crate) fn min(&self, x: f64) -> f64 {
        let word = |b: &[u8]| f64::from_le_bytes(b[..8].try_into().expect("8 bytes"));
        let min = |a: Vec<u8>, b: Vec<u8>| word(&a).min(word(&b)).to_le_bytes().to_vec();
        word(&self.timed(|| self.comm.all_reduce(x.to_le_bytes().to_vec(), &min)))
    }

    /// Sends the positions, velocities and spins of the owned particles to the ranks that hold
    /// them as ghosts, and updates the ghosts from their owners. Collective among neighbours.
    pub(crate) fn update_ghosts(&self, p: &mut Particles) {
        let out = self
            .send
            .iter()
            .map(|(r, list)| {
                let mut b = Vec::with_capacity(list.len() * 72);
                for &i in list {
                    let i = i as usize;
                    for v in [p.pos[i], p.vel[i], p.spin[i]] {
                        for c in v.to_array() {
                            b.extend_from_slice(&c.to_le_bytes());
                        }
                    }
                }
                (*r, b)
            })
            .collect();
        let from: Vec<usize> = self.recv.iter().map(|(r, _)| *r).collect();
        let got = self.timed(|| self.comm.exchange(out, &from));
        for ((_, list), b) in self.recv.iter().zip(got) {
            let mut words = b
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")));
            let mut next = || {
                DVec3::new(
                    words.next().expect("ghost data"),
                    words.next().expect("ghost data"),
                    words.next().expect("ghost data"),
                )
            };
            for &i in list {
                let i = i as usize;
                p.pos[i] = next();
                p.vel[i] = next();
                p.spin[i] = next();
            }
        }
    }

    /// `f` applied rank after rank, in rank order, to an accumulator that starts as `init` on
    /// rank 0, each rank continuing from the previous one's result: the value one sequential
    /// pass over the whole world gives, bit for bit, on every rank. Collective.
    pub fn chain<T: Serialize + DeserializeOwned>(&self, init: T, f: impl FnOnce(T) -> T) -> T {
        self.timed(|| chain_on(&*self.comm, init, f))
    }

    /// The sum of every rank's `x` (exact). Collective.
    pub fn sum_u64(&self, x: u64) -> u64 {
        let word = |b: &[u8]| u64::from_le_bytes(b[..8].try_into().expect("8 bytes"));
        let add = |a: Vec<u8>, b: Vec<u8>| (word(&a) + word(&b)).to_le_bytes().to_vec();
        word(&self.timed(|| self.comm.all_reduce(x.to_le_bytes().to_vec(), &add)))
    }

    /// The sums of every rank's `xs`, entry by entry (exact). Collective.
    pub fn sum_u64s(&self, xs: &[u64]) -> Vec<u64> {
        let add = |a: Vec<u8>, b: Vec<u8>| -> Vec<u8> {
            let (a, b): (Vec<u64>, Vec<u64>) = (decode(&a), decode(&b));
            encode(&a.iter().zip(&b).map(|(x, y)| x + y).collect::<Vec<u64>>())
        };
        decode(&self.timed(|| self.comm.all_reduce(encode(&xs.to_vec()), &add)))
    }
}

/// [`Part::chain`] on the ranks of `comm`. Collective.
pub(crate) fn chain_on<T: Serialize + DeserializeOwned>(
    comm: &dyn Comm,
    init: T,
    f: impl FnOnce(T) -> T,
) -> T {
    let (rank, size) = (comm.rank(), comm.size());
    let mut f = Some(f);
    let mut acc = if rank == 0 {
        Some((f.take().expect("once"))(init))
    } else {
        None
    };
    for r in 1..size {
        let send = if rank == r - 1 {
            vec![(r, encode(acc.as_ref().expect("this rank's value")))]
        } else {
            Vec::new()
        };
        let from = if rank == r { vec![r - 1] } else { Vec::new() };
        if let Some(b) = comm.exchange(send, &from).first() {
            let g = f.take().expect("once");
            acc = Some(g(decode(b)));
        }
    }
    // The last rank's value to every rank.
    let last = size - 1;
    let out = (0..size)
        .map(|_| {
            if rank == last {
                encode(acc.as_ref().expect("the last value"))
            } else {
                Vec::new()
            }
        })
        .collect();
    decode(&comm.all_to_all(out)[last])
}

/// Whether `mine` holds on any rank. Collective.
pub(crate) fn any_on(comm: &dyn Comm, mine: bool) -> bool {
    let or = |a: Vec<u8>, b: Vec<u8>| vec![a[0] | b[0]];
    comm.all_reduce(vec![mine as u8], &or)[0] == 1
}

/// The smallest of every rank's `lo` and the largest of their `hi` (exact). Collective.
pub(crate) fn min_max_on(comm: &dyn Comm, lo: f64, hi: f64) -> (f64, f64) {
    let words = |b: &[u8]| {
        (
            f64::from_le_bytes(b[..8].try_into().expect("8 bytes")),
            f64::from_le_bytes(b[8..16].try_into().expect("8 bytes")),
        )
    };
    let both = |(a, b): (f64, f64)| [a.to_le_bytes(), b.to_le_bytes()].concat();
    let merge = |x: Vec<u8>, y: Vec<u8>| {
        let (a, b) = (words(&x), words(&y));
        both((a.0.min(b.0), a.1.max(b.1)))
    };
    words(&comm.all_reduce(both((lo, hi)), &merge))
}
