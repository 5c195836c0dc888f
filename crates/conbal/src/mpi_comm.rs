//! The ranks of an MPI run (`cargo build --features mpi`, then `mpirun -np N conbal run ...`):
//! [`conbal_core::comm::Comm`] on MPI: the ghost exchange of every step as point-to-point
//! messages between neighbours only, the reductions of every step by recursive doubling
//! ([`conbal_core::comm::butterfly`]), the rebuild's and the outputs' traffic on MPI's collectives.

use conbal_core::comm::{butterfly, Comm};
use mpi::datatype::{Partition, PartitionMut};
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use mpi::Count;

/// MPI's world communicator as a [`Comm`].
pub struct MpiComm {
    world: SimpleCommunicator,
}

// SAFETY: conbal calls the communicator from the thread that initialised MPI only (the step
// pipeline's reductions and exchanges run on the main thread; rayon's workers never call it), as
// MPI's `Funneled` threading level asks; `Send`/`Sync` only let the handle live in the world's
// shared part.
#[allow(unsafe_code)]
unsafe impl Send for MpiComm {}
#[allow(unsafe_code)]
unsafe impl Sync for MpiComm {}

/// Starts MPI: the universe (MPI ends when it is dropped) and this process's communicator.
/// `None` when MPI cannot start.
pub fn start() -> Option<(mpi::environment::Universe, MpiComm)> {
    let (universe, _) = mpi::initialize_with_threading(mpi::Threading::Funneled)?;
    let world = universe.world();
    Some((universe, MpiComm { world }))
}

fn count(n: usize) -> Count {
    Count::try_from(n).expect("a message under 2 GiB (MPI counts are 32-bit)")
}

fn displacements(counts: &[Count]) -> Vec<Count> {
    counts
        .iter()
        .scan(0, |at, &c| {
            let d = *at;
            *at += c;
            Some(d)
        })
        .collect()
}

fn split(buf: Vec<u8>, counts: &[Count]) -> Vec<Vec<u8>> {
    let mut out = Vec::with_capacity(counts.len());
    let mut at = 0usize;
    for &c in counts {
        let c = c as usize;
        out.push(buf[at..at + c].to_vec());
        at += c;
    }
    out
}

impl Comm for MpiComm {
    fn rank(&self) -> usize {
        self.world.rank() as usize
    }

    fn size(&self) -> usize {
        self.world.size() as usize
    }

    fn all_to_all(&self, out: Vec<Vec<u8>>) -> Vec<Vec<u8>> {
        let send_counts: Vec<Count> = out.iter().map(|b| count(b.len())).collect();
        let mut recv_counts = vec![0 as Count; self.size()];
        self.world
            .all_to_all_into(&send_counts[..], &mut recv_counts[..]);
        // One byte more than the counts in each buffer: two empty buffers would share Rust's
        // dangling pointer, which MPI takes for an aliased send and receive buffer.
        let mut send: Vec<u8> = out.concat();
        send.push(0);
        let mut recv = vec![0u8; recv_counts.iter().map(|&c| c as usize).sum::<usize>() + 1];
        let sd = displacements(&send_counts);
        let rd = displacements(&recv_counts);
        {
            let s = Partition::new(&send[..], &send_counts[..], &sd[..]);
            let mut r = PartitionMut::new(&mut recv[..], &recv_counts[..], &rd[..]);
            self.world.all_to_all_varcount_into(&s, &mut r);
        }
        split(recv, &recv_counts)
    }

    fn all_gather(&self, mine: &[u8]) -> Vec<Vec<u8>> {
        let mut counts = vec![0 as Count; self.size()];
        self.world
            .all_gather_into(&count(mine.len()), &mut counts[..]);
        let mut recv = vec![0u8; counts.iter().map(|&c| c as usize).sum::<usize>() + 1];
        let d = displacements(&counts);
        let mut send = mine.to_vec();
        send.push(0);
        {
            let mut r = PartitionMut::new(&mut recv[..], &counts[..], &d[..]);
            self.world
                .all_gather_varcount_into(&send[..mine.len()], &mut r);
        }
        split(recv, &counts)
    }

    /// Point-to-point: every send posted at once (non-blocking), then one receive per
    /// neighbour, sized by a probe. MPI keeps the messages between two ranks in order, and every
    /// rank makes its exchanges in the same order, so each receive gets the matching round's.
    fn exchange(&self, out: Vec<(usize, Vec<u8>)>, from: &[usize]) -> Vec<Vec<u8>> {
        mpi::request::scope(|scope| {
            let sends: Vec<_> = out
                .iter()
                .map(|(r, b)| {
                    self.world
                        .process_at_rank(*r as i32)
                        .immediate_send(scope, &b[..])
                })
                .collect();
            let got = from
                .iter()
                .map(|&r| self.world.process_at_rank(r as i32).receive_vec::<u8>().0)
                .collect();
            for s in sends {
                s.wait();
            }
            got
        })
    }

    fn all_reduce(&self, mine: Vec<u8>, merge: &dyn Fn(Vec<u8>, Vec<u8>) -> Vec<u8>) -> Vec<u8> {
        butterfly(self, mine, merge)
    }
}
