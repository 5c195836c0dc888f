//! History carry-over across neighbour rebuilds: a pair keeps its history when it is listed again
//! under the same canonical key (i < j, or i = j with a positive image), whatever the renumbering
//! of particles and the re-chosen cell basis in between; a pair whose ends swap has its history
//! mirrored by the law ([`Law::mirror`]); a new pair starts fresh.

use super::Pair;
use crate::law::Law;
use glam::IVec3;
use rayon::slice::ParallelSliceMut;

/// The keys of the pairs listed before a rebuild, re-expressed after it: `inv` maps each old
/// particle index to its new one, `shift[p]` is the lattice vector by which particle p was
/// wrapped (x_new = x_old + H m), and `basis` the integer matrix of a reduced cell basis (rows:
/// new image components from the old). Sorted by key; each entry holds the new key, the old pair
/// index and whether the pair's ends swapped.
pub fn old_keys(
    pairs: &[Pair],
    basis: [[i32; 3]; 3],
    shift: &[IVec3],
    inv: &[u32],
) -> Vec<(Pair, usize, bool)> {
    let m = basis;
    let mut old: Vec<(Pair, usize, bool)> = pairs
        .iter()
        .enumerate()
        .map(|(idx, p)| {
            let k = carried_image(p, m, shift[p.i as usize], shift[p.j as usize]);
            let (a, b) = (inv[p.i as usize], inv[p.j as usize]);
            let swap = a > b || (a == b && !super::canonical_self_image(k));
            let (a, b, k) = if swap { (b, a, -k) } else { (a, b, k) };
            let key = Pair {
                i: a,
                j: b,
                k: [k.x as i8, k.y as i8, k.z as i8],
            };
            (key, idx, swap)
        })
        .collect();
    // Keys are unique: the order does not depend on the sort or the threads.
    old.par_sort_unstable_by_key(|o| o.0);
    old
}

/// The image of j seen from i of pair `p` after a rebuild that wrapped i by the lattice vector
/// `shift_i` and j by `shift_j` (x_new = x_old + H m) and re-chose the cell basis (`basis`, rows:
/// new image components from the old): k' = B k − m_j + m_i.
pub(crate) fn carried_image(
    p: &Pair,
    basis: [[i32; 3]; 3],
    shift_i: IVec3,
    shift_j: IVec3,
) -> IVec3 {
    let k = p.image();
    let r = |row: [i32; 3]| (row[0] * k.x + row[1] * k.y + row[2] * k.z) as i8;
    let k = Pair {
        k: [r(basis[0]), r(basis[1]), r(basis[2])],
        ..*p
    }
    .image();
    k - shift_j + shift_i
}

/// New histories for `new` pairs: the old history where the key matches (mirrored if the pair's
/// ends swapped), a fresh one elsewhere. The old histories are moved, not copied (`hist` is left
/// fresh), so that a rebuild never holds the records that histories allocate twice.
pub fn carry_over<L: Law>(
    law: &L,
    old: &[(Pair, usize, bool)],
    hist: &mut [L::History],
    new: &[Pair],
) -> Vec<L::History> {
    let mut out = Vec::with_capacity(new.len());
    let mut o = 0;
    for p in new {
        while o < old.len() && old[o].0 < *p {
            o += 1;
        }
        if o < old.len() && old[o].0 == *p {
            let mut h = std::mem::take(&mut hist[old[o].1]);
            if old[o].2 {
                law.mirror(&mut h);
            }
            out.push(h);
        } else {
            out.push(L::History::default());
        }
    }
    out
}
