//! VTK XML output for ParaView: the particles of a state (`*-particles.vtp`: position, radius,
//! velocity, spin, contact count, input label) and its contacts (`*-contacts.vtp`: a segment
//! from each centre along the branch vector, with normal force, normal, tangential force and the
//! sliding flag), and a `.pvd` collection that opens a series of states as an animation.

//!
//! The files are written as they are made, array by array, through a base64 stream: memory
//! beyond the state is a buffer, whatever the number of particles (the VTK XML "binary" inline
//! format: base64 of a UInt64 byte count followed by the little-endian values).

use crate::StatsError;
use base64::engine::general_purpose::STANDARD;
use base64::write::EncoderWriter;
use conbal_core::glam::DVec3;
use conbal_core::state::World;
use std::io::Write;
use std::path::{Path, PathBuf};

/// One `DataArray` of `count` values of `ty` ("Float64" or "UInt64"), `comps` per tuple, whose
/// little-endian bytes `fill` hands to its writer (`count` × 8 of them; `None` on the ranks that
/// do not write: `fill` still runs there, as the values of a part are collective).
fn data_array<W: Write + ?Sized>(
    out: Option<&mut W>,
    ty: &str,
    name: Option<&str>,
    comps: usize,
    count: usize,
    fill: impl FnOnce(Option<&mut dyn Write>) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let Some(out) = out else { return fill(None) };
    let name = name.map(|n| format!(" Name=\"{n}\"")).unwrap_or_default();
    write!(
        out,
        "<DataArray type=\"{ty}\"{name} format=\"binary\" NumberOfComponents=\"{comps}\">"
    )?;
    {
        let mut b = EncoderWriter::new(&mut *out, &STANDARD);
        b.write_all(&(8 * count as u64).to_le_bytes())?;
        fill(Some(&mut b as &mut dyn Write))?;
        b.finish()?;
    }
    out.write_all(b"</DataArray>\n")
}

/// The Float64 values of this rank's `n` items, `per` each (`item(k, push)` gives item k's),
/// into `out`: the whole world's items in order ([`conbal_core::dist::stream::emit`]).
fn floats<'a>(
    w: &'a World,
    n: usize,
    per: usize,
    item: impl Fn(usize, &mut dyn FnMut(f64)) + 'a,
) -> impl FnOnce(Option<&mut dyn Write>) -> std::io::Result<()> + 'a {
    move |out| {
        conbal_core::dist::stream::emit(
            w,
            n,
            8 * per,
            |r, buf| {
                for k in r {
                    item(k, &mut |x: f64| buf.extend_from_slice(&x.to_le_bytes()));
                }
            },
            out,
        )
    }
}

/// UInt64 values 0, 1, 2, … or k, 2k, 3k, …: the connectivity and offsets of vertices and lines.
fn counting(
    count: usize,
    from: u64,
    by: u64,
) -> impl FnOnce(Option<&mut dyn Write>) -> std::io::Result<()> {
    move |w: Option<&mut dyn Write>| {
        let Some(w) = w else { return Ok(()) };
        for k in 0..count as u64 {
            w.write_all(&(from + by * k).to_le_bytes())?;
        }
        Ok(())
    }
}

/// Writes `path` with `body` through a buffered writer, atomically (a temporary file renamed),
/// on the rank that writes (`root`); `body` runs on every rank (with `None` elsewhere, and where
/// the file cannot be made), so that every rank takes part in the pieces.
fn write_file(
    root: bool,
    path: &Path,
    body: impl FnOnce(Option<&mut Out>) -> std::io::Result<()>,
) -> Result<(), StatsError> {
    if !root {
        return body(None).map_err(|e| StatsError::Output {
            path: path.to_path_buf(),
            reason: e.to_string(),
        });
    }
    let tmp = path.with_extension("vtp.tmp");
    let done = match std::fs::File::create(&tmp) {
        Err(e) => {
            body(None).ok();
            Err(e)
        }
        Ok(f) => (|| -> std::io::Result<()> {
            let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
            body(Some(&mut w))?;
            w.flush()?;
            w.get_ref().sync_all()?;
            Ok(())
        })(),
    }
    .and_then(|()| std::fs::rename(&tmp, path));
    done.map_err(|e| {
        std::fs::remove_file(&tmp).ok();
        StatsError::Output {
            path: path.to_path_buf(),
            reason: e.to_string(),
        }
    })
}

/// The writer of a VTK file.
type Out = std::io::BufWriter<std::fs::File>;

/// The three components of `v[o + k]`, item by item.
fn vector(v: &[DVec3], o: usize) -> impl Fn(usize, &mut dyn FnMut(f64)) + '_ {
    move |k: usize, f: &mut dyn FnMut(f64)| {
        let x = v[o + k];
        f(x.x);
        f(x.y);
        f(x.z);
    }
}

const HEAD: &str = "<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\" \
                    header_type=\"UInt64\">\n<PolyData>\n";
const TAIL: &str = "</Piece>\n</PolyData>\n</VTKFile>\n";

/// Writes `DIR/STEM-particles.vtp` and `DIR/STEM-contacts.vtp` for the state of `w`; for a part
/// of a world spread over ranks, collective: `root` (rank 0) writes, every rank's particles and
/// contacts streamed to it in order.
pub fn write_state(
    w: &World,
    dir: &Path,
    stem: &str,
    root: bool,
) -> Result<[PathBuf; 2], StatsError> {
    let pp = dir.join(format!("{stem}-particles.vtp"));
    write_particles(w, &pp, root)?;
    let pc = dir.join(format!("{stem}-contacts.vtp"));
    write_contacts(w, &pc, root)?;
    Ok([pp, pc])
}

/// The particles' file: radius, velocity, spin, contacts and id of each, at its centre wrapped
/// into the cell.
fn write_particles(w: &World, pp: &Path, root: bool) -> Result<(), StatsError> {
    let p = &w.particles;
    let n_all = p.len();
    let own = w.ranks.own(n_all);
    let (o, n_own) = (own.start, own.len());
    let n = w.whole().count as usize;
    let h_inv = w.cell.h.inverse();
    let wrapped = |i: usize| w.cell.wrap(&h_inv, p.pos[i]).0;
    let mut per = vec![0u32; n_all];
    w.for_each_contact(|c| {
        per[c.pair.i as usize] += 1;
        per[c.pair.j as usize] += 1;
    });
    write_file(root, pp, |mut out| {
        if let Some(out) = out.as_deref_mut() {
            out.write_all(HEAD.as_bytes())?;
            writeln!(
                out,
                "<Piece NumberOfPoints=\"{n}\" NumberOfLines=\"0\" NumberOfStrips=\"0\" \
                 NumberOfPolys=\"0\" NumberOfVerts=\"{n}\">\n<PointData Scalars=\"radius\" \
                 Vectors=\"velocity\">"
            )?;
        }
        let f64s = "Float64";
        let radius = |k: usize, f: &mut dyn FnMut(f64)| f(p.radius[o + k]);
        data_array(
            out.as_deref_mut(),
            f64s,
            Some("radius"),
            1,
            n,
            floats(w, n_own, 1, radius),
        )?;
        let vel = floats(w, n_own, 3, vector(&p.vel, o));
        data_array(out.as_deref_mut(), f64s, Some("velocity"), 3, 3 * n, vel)?;
        let spin = floats(w, n_own, 3, vector(&p.spin, o));
        data_array(out.as_deref_mut(), f64s, Some("spin"), 3, 3 * n, spin)?;
        let z = |k: usize, f: &mut dyn FnMut(f64)| f(per[o + k] as f64);
        data_array(
            out.as_deref_mut(),
            f64s,
            Some("contacts"),
            1,
            n,
            floats(w, n_own, 1, z),
        )?;
        let id = |k: usize, f: &mut dyn FnMut(f64)| f(p.id[o + k] as f64);
        data_array(
            out.as_deref_mut(),
            f64s,
            Some("id"),
            1,
            n,
            floats(w, n_own, 1, id),
        )?;
        if let Some(out) = out.as_deref_mut() {
            out.write_all(b"</PointData>\n<CellData/>\n<Points>\n")?;
        }
        let at = |k: usize, f: &mut dyn FnMut(f64)| {
            let x = wrapped(o + k);
            f(x.x);
            f(x.y);
            f(x.z);
        };
        data_array(
            out.as_deref_mut(),
            f64s,
            None,
            3,
            3 * n,
            floats(w, n_own, 3, at),
        )?;
        if let Some(out) = out {
            out.write_all(b"</Points>\n<Verts>\n")?;
            data_array(
                Some(out),
                "UInt64",
                Some("connectivity"),
                1,
                n,
                counting(n, 0, 1),
            )?;
            data_array(
                Some(out),
                "UInt64",
                Some("offsets"),
                1,
                n,
                counting(n, 1, 1),
            )?;
            out.write_all(b"</Verts>\n")?;
            out.write_all(TAIL.as_bytes())?;
        }
        Ok(())
    })
}

/// The contacts' file: each contact a segment from the centre of its first particle (wrapped
/// into the cell) along the branch vector, with its normal force, normal, tangential force and
/// sliding flag.
fn write_contacts(w: &World, pc: &Path, root: bool) -> Result<(), StatsError> {
    let own = w.ranks.own(w.particles.len());
    let h_inv = w.cell.h.inverse();
    let wrapped = |i: usize| w.cell.wrap(&h_inv, w.particles.pos[i]).0;
    // The contacts whose first particle is this rank's, in pair order: each contact once. Each
    // column is streamed from their pair indices (4 bytes a contact), never held whole.
    type View = conbal_core::measures::ContactView;
    /// What a column takes from a contact, value by value.
    type Take = dyn Fn(&View, &mut dyn FnMut(f64));
    let ids: Vec<u32> = (0..w.nb.pairs.len())
        .filter(|&k| own.contains(&(w.nb.pairs[k].i as usize)) && w.contact(k).is_some())
        .map(|k| k as u32)
        .collect();
    let m = w.ranks.sum_u64s(&[ids.len() as u64])[0] as usize;
    let ids = &ids;
    let column = |per: usize, g: &'static Take| {
        move |out: Option<&mut dyn Write>| {
            floats(w, ids.len(), per, move |k, f| {
                if let Some(c) = w.contact(ids[k] as usize) {
                    g(&c, f);
                }
            })(out)
        }
    };
    write_file(root, pc, |mut out| {
        if let Some(out) = out.as_deref_mut() {
            out.write_all(HEAD.as_bytes())?;
            writeln!(
                out,
                "<Piece NumberOfPoints=\"{}\" NumberOfLines=\"{m}\" NumberOfStrips=\"0\" \
                 NumberOfPolys=\"0\" NumberOfVerts=\"0\">\n<PointData/>\n<CellData \
                 Scalars=\"normal_force\" Vectors=\"normal\">",
                2 * m
            )?;
        }
        fn three(x: DVec3, f: &mut dyn FnMut(f64)) {
            f(x.x);
            f(x.y);
            f(x.z);
        }
        let f64s = "Float64";
        let fnv = column(1, &|c, f| f(c.fn_el));
        data_array(out.as_deref_mut(), f64s, Some("normal_force"), 1, m, fnv)?;
        let nv = column(3, &|c, f| three(c.normal, f));
        data_array(out.as_deref_mut(), f64s, Some("normal"), 3, 3 * m, nv)?;
        let tv = column(3, &|c, f| three(c.ft, f));
        data_array(
            out.as_deref_mut(),
            f64s,
            Some("tangential_force"),
            3,
            3 * m,
            tv,
        )?;
        let sv = column(1, &|c, f| f(c.sliding as u8 as f64));
        data_array(out.as_deref_mut(), f64s, Some("sliding"), 1, m, sv)?;
        if let Some(out) = out.as_deref_mut() {
            out.write_all(b"</CellData>\n<Points>\n")?;
        }
        // A segment from the centre of i (wrapped into the cell) along the branch vector.
        let seg = move |out: Option<&mut dyn Write>| {
            floats(w, ids.len(), 6, move |k, f| {
                if let Some(c) = w.contact(ids[k] as usize) {
                    let a = wrapped(c.pair.i as usize);
                    three(a, f);
                    three(a + c.branch, f);
                }
            })(out)
        };
        data_array(out.as_deref_mut(), f64s, None, 3, 6 * m, seg)?;
        if let Some(out) = out {
            out.write_all(b"</Points>\n<Lines>\n")?;
            let conn = counting(2 * m, 0, 1);
            data_array(Some(out), "UInt64", Some("connectivity"), 1, 2 * m, conn)?;
            data_array(
                Some(out),
                "UInt64",
                Some("offsets"),
                1,
                m,
                counting(m, 2, 2),
            )?;
            out.write_all(b"</Lines>\n")?;
            out.write_all(TAIL.as_bytes())?;
        }
        Ok(())
    })
}

/// The pairs a `.pvd` collection of [`pvd`] lists: (time in s, particles file, contacts file),
/// in order; none when the text is not such a collection (a pair with a part missing is left
/// out).
pub fn read_pvd(text: &str) -> Vec<(f64, String, String)> {
    let Ok(doc) = roxmltree::Document::parse(text) else {
        return Vec::new();
    };
    let sets: Vec<(f64, String)> = doc
        .descendants()
        .filter(|n| n.has_tag_name("DataSet"))
        .filter_map(|n| {
            let t = n.attribute("timestep")?.parse::<f64>().ok()?;
            Some((t, n.attribute("file")?.to_string()))
        })
        .collect();
    sets.chunks(2)
        .filter(|p| p.len() == 2 && p[0].0 == p[1].0)
        .map(|p| (p[0].0, p[0].1.clone(), p[1].1.clone()))
        .collect()
}

/// The text of a `.pvd` collection: each (time in s, file name) as a dataset; particles and
/// contacts of one state share a time and are parts 0 and 1.
pub fn pvd(entries: &[(f64, String, String)]) -> String {
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n<Collection>\n",
    );
    for (t, particles, contacts) in entries {
        s.push_str(&format!(
            "<DataSet timestep=\"{t:e}\" part=\"0\" file=\"{particles}\"/>\n<DataSet timestep=\"{t:e}\" part=\"1\" file=\"{contacts}\"/>\n"
        ));
    }
    s.push_str("</Collection>\n</VTKFile>\n");
    s
}
