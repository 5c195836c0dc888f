//! Outputs of a world spread over ranks without gathering it: each rank's share travels to
//! rank 0 in pieces of bounded size, rank after rank ([`Part::stream`]), and sums that one
//! process takes in one pass over the world are continued from rank to rank in the same order
//! ([`Part::chain`]), so that every file has the bytes one process writes.

use super::Part;
use crate::law::with_law;
use crate::ranks::{decode, encode};
use crate::state::World;
use serde::Serialize;
use std::io::{self, Write};
use std::ops::Range;

/// Largest piece a rank sends to rank 0 at a time (bytes, about): what rank 0 holds of another
/// rank's share at once.
pub const PIECE_BYTES: usize = 4 << 20;

/// A writer that only counts: the size of an encoding without making it.
struct Count(usize);

impl Write for Count {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.0 += buf.len();
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// The size of the postcard encoding of `v` (bytes).
fn encoded_len<T: Serialize + ?Sized>(v: &T) -> usize {
    let mut c = Count(0);
    postcard::to_io(v, &mut c).expect("counting does not fail");
    c.0
}

/// Cuts `n` items into consecutive ranges of about `budget` bytes, `size(k)` the size of item k.
pub fn pieces(n: usize, budget: usize, size: impl Fn(usize) -> usize) -> Vec<Range<usize>> {
    let mut out = Vec::new();
    let (mut start, mut bytes) = (0, 0);
    for k in 0..n {
        bytes += size(k);
        if bytes >= budget {
            out.push(start..k + 1);
            start = k + 1;
            bytes = 0;
        }
    }
    if start < n {
        out.push(start..n);
    }
    out
}

/// Pieces of `n` items of `each` bytes.
pub fn even_pieces(n: usize, each: usize) -> Vec<Range<usize>> {
    let per = (PIECE_BYTES / each.max(1)).max(1);
    (0..n.div_ceil(per))
        .map(|k| k * per..((k + 1) * per).min(n))
        .collect()
}

/// What rank 0 does with the pieces: writes them, keeping the first error (the other ranks'
/// pieces are still taken, so that no rank waits for a rank that gave up).
struct Sink<'a, W: Write + ?Sized> {
    out: Option<&'a mut W>,
    error: Option<io::Error>,
}

impl<W: Write + ?Sized> Sink<'_, W> {
    fn take(&mut self, bytes: &[u8]) {
        if self.error.is_some() {
            return;
        }
        if let Some(w) = self.out.as_deref_mut() {
            if let Err(e) = w.write_all(bytes) {
                self.error = Some(e);
            }
        }
    }
}

impl Part {
    /// Sends this rank's items to rank 0, rank after rank: `pieces` are the ranges of items in
    /// each piece, `fill(range, buf)` appends a piece's bytes to `buf`; on rank 0, `out` gets
    /// every rank's pieces in rank order (pass `None` on the other ranks). Rank 0 holds one
    /// piece of another rank at a time. Returns rank 0's first write error there. Collective.
    pub fn stream<W: Write + ?Sized>(
        &self,
        pieces: &[Range<usize>],
        fill: impl Fn(Range<usize>, &mut Vec<u8>),
        out: Option<&mut W>,
    ) -> io::Result<()> {
        let comm = &self.comm;
        let rank = comm.rank();
        let counts: Vec<u64> = comm
            .all_gather(&(pieces.len() as u64).to_le_bytes())
            .iter()
            .map(|b| u64::from_le_bytes(b[..8].try_into().expect("8 bytes")))
            .collect();
        let mut sink = Sink { out, error: None };
        let mut buf = Vec::new();
        let mut own = pieces.iter().cloned();
        for (r, &count) in counts.iter().enumerate() {
            for _ in 0..count {
                // Rank 0's own pieces need no message (and no rank takes part in one).
                if r == 0 {
                    if rank == 0 {
                        buf.clear();
                        fill(own.next().expect("a piece of this rank"), &mut buf);
                        sink.take(&buf);
                    }
                    continue;
                }
                let (send, from) = if rank == r {
                    buf.clear();
                    fill(own.next().expect("a piece of this rank"), &mut buf);
                    (vec![(0, std::mem::take(&mut buf))], Vec::new())
                } else if rank == 0 {
                    (Vec::new(), vec![r])
                } else {
                    (Vec::new(), Vec::new())
                };
                let got = self.timed(|| comm.exchange(send, &from));
                if let Some(b) = got.first() {
                    sink.take(b);
                }
            }
        }
        match sink.error {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// The pairs whose first particle this rank owns (each pair of the whole list is one such
    /// pair on exactly one rank), by index in the part's list, in order.
    pub fn own_pairs<'a>(&'a self, w: &'a World) -> impl Iterator<Item = usize> + 'a {
        w.nb.pairs
            .iter()
            .enumerate()
            .filter(|(_, p)| self.own.contains(&(p.i as usize)))
            .map(|(q, _)| q)
    }
}

/// Appends the postcard encoding of `v` to `buf`.
pub fn append<T: Serialize + ?Sized>(buf: &mut Vec<u8>, v: &T) {
    *buf = postcard::to_extend(v, std::mem::take(buf)).expect("encoding to memory does not fail");
}

/// This rank's items `0..n` as `fill` encodes them (`each`: about the bytes of one), into
/// `out`: in one process straight through a piece buffer; for a part, every rank's items in rank
/// order into rank 0's `out` ([`Part::stream`], collective).
pub fn emit<W: Write + ?Sized>(
    w: &World,
    n: usize,
    each: usize,
    fill: impl Fn(Range<usize>, &mut Vec<u8>),
    out: Option<&mut W>,
) -> io::Result<()> {
    let pieces = even_pieces(n, each);
    match w.ranks.part() {
        Some(part) => part.stream(&pieces, fill, out),
        None => {
            let Some(out) = out else { return Ok(()) };
            let mut buf = Vec::new();
            for r in pieces {
                buf.clear();
                fill(r, &mut buf);
                out.write_all(&buf)?;
            }
            Ok(())
        }
    }
}

/// The packing CSV of [`crate::packing::write_csv`] (particles in label order) of the world
/// `w` into `out`: for a part, collective: the labels are dealt to the ranks in consecutive
/// ranges, each rank sorts its own, and the lines travel to rank 0's `out` in rank order.
pub fn write_packing_csv<W: Write + ?Sized>(w: &World, out: Option<&mut W>) -> io::Result<()> {
    let Some(part) = w.ranks.part() else {
        return match out {
            Some(o) => {
                let mut b = io::BufWriter::with_capacity(1 << 20, o);
                crate::packing::write_csv(&w.cell, &w.particles, &mut b)?;
                b.flush()
            }
            None => Ok(()),
        };
    };
    let mut out = out.map(|o| Keep {
        inner: o,
        error: None,
    });
    if let Some(o) = out.as_mut() {
        crate::packing::write_csv_head(&w.cell, o)?;
    }
    let (size, n) = (part.ranks(), part.total);
    let p = &w.particles;
    let mut deal: Vec<Vec<(u32, glam::DVec3, f64)>> = (0..size).map(|_| Vec::new()).collect();
    for i in part.own.clone() {
        let r = ((p.id[i] as u128 * size as u128) / n.max(1) as u128) as usize;
        deal[r.min(size - 1)].push((p.id[i], p.pos[i], p.radius[i]));
    }
    let got = part.timed(|| part.comm.all_to_all(deal.iter().map(encode).collect()));
    drop(deal);
    let mut mine: Vec<(u32, glam::DVec3, f64)> = got
        .iter()
        .flat_map(|b| decode::<Vec<(u32, glam::DVec3, f64)>>(b))
        .collect();
    drop(got);
    mine.sort_unstable_by_key(|e| e.0);
    part.stream(
        &even_pieces(mine.len(), 80),
        |r, buf| {
            for (_, x, rad) in &mine[r] {
                writeln!(buf, "{},{},{},{}", x.x, x.y, x.z, rad).expect("to memory");
            }
        },
        out.as_mut(),
    )?;
    match out.and_then(|k| k.error) {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// The postcard length prefix of a sequence of `n` items.
fn seq_len(n: u64) -> Vec<u8> {
    encode(&(n as usize))
}

/// Writes the postcard encoding of the whole world of the part `w` — the bytes
/// `postcard::to_io(&whole_world)` gives, particles in the global order, pairs with their
/// global ends — into `out` on rank 0 (`None` on the others), streamed from the ranks in pieces
/// of [`PIECE_BYTES`]: no rank holds more than its part and one piece. Collective.
pub fn encode_world<W: Write + ?Sized>(w: &World, out: Option<&mut W>) -> io::Result<()> {
    // Rank 0 keeps going through a failed write (keeping its error), so that every rank takes
    // part in every piece.
    let mut keeper = out.map(|o| Keep {
        inner: o,
        error: None,
    });
    encode_parts(w, keeper.as_mut())?;
    match keeper.and_then(|k| k.error) {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// A writer that keeps its first error and takes (drops) everything after it.
struct Keep<'a, W: Write + ?Sized> {
    inner: &'a mut W,
    error: Option<io::Error>,
}

impl<W: Write + ?Sized> Write for Keep<'_, W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.error.is_none() {
            if let Err(e) = self.inner.write_all(buf) {
                self.error = Some(e);
            }
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        if self.error.is_none() {
            if let Err(e) = self.inner.flush() {
                self.error = Some(e);
            }
        }
        Ok(())
    }
}

fn encode_parts<W: Write + ?Sized>(w: &World, mut out: Option<&mut W>) -> io::Result<()> {
    let part = w.ranks.part().expect("a part of a world");
    let total = part.total;
    let own = part.own.clone();
    let base = own.start;
    let n_own = own.len();
    let own_pairs: Vec<usize> = part.own_pairs(w).collect();
    let pair_total: u64 = part.sum_u64(own_pairs.len() as u64);
    // The fields of `World` in their declared order (a test checks the bytes against postcard's
    // encoding of the gathered world).
    macro_rules! put {
        ($v:expr) => {
            if let Some(o) = out.as_deref_mut() {
                o.write_all(&encode($v))?;
            }
        };
    }
    macro_rules! raw {
        ($b:expr) => {
            if let Some(o) = out.as_deref_mut() {
                o.write_all(&$b)?;
            }
        };
    }
    macro_rules! per_particle {
        ($arr:expr, $each:expr) => {{
            raw!(seq_len(total));
            let a = &$arr;
            part.stream(
                &even_pieces(n_own, $each),
                |r, buf| {
                    for i in r {
                        append(buf, &a[base + i]);
                    }
                },
                out.as_deref_mut(),
            )?;
        }};
    }
    put!(&w.params);
    put!(&w.cell);
    let p = &w.particles;
    per_particle!(p.pos, 24);
    per_particle!(p.vel, 24);
    per_particle!(p.spin, 24);
    per_particle!(p.radius, 8);
    per_particle!(p.id, 5);
    // The law: its variant and parameters as postcard writes them with no histories (the
    // empty sequence's length, the last byte, left out), then the histories of the own pairs.
    let mut head = encode(&crate::law::ContactLaw::new(w.law.spec()));
    head.pop();
    raw!(head);
    raw!(seq_len(pair_total));
    with_law!(&w.law, |_l, hist| {
        let sizes = |k: usize| encoded_len(&hist[own_pairs[k]]);
        part.stream(
            &pieces(own_pairs.len(), PIECE_BYTES, sizes),
            |r, buf| {
                for k in r {
                    append(buf, &hist[own_pairs[k]]);
                }
            },
            out.as_deref_mut(),
        )?;
    });
    raw!(seq_len(pair_total));
    let global = |q: usize| {
        let pr = w.nb.pairs[q];
        crate::contact::Pair {
            i: part.global[pr.i as usize] as u32,
            j: part.global[pr.j as usize] as u32,
            k: pr.k,
        }
    };
    part.stream(
        &even_pieces(own_pairs.len(), 13),
        |r, buf| {
            for k in r {
                append(buf, &global(own_pairs[k]));
            }
        },
        out.as_deref_mut(),
    )?;
    per_particle!(w.nb.disp, 24);
    put!(&w.nb.h_ref);
    put!(&w.nb.pending);
    put!(&w.nb.rebuilds);
    put!(&w.control);
    put!(&w.servo);
    put!(&w.step);
    put!(&w.time);
    put!(&w.dt);
    put!(&w.dt_prev);
    put!(&w.strain);
    put!(&w.energy);
    put!(&w.measures);
    Ok(())
}
