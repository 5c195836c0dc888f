//! VTK files read back with the crate hold what was written.

use conbal_core::cell::Cell;
use conbal_core::glam::DVec3;
use conbal_core::law::hertz_mindlin;
use conbal_core::material::Material;
use conbal_core::math::Dim;
use conbal_core::neighbour::{rebuild, Scratch};
use conbal_core::world::{Dynamics, LawSpec, Particles, TimeStep, World};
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
    let s = 2.0 * r * 0.999;
    let h = s * 3f64.sqrt();
    let m = Material::GLASS_BEADS;
    let mut w = World::new(
        Cell::orthogonal(Dim::Two, DVec3::new(s, h, 0.0), 2.0 * r),
        Particles::at_rest(
            vec![
                DVec3::new(0.25 * s, 0.25 * h, 0.0),
                DVec3::new(0.75 * s, 0.75 * h, 0.0),
            ],
            vec![r; 2],
        ),
        m,
        LawSpec::Spring(hertz_mindlin(&m, 0.32, 0.0)),
        Dynamics {
            rotation: true,
            local_damping: 0.7,
            density_scaling: 1.0,
            time_step: TimeStep::Stiffness(0.5),
            skin: 0.05e-3,
            retune_every: 100,
        },
    );
    w.particles.vel[1] = DVec3::new(1e-3, -2e-3, 0.0);
    rebuild(&mut w, &mut Scratch::default());
    let dir = std::env::temp_dir().join(format!("conbal-vtk-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let [pp, pc] = conbal_stats::vtk::write_state(&w, &dir, "hex").unwrap();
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
