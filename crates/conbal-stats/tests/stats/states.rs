//! Statistics of hand-built states whose answers are known on paper, and of a loaded packing.

use crate::common;

use common::{world as world_r, MU};
use conbal_core::glam::DVec3;
use conbal_core::law::ContactLaw;
use conbal_core::math::Dim;
use conbal_core::program::{Flow, Observer, Run};
use conbal_core::state::World;
use conbal_core::step::Pipeline;
use conbal_stats::{stats, Options};

const R: f64 = 1e-3;

fn world(dim: Dim, size: DVec3, pos: Vec<DVec3>) -> World {
    world_r(dim, size, pos, R)
}

fn hexagonal() -> World {
    common::hexagonal(R)
}

#[test]
fn hexagonal_monolayer() {
    let w = hexagonal();
    let st = stats(&w, &Options::default());
    assert_eq!(st.contacts, 6, "three contacts per particle");
    assert!((st.cn - 6.0).abs() < 1e-12 && (st.cn_mech - 6.0).abs() < 1e-12);
    assert_eq!(st.rattlers, 0);
    assert_eq!(st.coordination, vec![0, 0, 0, 0, 0, 0, 2]);
    // 18 bins of 10°: contacts at 0°, 60°, 120°, a third each.
    let h = &st.contact_angle;
    for (k, &c) in h.counts.iter().enumerate() {
        let expect = if [0, 6, 12].contains(&k) { 2 } else { 0 };
        assert_eq!(c, expect, "bin {k}");
    }
    assert!((h.density[0] - 6.0).abs() < 1e-12, "(1/3)/(1/18) = 6");
    // Isotropic fabric: F = ½ I in the plane.
    assert!((st.fabric[0][0] - 0.5).abs() < 1e-12 && (st.fabric[1][1] - 0.5).abs() < 1e-12);
    for row in st.fabric_deviator {
        for v in row {
            assert!(v.abs() < 1e-12);
        }
    }
    // Equal forces: every contact at the mean, f/⟨f⟩ = 1 (the edge between bins 9 and 10 of
    // 30 on [0, 3], so round-off may put it on either side).
    assert_eq!(st.normal_force.counts[9] + st.normal_force.counts[10], 6);
    assert!((h.mean_force[6] - 1.0).abs() < 1e-12);
    assert_eq!(st.sliding_fraction, 0.0);
}

#[test]
fn square_lattice_and_simple_cubic() {
    let s = 2.0 * R * 0.999;
    let w = world(
        Dim::Two,
        DVec3::new(s, s, 0.0),
        vec![DVec3::new(0.5 * s, 0.5 * s, 0.0)],
    );
    let st = stats(&w, &Options::default());
    assert_eq!(
        st.contacts, 2,
        "one particle touching its images along x1 and x2"
    );
    assert!((st.cn - 4.0).abs() < 1e-12);
    assert_eq!(st.contact_angle.counts[0], 1);
    assert_eq!(st.contact_angle.counts[9], 1);
    assert!((st.fabric[0][0] - 0.5).abs() < 1e-12 && st.fabric[0][1].abs() < 1e-12);
    // Simple cubic: one contact along each axis; angle from x1: 0° once, 90° twice.
    let w = world(Dim::Three, DVec3::splat(s), vec![DVec3::splat(0.5 * s)]);
    let o = Options {
        angle_bins: 9,
        ..Options::default()
    };
    let st = stats(&w, &o);
    assert_eq!(st.contacts, 3);
    assert!((st.cn - 6.0).abs() < 1e-12);
    assert_eq!(st.contact_angle.counts[0], 1);
    assert_eq!(st.contact_angle.counts[8], 2);
    // Solid-angle weighting: share 1/3 over the cap 1 − cos 10°.
    let cap = 1.0 - 10f64.to_radians().cos();
    assert!((st.contact_angle.density[0] - (1.0 / 3.0) / cap).abs() < 1e-9);
    for a in 0..3 {
        assert!((st.fabric[a][a] - 1.0 / 3.0).abs() < 1e-12);
    }
}

#[test]
fn imposed_tangential_forces_give_signed_mobilized_angles() {
    let mut w = hexagonal();
    // Tangential force on j: +½ μ fn along t = n turned +90° for the contacts along x1, −μ fn
    // (sliding) for the others.
    let mut views = Vec::new();
    w.for_each_contact(|c| views.push(c));
    let ContactLaw::Spring { hist: h, .. } = &mut w.law else {
        panic!("spring law")
    };
    let mut expected = Vec::new();
    for c in &views {
        let idx = w.nb.pairs.iter().position(|p| *p == c.pair).unwrap();
        let t = DVec3::new(-c.normal.y, c.normal.x, 0.0);
        let along_x1 = c.normal.x.abs() > 0.99;
        let ratio = if along_x1 { 0.5 * MU } else { -MU };
        h[idx].ft = t * (ratio * c.fn_el);
        expected.push(if along_x1 {
            (0.5 * MU).atan() / MU.atan()
        } else {
            -1.0
        });
    }
    let st = stats(&w, &Options::default());
    let m = &st.mobilized;
    let bin = |x: f64| (((x + 1.0) / 2.0 * 20.0).floor() as usize).min(19);
    let mut want = vec![0u64; 20];
    for e in &expected {
        want[bin(*e)] += 1;
    }
    assert_eq!(m.counts, want);
    assert_eq!(want[0], 4, "four sliding contacts at −1");
    assert!((st.sliding_fraction - 4.0 / 6.0).abs() < 1e-12);
}

struct Quiet;
impl Observer for Quiet {
    fn step(&mut self, _: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        Ok(Flow::Continue)
    }
    fn stage_end(
        &mut self,
        _: &Run,
        _: usize,
    ) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        Ok(Flow::Continue)
    }
}

/// A packing compressed along x1 at constant p: contact normals gather along the compression,
/// so the fabric deviator F11 − F22 is positive (and grows from the isotropic state).
#[test]
fn loaded_fabric_follows_the_load() {
    let text = r#"version = 1
name = "fabric"
dimension = 2
seed = 3
[material]
preset = "glass-beads"
[contact]
law = "hertz-mindlin"
[packing]
count = 300
radii = ["0.5 mm", "0.75 mm"]
fractions = [0.5, 0.5]
compaction_friction = 0.3
[[stage]]
type = "isotropic"
stress = "100 kPa"
[[stage]]
type = "shear"
direction = "compression"
strain = "2 %"
"#;
    let sc = conbal_scenario::parse(text, "fabric.toml", std::path::Path::new(".")).unwrap();
    let mut run = sc.build().unwrap();
    let mut pipe = Pipeline::new();
    // Through the isotropic stage.
    let stages = run.stages.clone();
    let mut iso = run.clone();
    iso.stages.truncate(stages.len() - 1);
    iso.run(&mut pipe, &mut Quiet).unwrap();
    let before = stats(&iso.world, &Options::default()).fabric_deviator[0][0];
    run.run(&mut Pipeline::new(), &mut Quiet).unwrap();
    let after = stats(&run.world, &Options::default());
    let s = run.world.measures.stress;
    assert!(s.x_axis.x > s.y_axis.y, "compression along x1");
    let d = after.fabric_deviator[0][0];
    assert!(d > 0.0 && d > before + 0.005, "F11 − F22: {before} → {d}");
}

/// The figure of the statistics is written for 2D and 3D states, in both formats.
#[test]
fn figures_of_2d_and_3d_states() {
    let s = 2.0 * R * 0.999;
    for (k, w) in [
        hexagonal(),
        world(Dim::Three, DVec3::splat(s), vec![DVec3::splat(0.5 * s)]),
    ]
    .iter()
    .enumerate()
    {
        let dir = std::env::temp_dir().join(format!("conbal-fig-{}-{k}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let files = conbal_stats::figure::write(&stats(w, &Options::default()), &dir).unwrap();
        assert_eq!(files.len(), 2);
        for f in files {
            assert!(
                std::fs::metadata(&f).unwrap().len() > 1000,
                "{}",
                f.display()
            );
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
