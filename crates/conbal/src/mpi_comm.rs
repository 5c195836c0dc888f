//! The ranks of an MPI run (`cargo build --features mpi`, then `mpirun -np N conbal run ...`):
//! [`conbal_core::comm::Comm`] on MPI: the ghost exchange of every step as point-to-point
//! messages between neighbours only, the reductions of every step by recursive doubling
//! ([`conbal_core::comm::butterfly`]), the rebuild's and the outputs' traffic on MPI's collectives.

use conbal_core::comm::{butterfly, Comm};
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;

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
/// `None` when MPI cannot start. A panic on any rank of several then ends every rank
/// ([`abort`]): the others would otherwise wait for it forever in their next collective.
pub fn start() -> Option<(mpi::environment::Universe, MpiComm)> {
    let (universe, _) = mpi::initialize_with_threading(mpi::Threading::Funneled)?;
    let world = universe.world();
    if world.size() > 1 {
        let rank = world.rank();
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            default(info);
            eprintln!("conbal: rank {rank} failed");
            abort(101);
        }));
    }
    Some((universe, MpiComm { world }))
}

/// Ends every rank of the run now with exit code `code` (MPI_Abort): what a rank does when it
/// fails alone, so that no other rank waits for it.
pub fn abort(code: i32) -> ! {
    eprintln!("conbal: ending every rank (exit code {code})");
    SimpleCommunicator::world().abort(code)
}

/// Tag of the pieces of [`Comm::all_to_all`] and [`Comm::all_gather`].
const TAG_COLLECTIVE: i32 = 1;
/// Tag of the lengths and pieces of [`Comm::exchange`].
const TAG_EXCHANGE: i32 = 2;

/// Default largest piece of one MPI message (bytes, 64 MiB): counts in MPI are 32-bit, so a
/// transfer of any length (lengths are 64-bit here) goes in pieces of at most this.
const PIECE: usize = 64 << 20;

/// The largest piece of a message: [`PIECE`], or `CONBAL_MPI_PIECE` bytes when set (tests send
/// everything in small pieces to exercise the path).
fn piece() -> usize {
    static P: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *P.get_or_init(|| {
        std::env::var("CONBAL_MPI_PIECE")
            .ok()
            .and_then(|v| v.parse::<usize>().ok())
            .map_or(PIECE, |p| p.clamp(1, PIECE))
    })
}

impl MpiComm {
    /// Sends `out[r]` to every rank r (but this one) and receives `lengths[r]` bytes from each,
    /// in pieces of at most [`piece`] bytes, all sends posted at once (non-blocking); MPI keeps
    /// the pieces between two ranks in order. The entry of this rank is `mine`.
    fn transfer(&self, out: &[&[u8]], lengths: &[u64], mine: Vec<u8>) -> Vec<Vec<u8>> {
        let me = self.rank();
        let step = piece();
        let mut recv: Vec<Vec<u8>> = lengths
            .iter()
            .enumerate()
            .map(|(r, &l)| {
                if r == me {
                    Vec::new()
                } else {
                    vec![0u8; usize::try_from(l).expect("a message that fits in memory")]
                }
            })
            .collect();
        mpi::request::scope(|scope| {
            let mut sends = Vec::new();
            for (r, b) in out.iter().enumerate() {
                if r == me {
                    continue;
                }
                let dest = self.world.process_at_rank(r as i32);
                for chunk in b.chunks(step) {
                    sends.push(dest.immediate_send_with_tag(scope, chunk, TAG_COLLECTIVE));
                }
            }
            for (r, buf) in recv.iter_mut().enumerate() {
                if r == me {
                    continue;
                }
                let src = self.world.process_at_rank(r as i32);
                for chunk in buf.chunks_mut(step) {
                    src.receive_into_with_tag(chunk, TAG_COLLECTIVE);
                }
            }
            for q in sends {
                q.wait();
            }
        });
        recv[me] = mine;
        recv
    }
}

impl Comm for MpiComm {
    fn rank(&self) -> usize {
        self.world.rank() as usize
    }

    fn size(&self) -> usize {
        self.world.size() as usize
    }

    /// Lengths (64-bit) by MPI's all-to-all, then the buffers point to point in pieces: a
    /// gather of the whole state to one rank can exceed MPI's 32-bit counts.
    fn all_to_all(&self, mut out: Vec<Vec<u8>>) -> Vec<Vec<u8>> {
        let send_len: Vec<u64> = out.iter().map(|b| b.len() as u64).collect();
        let mut recv_len = vec![0u64; self.size()];
        self.world.all_to_all_into(&send_len[..], &mut recv_len[..]);
        let mine = std::mem::take(&mut out[self.rank()]);
        let views: Vec<&[u8]> = out.iter().map(|b| &b[..]).collect();
        self.transfer(&views, &recv_len, mine)
    }

    fn all_gather(&self, mine: &[u8]) -> Vec<Vec<u8>> {
        let mut lengths = vec![0u64; self.size()];
        self.world
            .all_gather_into(&(mine.len() as u64), &mut lengths[..]);
        let views = vec![mine; self.size()];
        self.transfer(&views, &lengths, mine.to_vec())
    }

    /// Point-to-point: to each neighbour its length (64-bit) and then its pieces, every send
    /// posted at once (non-blocking), then the receives in the same order. MPI keeps the
    /// messages between two ranks in order, and every rank makes its exchanges in the same
    /// order, so each receive gets the matching round's.
    fn exchange(&self, out: Vec<(usize, Vec<u8>)>, from: &[usize]) -> Vec<Vec<u8>> {
        let step = piece();
        let heads: Vec<[u8; 8]> = out
            .iter()
            .map(|(_, b)| (b.len() as u64).to_le_bytes())
            .collect();
        mpi::request::scope(|scope| {
            let mut sends = Vec::new();
            for ((r, b), head) in out.iter().zip(&heads) {
                let dest = self.world.process_at_rank(*r as i32);
                sends.push(dest.immediate_send_with_tag(scope, &head[..], TAG_EXCHANGE));
                for chunk in b.chunks(step) {
                    sends.push(dest.immediate_send_with_tag(scope, chunk, TAG_EXCHANGE));
                }
            }
            let got = from
                .iter()
                .map(|&r| {
                    let src = self.world.process_at_rank(r as i32);
                    let mut head = [0u8; 8];
                    src.receive_into_with_tag(&mut head[..], TAG_EXCHANGE);
                    let len = u64::from_le_bytes(head);
                    let mut buf =
                        vec![0u8; usize::try_from(len).expect("a message that fits in memory")];
                    for chunk in buf.chunks_mut(step) {
                        src.receive_into_with_tag(chunk, TAG_EXCHANGE);
                    }
                    buf
                })
                .collect();
            for q in sends {
                q.wait();
            }
            got
        })
    }

    fn all_reduce(&self, mine: Vec<u8>, merge: &dyn Fn(Vec<u8>, Vec<u8>) -> Vec<u8>) -> Vec<u8> {
        butterfly(self, mine, merge)
    }
}
