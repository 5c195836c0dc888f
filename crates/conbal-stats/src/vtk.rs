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
/// little-endian bytes `fill` hands to its writer (`count` × 8 of them).
fn data_array(
    out: &mut dyn Write,
    ty: &str,
    name: Option<&str>,
    comps: usize,
    count: usize,
    fill: &mut dyn FnMut(&mut dyn Write) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let name = name.map(|n| format!(" Name=\"{n}\"")).unwrap_or_default();
    write!(
        out,
        "<DataArray type=\"{ty}\"{name} format=\"binary\" NumberOfComponents=\"{comps}\">"
    )?;
    {
        let mut b = EncoderWriter::new(&mut *out, &STANDARD);
        b.write_all(&(8 * count as u64).to_le_bytes())?;
        fill(&mut b)?;
        b.finish()?;
    }
    out.write_all(b"</DataArray>\n")
}

/// Float64 values from a visit of them: `visit` calls its argument once per value.
fn floats(
    visit: impl Fn(&mut dyn FnMut(f64)),
) -> impl FnMut(&mut dyn Write) -> std::io::Result<()> {
    move |w: &mut dyn Write| {
        let mut err = Ok(());
        visit(&mut |x: f64| {
            if err.is_ok() {
                err = w.write_all(&x.to_le_bytes());
            }
        });
        err
    }
}

/// UInt64 values 0, 1, 2, … or k, 2k, 3k, …: the connectivity and offsets of vertices and lines.
fn counting(count: usize, from: u64, by: u64) -> impl FnMut(&mut dyn Write) -> std::io::Result<()> {
    move |w: &mut dyn Write| {
        for k in 0..count as u64 {
            w.write_all(&(from + by * k).to_le_bytes())?;
        }
        Ok(())
    }
}

fn vectors(v: &[DVec3]) -> impl Fn(&mut dyn FnMut(f64)) + '_ {
    move |f: &mut dyn FnMut(f64)| {
        for x in v {
            f(x.x);
            f(x.y);
            f(x.z);
        }
    }
}

/// Writes `path` with `body` through a buffered writer, atomically (a temporary file renamed).
fn write_file(
    path: &Path,
    body: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), StatsError> {
    let tmp = path.with_extension("vtp.tmp");
    let done = (|| -> std::io::Result<()> {
        let f = std::fs::File::create(&tmp)?;
        let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
        body(&mut w)?;
        w.flush()?;
        w.get_ref().sync_all()?;
        Ok(())
    })()
    .and_then(|()| std::fs::rename(&tmp, path));
    done.map_err(|e| {
        std::fs::remove_file(&tmp).ok();
        StatsError::Output {
            path: path.to_path_buf(),
            reason: e.to_string(),
        }
    })
}

const HEAD: &str = "<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\" \
                    header_type=\"UInt64\">\n<PolyData>\n";
const TAIL: &str = "</Piece>\n</PolyData>\n</VTKFile>\n";

/// Writes `DIR/STEM-particles.vtp` and `DIR/STEM-contacts.vtp` for the state of `w`.
pub fn write_state(w: &World, dir: &Path, stem: &str) -> Result<[PathBuf; 2], StatsError> {
    let p = &w.particles;
    let n = p.len();
    let h_inv = w.cell.h.inverse();
    let wrapped = |i: usize| w.cell.wrap(&h_inv, p.pos[i]).0;
    let (_, per) = w.contact_counts();
    let pp = dir.join(format!("{stem}-particles.vtp"));
    write_file(&pp, |out| {
        out.write_all(HEAD.as_bytes())?;
        writeln!(
            out,
            "<Piece NumberOfPoints=\"{n}\" NumberOfLines=\"0\" NumberOfStrips=\"0\" \
             NumberOfPolys=\"0\" NumberOfVerts=\"{n}\">\n<PointData Scalars=\"radius\" \
             Vectors=\"velocity\">"
        )?;
        let f64s = "Float64";
        data_array(
            out,
            f64s,
            Some("radius"),
            1,
            n,
            &mut floats(|f| p.radius.iter().for_each(|&r| f(r))),
        )?;
        data_array(
            out,
            f64s,
            Some("velocity"),
            3,
            3 * n,
            &mut floats(vectors(&p.vel)),
        )?;
        data_array(
            out,
            f64s,
            Some("spin"),
            3,
            3 * n,
            &mut floats(vectors(&p.spin)),
        )?;
        data_array(
            out,
            f64s,
            Some("contacts"),
            1,
            n,
            &mut floats(|f| per.iter().for_each(|&z| f(z as f64))),
        )?;
        data_array(
            out,
            f64s,
            Some("id"),
            1,
            n,
            &mut floats(|f| p.id.iter().for_each(|&i| f(i as f64))),
        )?;
        out.write_all(b"</PointData>\n<CellData/>\n<Points>\n")?;
        data_array(
            out,
            f64s,
            None,
            3,
            3 * n,
            &mut floats(|f| {
                for i in 0..n {
                    let x = wrapped(i);
                    f(x.x);
                    f(x.y);
                    f(x.z);
                }
            }),
        )?;
        out.write_all(b"</Points>\n<Verts>\n")?;
        data_array(
            out,
            "UInt64",
            Some("connectivity"),
            1,
            n,
            &mut counting(n, 0, 1),
        )?;
        data_array(out, "UInt64", Some("offsets"), 1, n, &mut counting(n, 1, 1))?;
        out.write_all(b"</Verts>\n")?;
        out.write_all(TAIL.as_bytes())
    })?;
    let mut m = 0;
    w.for_each_contact(|_| m += 1);
    let pc = dir.join(format!("{stem}-contacts.vtp"));
    write_file(&pc, |out| {
        out.write_all(HEAD.as_bytes())?;
        writeln!(
            out,
            "<Piece NumberOfPoints=\"{}\" NumberOfLines=\"{m}\" NumberOfStrips=\"0\" \
             NumberOfPolys=\"0\" NumberOfVerts=\"0\">\n<PointData/>\n<CellData \
             Scalars=\"normal_force\" Vectors=\"normal\">",
            2 * m
        )?;
        // One value, or the three components of a vector, of each contact.
        type View = conbal_core::measures::ContactView;
        let scalar = |g: fn(&View) -> f64| floats(move |f| w.for_each_contact(|c| f(g(&c))));
        let vector = |g: fn(&View) -> DVec3| {
            floats(move |f| {
                w.for_each_contact(|c| {
                    let v = g(&c);
                    f(v.x);
                    f(v.y);
                    f(v.z);
                })
            })
        };
        let f64s = "Float64";
        data_array(
            out,
            f64s,
            Some("normal_force"),
            1,
            m,
            &mut scalar(|c| c.fn_el),
        )?;
        data_array(
            out,
            f64s,
            Some("normal"),
            3,
            3 * m,
            &mut vector(|c| c.normal),
        )?;
        data_array(
            out,
            f64s,
            Some("tangential_force"),
            3,
            3 * m,
            &mut vector(|c| c.ft),
        )?;
        data_array(
            out,
            f64s,
            Some("sliding"),
            1,
            m,
            &mut scalar(|c| c.sliding as u8 as f64),
        )?;
        out.write_all(b"</CellData>\n<Points>\n")?;
        // A segment from the centre of i (wrapped into the cell) along the branch vector.
        data_array(
            out,
            f64s,
            None,
            3,
            6 * m,
            &mut floats(|f| {
                w.for_each_contact(|c| {
                    let a = wrapped(c.pair.i as usize);
                    let b = a + c.branch;
                    for x in [a.x, a.y, a.z, b.x, b.y, b.z] {
                        f(x);
                    }
                })
            }),
        )?;
        out.write_all(b"</Points>\n<Lines>\n")?;
        data_array(
            out,
            "UInt64",
            Some("connectivity"),
            1,
            2 * m,
            &mut counting(2 * m, 0, 1),
        )?;
        data_array(out, "UInt64", Some("offsets"), 1, m, &mut counting(m, 2, 2))?;
        out.write_all(b"</Lines>\n")?;
        out.write_all(TAIL.as_bytes())
    })?;
    Ok([pp, pc])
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
