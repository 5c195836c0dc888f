//! How the ranks of a run spread over several processes talk ([`Comm`]): a handful of collective
//! operations on byte buffers. The MPI build implements it on MPI (crate `conbal`, feature
//! `mpi`); [`Threads`] implements it between threads of one process, so that the decomposition is
//! tested without MPI.

use std::sync::{Arc, Barrier, Mutex};

/// The collective operations a decomposed run needs. Every rank calls each operation in the same
/// order (they are collective); buffers are opaque bytes.
pub trait Comm: Send + Sync {
    /// This rank, from 0.
    fn rank(&self) -> usize;
    /// Number of ranks.
    fn size(&self) -> usize;
    /// Sends `out[r]` to rank r (every rank, empty buffers included); returns what each rank sent
    /// to this one, in rank order.
    fn all_to_all(&self, out: Vec<Vec<u8>>) -> Vec<Vec<u8>>;
    /// Every rank's `mine`, in rank order, on every rank.
    fn all_gather(&self, mine: &[u8]) -> Vec<Vec<u8>> {
        self.all_to_all(vec![mine.to_vec(); self.size()])
    }
    /// Sends each `(rank, bytes)` of `out` to its rank and receives one buffer from each rank of
    /// `from` (in that order): a neighbour exchange, where both sides know who talks to whom.
    fn exchange(&self, out: Vec<(usize, Vec<u8>)>, from: &[usize]) -> Vec<Vec<u8>> {
        let mut all = vec![Vec::new(); self.size()];
        for (r, b) in out {
            all[r] = b;
        }
        let mut got = self.all_to_all(all);
        from.iter().map(|&r| std::mem::take(&mut got[r])).collect()
    }
    /// Every rank's `mine` combined by `merge` (associative and commutative on what it is
    /// given), on every rank. The default gathers every rank's bytes and merges them in rank
    /// order; [`butterfly`] needs ⌈log2 size⌉ neighbour exchanges instead.
    fn all_reduce(&self, mine: Vec<u8>, merge: &dyn Fn(Vec<u8>, Vec<u8>) -> Vec<u8>) -> Vec<u8> {
        self.all_gather(&mine)
            .into_iter()
            .reduce(merge)
            .unwrap_or_default()
    }
}

/// [`Comm::all_reduce`] by recursive doubling over [`Comm::exchange`]: in round s each of the
/// first 2^m ranks (2^m ≤ size) swaps its value with rank r XOR 2^s and merges; the ranks past
/// 2^m hand theirs to rank r − 2^m first and get the result back last. ⌈log2 size⌉ + 2 rounds of
/// one message each, whatever the number of ranks.
pub fn butterfly(
    c: &dyn Comm,
    mine: Vec<u8>,
    merge: &dyn Fn(Vec<u8>, Vec<u8>) -> Vec<u8>,
) -> Vec<u8> {
    let (rank, size) = (c.rank(), c.size());
    let pow = 1usize << (usize::BITS - 1 - size.leading_zeros());
    let extra = size - pow;
    let mut v = mine;
    // Every rank calls exchange in every round (empty where it has nothing to do): a Comm whose
    // exchange is collective, as the default one is, needs it.
    let rounds = pow.trailing_zeros();
    // Ranks past the power of two fold into a partner below it, wait, and get the result.
    if rank >= pow {
        c.exchange(vec![(rank - pow, v)], &[]);
        for _ in 0..rounds {
            c.exchange(Vec::new(), &[]);
        }
        return c
            .exchange(Vec::new(), &[rank - pow])
            .pop()
            .expect("one buffer from the partner");
    }
    if extra > 0 {
        let from: Vec<usize> = (rank < extra).then_some(rank + pow).into_iter().collect();
        if let Some(b) = c.exchange(Vec::new(), &from).pop() {
            v = merge(v, b);
        }
    }
    let mut s = 1;
    while s < pow {
        let peer = rank ^ s;
        let got = c
            .exchange(vec![(peer, v.clone())], &[peer])
            .pop()
            .expect("one buffer from the peer");
        // The lower rank's value first: both peers merge the same two values in the same order.
        v = if rank < peer {
            merge(v, got)
        } else {
            merge(got, v)
        };
        s *= 2;
    }
    if rank < extra {
        c.exchange(vec![(rank + pow, v.clone())], &[]);
    } else if extra > 0 {
        c.exchange(Vec::new(), &[]);
    }
    v
}

/// Ranks as threads of one process (tests and checks): [`Threads::run`] runs a closure on each.
pub struct Threads {
    rank: usize,
    board: Arc<Board>,
}

/// What the threads of a [`Threads`] group share: one outbox per rank and a barrier.
struct Board {
    size: usize,
    boxes: Mutex<Vec<Vec<Vec<u8>>>>,
    barrier: Barrier,
}

impl Threads {
    /// Runs `f` on `size` ranks, each on its own thread with its own [`Comm`], and returns
    /// their results in rank order.
    pub fn run<T: Send>(size: usize, f: impl Fn(Arc<dyn Comm>) -> T + Sync) -> Vec<T> {
        let board = Arc::new(Board {
            size,
            boxes: Mutex::new(vec![Vec::new(); size]),
            barrier: Barrier::new(size),
        });
        std::thread::scope(|s| {
            let handles: Vec<_> = (0..size)
                .map(|rank| {
                    let comm: Arc<dyn Comm> = Arc::new(Threads {
                        rank,
                        board: board.clone(),
                    });
                    let f = &f;
                    s.spawn(move || f(comm))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("a rank thread panicked"))
                .collect()
        })
    }
}

impl Comm for Threads {
    fn rank(&self) -> usize {
        self.rank
    }

    fn size(&self) -> usize {
        self.board.size
    }

    fn all_to_all(&self, out: Vec<Vec<u8>>) -> Vec<Vec<u8>> {
        let b = &self.board;
        assert_eq!(out.len(), b.size, "all_to_all needs one buffer per rank");
        b.boxes.lock().expect("board")[self.rank] = out;
        b.barrier.wait();
        let got = {
            let mut boxes = b.boxes.lock().expect("board");
            (0..b.size)
                .map(|r| std::mem::take(&mut boxes[r][self.rank]))
                .collect()
        };
        // Nobody writes the next round's outbox before every rank has taken this round's.
        b.barrier.wait();
        got
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn threads_deliver_to_the_right_rank() {
        let out = Threads::run(4, |c| {
            let me = c.rank() as u8;
            let got = c.all_to_all((0..4u8).map(|r| vec![me, r]).collect());
            let gathered = c.all_gather(&[me * 10]);
            let next = (c.rank() + 1) % 4;
            let prev = (c.rank() + 3) % 4;
            let ring = c.exchange(vec![(next, vec![me])], &[prev]);
            (got, gathered, ring)
        });
        for (r, (got, gathered, ring)) in out.into_iter().enumerate() {
            let r8 = r as u8;
            assert_eq!(got, (0..4u8).map(|s| vec![s, r8]).collect::<Vec<_>>());
            assert_eq!(gathered, vec![vec![0], vec![10], vec![20], vec![30]]);
            assert_eq!(ring, vec![vec![((r + 3) % 4) as u8]]);
        }
    }

    #[test]
    fn butterfly_merges_every_rank_once_on_every_rank() {
        // Merging sorted lists of ranks: every rank must see each rank exactly once.
        let merge = |a: Vec<u8>, b: Vec<u8>| {
            let mut v = a;
            v.extend(b);
            v.sort_unstable();
            v
        };
        for size in 1..=7 {
            let out = Threads::run(size, |c| {
                let fast = butterfly(&*c, vec![c.rank() as u8], &merge);
                let slow = c.all_reduce(vec![c.rank() as u8], &merge);
                (fast, slow)
            });
            let all: Vec<u8> = (0..size as u8).collect();
            for (fast, slow) in out {
                assert_eq!(fast, all, "{size} ranks");
                assert_eq!(slow, all, "{size} ranks");
            }
        }
    }
}
