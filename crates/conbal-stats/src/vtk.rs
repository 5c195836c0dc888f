//! VTK XML output for ParaView: the particles of a state (`*-particles.vtp`: position, radius,
//! velocity, spin, contact count, input label) and its contacts (`*-contacts.vtp`: a segment
//! from each centre along the branch vector, with normal force, normal, tangential force and the
//! sliding flag), and a `.pvd` collection that opens a series of states as an animation.

use crate::StatsError;
use conbal_core::state::World;
use std::path::{Path, PathBuf};
use vtkio::model::{
    Attribute, Attributes, ByteOrder, DataArray, DataSet, ElementType, IOBuffer, PolyDataPiece,
    Version, VertexNumbers, Vtk,
};

fn array(name: &str, comp: u32, data: Vec<f64>) -> Attribute {
    Attribute::DataArray(DataArray {
        name: name.into(),
        elem: if comp == 1 {
            ElementType::Scalars {
                num_comp: 1,
                lookup_table: None,
            }
        } else {
            ElementType::Vectors
        },
        data: IOBuffer::F64(data),
    })
}

fn poly(
    points: Vec<f64>,
    verts: Option<VertexNumbers>,
    lines: Option<VertexNumbers>,
    a: Attributes,
) -> Vtk {
    Vtk {
        version: Version::new((1, 0)),
        title: String::new(),
        byte_order: ByteOrder::LittleEndian,
        file_path: None,
        data: DataSet::inline(PolyDataPiece {
            points: IOBuffer::F64(points),
            verts,
            lines,
            polys: None,
            strips: None,
            data: a,
        }),
    }
}

/// Writes `DIR/STEM-particles.vtp` and `DIR/STEM-contacts.vtp` for the state of `w`.
pub fn write_state(w: &World, dir: &Path, stem: &str) -> Result<[PathBuf; 2], StatsError> {
    let p = &w.particles;
    let n = p.len();
    let h_inv = w.cell.h.inverse();
    let mut pos = Vec::with_capacity(3 * n);
    for x in &p.pos {
        let (xw, _) = w.cell.wrap(&h_inv, *x);
        pos.extend_from_slice(&xw.to_array());
    }
    let (_, per) = w.contact_counts();
    let flat = |v: &[conbal_core::glam::DVec3]| v.iter().flat_map(|x| x.to_array()).collect();
    let particles = poly(
        pos.clone(),
        Some(VertexNumbers::XML {
            connectivity: (0..n as u64).collect(),
            offsets: (1..=n as u64).collect(),
        }),
        None,
        Attributes {
            point: vec![
                array("radius", 1, p.radius.clone()),
                array("velocity", 3, flat(&p.vel)),
                array("spin", 3, flat(&p.spin)),
                array("contacts", 1, per.iter().map(|&z| z as f64).collect()),
                array("id", 1, p.id.iter().map(|&i| i as f64).collect()),
            ],
            cell: vec![],
        },
    );
    let mut pts = Vec::new();
    let (mut fnn, mut normal, mut ft, mut sliding) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    w.for_each_contact(|c| {
        let i = c.pair.i as usize;
        let a = conbal_core::glam::DVec3::from_slice(&pos[3 * i..3 * i + 3]);
        pts.extend_from_slice(&a.to_array());
        pts.extend_from_slice(&(a + c.branch).to_array());
        fnn.push(c.fn_el);
        normal.extend_from_slice(&c.normal.to_array());
        ft.extend_from_slice(&c.ft.to_array());
        sliding.push(c.sliding as u8 as f64);
    });
    let m = fnn.len() as u64;
    let contacts = poly(
        pts,
        None,
        Some(VertexNumbers::XML {
            connectivity: (0..2 * m).collect(),
            offsets: (1..=m).map(|k| 2 * k).collect(),
        }),
        Attributes {
            point: vec![],
            cell: vec![
                array("normal_force", 1, fnn),
                array("normal", 3, normal),
                array("tangential_force", 3, ft),
                array("sliding", 1, sliding),
            ],
        },
    );
    let pp = dir.join(format!("{stem}-particles.vtp"));
    let pc = dir.join(format!("{stem}-contacts.vtp"));
    particles.export(&pp).map_err(|e| StatsError::Output {
        path: pp.to_path_buf(),
        reason: e.to_string(),
    })?;
    contacts.export(&pc).map_err(|e| StatsError::Output {
        path: pc.to_path_buf(),
        reason: e.to_string(),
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
