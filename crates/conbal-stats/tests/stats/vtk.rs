//! VTK files read back with the crate hold what was written.

use crate::common;

use conbal_core::glam::DVec3;
use vtkio::model::{Attribute, DataSet, IOBuffer, Piece, Vtk};

fn f64s(b: &IOBuffer) -> Vec<f64> {
    match b {
        IOBuffer::F64(v) => v.clone(),
        other => panic!("expected f64 data, got {other:?}"),
    }
}

#[test]
fn particles_and_contacts_read_back() {
    let r = 1e-3;
    let mut w = common::hexagonal(r);
    w.particles.vel[1] = DVec3::new(1e-3, -2e-3, 0.0);
    let dir = std::env::temp_dir().join(format!("conbal-vtk-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let [pp, pc] = conbal_stats::vtk::write_state(&w, &dir, "hex", true).unwrap();
    let piece = |path: &std::path::Path| match Vtk::import(path).unwrap().data {
        DataSet::PolyData { pieces, .. } => match pieces.into_iter().next().unwrap() {
            Piece::Inline(p) => *p,
            _ => panic!("inline piece expected"),
        },
        _ => panic!("poly data expected"),
    };
    let get = |a: &[Attribute], name: &str| -> Vec<f64> {
        a.iter()
            .find_map(|x| match x {
                Attribute::DataArray(d) if d.name == name => Some(f64s(&d.data)),
                _ => None,
            })
            .unwrap_or_else(|| panic!("{name} missing"))
    };
    let p = piece(&pp);
    assert_eq!(f64s(&p.points).len(), 6);
    assert_eq!(get(&p.data.point, "radius"), vec![r, r]);
    assert_eq!(
        get(&p.data.point, "velocity"),
        vec![0.0, 0.0, 0.0, 1e-3, -2e-3, 0.0]
    );
    assert_eq!(get(&p.data.point, "contacts"), vec![6.0, 6.0]);
    let c = piece(&pc);
    let mut fnn = Vec::new();
    w.for_each_contact(|v| fnn.push(v.fn_el));
    assert_eq!(get(&c.data.cell, "normal_force"), fnn);
    assert_eq!(f64s(&c.points).len(), 6 * 3 * 2, "two points per contact");
    assert_eq!(get(&c.data.cell, "sliding"), vec![0.0; 6]);
    std::fs::remove_dir_all(&dir).ok();
    let pvd = conbal_stats::vtk::pvd(&[(1e-3, "a.vtp".into(), "b.vtp".into())]);
    assert!(pvd.contains("timestep=\"1e-3\" part=\"0\" file=\"a.vtp\""));
}

/// A collection is read back as it was written, times to the last bit (`{:e}` is the shortest
/// representation that parses back to the same f64), and a file that is not one gives nothing.
#[test]
fn a_collection_reads_back_as_written() {
    let entries: Vec<(f64, String, String)> = vec![
        (0.0, "s0-particles.vtp".into(), "s0-contacts.vtp".into()),
        (
            0.1 + 0.2,
            "s1-particles.vtp".into(),
            "s1-contacts.vtp".into(),
        ),
        (
            1.0 / 3.0 * 1e-7,
            "s2-particles.vtp".into(),
            "s2-contacts.vtp".into(),
        ),
    ];
    let text = conbal_stats::vtk::pvd(&entries);
    assert_eq!(conbal_stats::vtk::read_pvd(&text), entries);
    assert!(conbal_stats::vtk::read_pvd("not xml <").is_empty());
    assert!(conbal_stats::vtk::read_pvd("").is_empty());
}
