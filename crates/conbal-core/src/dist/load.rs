//! A saved world read on the ranks in pieces: every rank reads the stream of the whole world's
//! encoding (a checkpoint's, as [`super::stream::encode_world`] or postcard writes it) and keeps
//! only its stretch of particles, cut by count, and the pairs with an end in it; the ghosts come
//! from their owners ([`super::assemble::assemble`]). No rank holds more than its part.

use super::assemble::{assemble, count_cut};
use super::Body;
use crate::comm::Comm;
use crate::contact::{Neighbours, Pair};
use crate::law::{with_law, ContactLaw};
use crate::state::{Params, Particles, Whole, World};
use glam::DVec3;
use serde::de::DeserializeOwned;
use std::io::{self, Read};
use std::ops::Range;
use std::sync::Arc;

/// Room for the longest value decoded at once (bytes): zeroed pages the system maps only when
/// they are written.
const SCRATCH: usize = 1 << 20;

/// A postcard stream read value by value.
pub struct Stream<R> {
    inner: R,
    scratch: Vec<u8>,
}

fn bad(what: &str, e: impl std::fmt::Display) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, format!("{what}: {e}"))
}

impl<R: Read> Stream<R> {
    /// Reads values from `inner` (give it a buffered reader).
    pub fn new(inner: R) -> Stream<R> {
        Stream::with_scratch(inner, SCRATCH)
    }

    /// Reads values from `inner`, none longer than `scratch` bytes (strings are decoded there).
    pub fn with_scratch(inner: R, scratch: usize) -> Stream<R> {
        Stream {
            inner,
            scratch: vec![0u8; scratch],
        }
    }

    /// The next value.
    pub fn value<T: DeserializeOwned>(&mut self, what: &str) -> io::Result<T> {
        let r = &mut self.inner;
        let (v, _) =
            postcard::from_io::<T, _>((r, &mut self.scratch[..])).map_err(|e| bad(what, e))?;
        Ok(v)
    }

    /// The next unsigned varint (a sequence's length).
    pub fn varint(&mut self, what: &str) -> io::Result<u64> {
        let mut v = 0u64;
        for shift in (0..70).step_by(7) {
            let mut b = [0u8; 1];
            self.inner.read_exact(&mut b)?;
            v |= u64::from(b[0] & 0x7f) << shift;
            if b[0] & 0x80 == 0 {
                return Ok(v);
            }
        }
        Err(bad(what, "a length longer than 64 bits"))
    }

    fn f64(&mut self) -> io::Result<f64> {
        let mut b = [0u8; 8];
        self.inner.read_exact(&mut b)?;
        Ok(f64::from_le_bytes(b))
    }

    fn vec3(&mut self) -> io::Result<DVec3> {
        Ok(DVec3::new(self.f64()?, self.f64()?, self.f64()?))
    }

    /// A sequence of `n` items read by `item`, those whose index is in `keep` kept.
    fn seq<T>(
        &mut self,
        n: u64,
        keep: Range<u64>,
        mut item: impl FnMut(&mut Self) -> io::Result<T>,
    ) -> io::Result<Vec<T>> {
        let mut out = Vec::with_capacity((keep.end - keep.start) as usize);
        for k in 0..n {
            let v = item(self)?;
            if keep.contains(&k) {
                out.push(v);
            }
        }
        Ok(out)
    }

    /// The inner reader.
    pub fn into_inner(self) -> R {
        self.inner
    }
}

/// What the first pass keeps of the particles: this rank's stretch of each per-particle array.
struct Own {
    pos: Vec<DVec3>,
    vel: Vec<DVec3>,
    spin: Vec<DVec3>,
    radius: Vec<f64>,
    id: Vec<u32>,
    mass: Vec<f64>,
    inertia: Vec<f64>,
}

/// Reads the world encoded in `open()`'s stream (positioned at the world) on the ranks of
/// `comm`: each rank its part (module docs). Two passes over the stream (the histories come
/// before the pairs that say which are kept); returns the part and the stream of the first pass
/// just after the world. Collective.
pub fn read_part<R: Read>(
    open: impl Fn() -> io::Result<R>,
    comm: Arc<dyn Comm>,
) -> io::Result<(World, Stream<R>)> {
    let (rank, size) = (comm.rank(), comm.size());
    let mut s = Stream::new(open()?);
    let params: Params = s.value("the parameters")?;
    let cell: crate::state::Cell = s.value("the cell")?;
    let n = s.varint("the particle count")?;
    let cut = count_cut(n, size);
    let r = cut.range(rank);
    let mine = r.start as u64..r.end as u64;
    let vecs = |s: &mut Stream<R>, what: &str| -> io::Result<Vec<DVec3>> {
        let len = s.varint(what)?;
        if len != n {
            return Err(bad(what, format!("{len} entries for {n} particles")));
        }
        s.seq(len, mine.clone(), |s| s.vec3())
    };
    let pos = s.seq(n, mine.clone(), |s| s.vec3())?;
    let vel = vecs(&mut s, "velocities")?;
    let spin = vecs(&mut s, "spins")?;
    let reals = |s: &mut Stream<R>, what: &str| -> io::Result<Vec<f64>> {
        let len = s.varint(what)?;
        if len != n {
            return Err(bad(what, format!("{len} entries for {n} particles")));
        }
        s.seq(len, mine.clone(), |s| s.f64())
    };
    let radius = reals(&mut s, "radii")?;
    let len = s.varint("labels")?;
    if len != n {
        return Err(bad("labels", format!("{len} entries for {n} particles")));
    }
    let id = s.seq(len, mine.clone(), |s| {
        let v = s.varint("a label")?;
        u32::try_from(v).map_err(|_| bad("a label", v))
    })?;
    let rho = params.material.density * params.dynamics.density_scaling;
    let (mass, inertia) = crate::state::bodies_of(&radius, rho);
    let own = Own {
        pos,
        vel,
        spin,
        radius,
        id,
        mass,
        inertia,
    };
    // The law: its variant and parameters, then the histories (skipped in this pass).
    let variant = s.varint("the law")?;
    let mut law = law_head(&mut s, variant)?;
    let pairs_n = with_law!(&law, |_l, hist| skip_histories(&mut s, hist)?);
    let len = s.varint("the pairs")?;
    if len != pairs_n {
        return Err(bad(
            "the pairs",
            format!("{len} pairs for {pairs_n} histories"),
        ));
    }
    let mut kept: Vec<u64> = Vec::new();
    let mut pairs: Vec<Pair> = Vec::new();
    for q in 0..len {
        let p: Pair = s.value("a pair")?;
        if p.i as u64 >= n || p.j as u64 >= n {
            return Err(bad(
                "a pair",
                format!("ends {} and {} of {n} particles", p.i, p.j),
            ));
        }
        if mine.contains(&(p.i as u64)) || mine.contains(&(p.j as u64)) {
            kept.push(q);
            pairs.push(p);
        }
    }
    let disp = vecs(&mut s, "displacements")?;
    let h_ref = s.value("the list's cell")?;
    let pending = s.value("the list's state")?;
    let rebuilds = s.value("the rebuild count")?;
    let mut shell = World {
        cell,
        particles: Particles::default(),
        mass: Vec::new(),
        inertia: Vec::new(),
        params,
        law: ContactLaw::new(law.spec()),
        nb: Neighbours {
            pairs: Vec::new(),
            disp: Vec::new(),
            h_ref,
            pending,
            rebuilds,
        },
        control: s.value("the control")?,
        servo: s.value("the servo")?,
        step: s.value("the step")?,
        time: s.value("the time")?,
        dt: s.value("the time step")?,
        dt_prev: s.value("the previous time step")?,
        strain: s.value("the strain")?,
        energy: s.value("the energy")?,
        measures: s.value("the measures")?,
        ranks: Default::default(),
    };
    // Second pass: the histories of the kept pairs.
    let mut again = Stream::new(open()?);
    skip_to_histories(&mut again, n)?;
    with_law!(&mut law, |_l, hist| {
        *hist = keep_histories(&mut again, pairs_n, &kept)?;
    });
    drop(again);
    shell.law = law;
    let bodies: Vec<Body> = (0..own.pos.len())
        .map(|k| Body {
            g: mine.start + k as u64,
            pos: own.pos[k],
            vel: own.vel[k],
            spin: own.spin[k],
            disp: disp[k],
            radius: own.radius[k],
            mass: own.mass[k],
            inertia: own.inertia[k],
            id: own.id[k],
        })
        .collect();
    drop(own);
    let whole = whole_by_label(&*comm, &bodies, n)?;
    Ok((assemble(shell, &cut, comm, bodies, pairs, whole), s))
}

/// The law's variant `variant` and its parameters, with no histories.
fn law_head<R: Read>(s: &mut Stream<R>, variant: u64) -> io::Result<ContactLaw> {
    Ok(match variant {
        0 => ContactLaw::Spring {
            law: s.value("the law")?,
            hist: Vec::new(),
        },
        1 => ContactLaw::Md {
            law: s.value("the law")?,
            hist: Vec::new(),
        },
        2 => ContactLaw::SpringRolling {
            law: s.value("the law")?,
            hist: Vec::new(),
        },
        3 => ContactLaw::MdRolling {
            law: s.value("the law")?,
            hist: Vec::new(),
        },
        v => return Err(bad("the law", format!("variant {v}"))),
    })
}

/// Reads past the histories (of the type of `_of`'s); their count.
fn skip_histories<R: Read, H: DeserializeOwned>(s: &mut Stream<R>, _of: &[H]) -> io::Result<u64> {
    let n = s.varint("the histories")?;
    for _ in 0..n {
        let _: H = s.value("a history")?;
    }
    Ok(n)
}

/// The histories of the pairs `kept` (ascending indices) of `n`.
fn keep_histories<R: Read, H: DeserializeOwned>(
    s: &mut Stream<R>,
    n: u64,
    kept: &[u64],
) -> io::Result<Vec<H>> {
    let len = s.varint("the histories")?;
    if len != n {
        return Err(bad(
            "the histories",
            format!("{len} in the second pass, {n} in the first"),
        ));
    }
    let mut out = Vec::with_capacity(kept.len());
    let mut next = kept.iter().peekable();
    for q in 0..len {
        let h: H = s.value("a history")?;
        if next.peek() == Some(&&q) {
            out.push(h);
            next.next();
        }
        if next.peek().is_none() {
            break;
        }
    }
    Ok(out)
}

/// Reads past everything before the histories of a world of `n` particles: the
/// parameters, the cell, the particle arrays and the law's parameters.
fn skip_to_histories<R: Read>(s: &mut Stream<R>, n: u64) -> io::Result<()> {
    let _: Params = s.value("the parameters")?;
    let _: crate::state::Cell = s.value("the cell")?;
    for _ in 0..3 {
        s.varint("a particle array")?;
        s.seq(n, 0..0, |s| s.vec3())?;
    }
    s.varint("radii")?;
    s.seq(n, 0..0, |s| s.f64())?;
    s.varint("labels")?;
    s.seq(n, 0..0, |s| s.varint("a label"))?;
    let variant = s.varint("the law")?;
    law_head(s, variant)?;
    Ok(())
}

/// The whole world's sums ([`World::whole`]) from the ranks' bodies: the labels are dealt into
/// consecutive ranges, one per rank, each sorted, and the sums continued rank after rank in label
/// order, as one process sums them. Collective.
pub(crate) fn whole_by_label(comm: &dyn Comm, bodies: &[Body], n: u64) -> io::Result<Whole> {
    let size = comm.size();
    let bucket = |id: u32| ((id as u128 * size as u128) / n.max(1) as u128) as usize;
    let mut out: Vec<Vec<(u32, f64)>> = (0..size).map(|_| Vec::new()).collect();
    for b in bodies {
        out[bucket(b.id).min(size - 1)].push((b.id, b.radius));
    }
    let mut mine: Vec<(u32, f64)> = comm
        .all_to_all(out.iter().map(super::encode).collect())
        .iter()
        .flat_map(|b| super::decode::<Vec<(u32, f64)>>(b))
        .collect();
    mine.sort_unstable_by_key(|e| e.0);
    // This rank's labels: exactly those that fall in its range, each once.
    let first = (rank_start(comm.rank(), size, n)) as u32;
    let last = rank_start(comm.rank() + 1, size, n) as u32;
    let ok = mine.len() == (last - first) as usize
        && mine
            .iter()
            .enumerate()
            .all(|(k, e)| e.0 == first + k as u32);
    if crate::ranks::any_on(comm, !ok) {
        return Err(bad(
            "the labels",
            format!("labels must be 0..{n}, each once"),
        ));
    }
    let pi = std::f64::consts::PI;
    let sums = crate::ranks::chain_on(comm, (0.0f64, 0.0f64), |(mut v, mut a)| {
        for &(_, r) in &mine {
            v += 4.0 / 3.0 * pi * r * r * r;
            a += pi * r * r;
        }
        (v, a)
    });
    let lo = mine.iter().map(|e| e.1).fold(f64::INFINITY, f64::min);
    let hi = mine.iter().map(|e| e.1).fold(0.0, f64::max);
    let (r_min, r_max) = crate::ranks::min_max_on(comm, lo, hi);
    Ok(Whole {
        count: n,
        volume: sums.0,
        area: sums.1,
        r_min,
        r_max,
    })
}

/// The first label of rank `r`'s range of `n` labels over `size` ranks: ⌈r n / size⌉, the
/// smallest label l with ⌊l size / n⌋ = r.
fn rank_start(r: usize, size: usize, n: u64) -> u64 {
    ((r as u128 * n as u128).div_ceil(size as u128)) as u64
}
