//! Force-chain pictures: width classes, bars across the periodic boundary, an SVG snapshot.

use crate::common;

use conbal_core::glam::DVec3;
use conbal_core::math::Dim;
use conbal_core::state::World;
use conbal_stats::picture::{class, draw, scene};

fn tiny() -> World {
    // Three spheres in a 2D cell, two touching inside, one touching across the boundary, with
    // different overlaps so that the forces fall in different classes.
    let r = 1e-3;
    let pos = vec![
        DVec3::new(1.0e-3, 2.0e-3, 0.0),
        DVec3::new(2.995e-3, 2.0e-3, 0.0),
        DVec3::new(4.985e-3, 2.0e-3, 0.0),
    ];
    common::world(Dim::Two, DVec3::new(5.965e-3, 4e-3, 0.0), pos, r)
}

#[test]
fn width_classes() {
    assert_eq!(class(0.0, 1.0), 1);
    assert_eq!(class(0.25, 1.0), 1);
    assert_eq!(class(0.26, 1.0), 2);
    assert_eq!(class(0.5, 1.0), 2);
    assert_eq!(class(0.51, 1.0), 3);
    assert_eq!(class(0.75, 1.0), 3);
    assert_eq!(class(0.76, 1.0), 4);
    assert_eq!(class(1.0, 1.0), 4);
}

#[test]
fn bars_follow_contacts_and_the_boundary() {
    let w = tiny();
    let s = scene(&w);
    let mut contacts = Vec::new();
    w.for_each_contact(|c| contacts.push(c));
    // Overlaps 5, 10 and 20 µm: Hertz forces ∝ δ^{3/2}: 0.125, 0.354, 1 of the largest.
    assert_eq!(contacts.len(), 3);
    let across = contacts.iter().filter(|c| c.pair.k != [0, 0, 0]).count();
    assert_eq!(across, 1);
    assert_eq!(
        s.bars.len(),
        contacts.len() + across,
        "a bar at each end across the boundary"
    );
    let mut classes: Vec<u8> = s.bars.iter().map(|b| b.class).collect();
    classes.sort();
    assert_eq!(classes, vec![1, 2, 4, 4]);
    // The two halves of the boundary contact have the branch vector's length.
    for b in &s.bars {
        let len = (b.b - b.a).length();
        assert!((len - 2e-3).abs() < 25e-6, "bar length {len}");
    }
    assert_eq!(s.discs.len(), 3);
}

/// The SVG of the tiny state equals the stored snapshot (`UPDATE_SNAPSHOTS=1` rewrites it).
#[test]
fn svg_snapshot() {
    let w = tiny();
    let s = scene(&w);
    let tmp = std::env::temp_dir().join(format!("conbal-snapshot-{}.svg", std::process::id()));
    draw(&s, &tmp, 300, true).unwrap();
    let got = std::fs::read_to_string(&tmp).unwrap();
    std::fs::remove_file(&tmp).ok();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/snapshots/tiny.svg");
    if std::env::var_os("UPDATE_SNAPSHOTS").is_some() {
        std::fs::write(&path, &got).unwrap();
    }
    let want = std::fs::read_to_string(&path).expect("snapshot (run with UPDATE_SNAPSHOTS=1)");
    assert_eq!(got, want);
    // Four bars drawn, three circles, the cell outline, and the legend's four bar widths with
    // their labels and the largest force.
    assert_eq!(got.matches("<polyline").count(), 9);
    assert_eq!(got.matches("<text").count(), 5);
    assert!(got.contains("fmax = 94.12 N"));
    assert_eq!(got.matches("<circle").count(), 3);
}

/// A 3D state is drawn as its mid-plane slice: FCC-like cubic cell of 8 spheres at the corners
/// and face centres of the unit cube, spacing 0.999 × 2R; both formats are written.
#[test]
fn three_d_slice_draws() {
    let r = 1e-3;
    let s = 2.0 * r * 0.999;
    let a = s * 2f64.sqrt();
    let mut pos = Vec::new();
    for (x, y, z) in [
        (0.0, 0.0, 0.0),
        (0.5, 0.5, 0.0),
        (0.5, 0.0, 0.5),
        (0.0, 0.5, 0.5),
    ] {
        pos.push(DVec3::new(x + 0.25, y + 0.25, z + 0.25) * a);
    }
    let w = common::world(Dim::Three, DVec3::splat(a), pos, r);
    let sc = scene(&w);
    // The plane x3 = a/2 cuts the spheres centred at x3 = 0.25 a and 0.75 a: all four, as
    // sections of radius √(R² − (a/4)²).
    assert_eq!(sc.discs.len(), 4);
    let rs = (r * r - (0.25 * a).powi(2)).sqrt();
    for d in &sc.discs {
        assert!((d.r - rs).abs() < 1e-12);
    }
    assert!(!sc.bars.is_empty());
    for ext in ["svg", "png"] {
        let p = std::env::temp_dir().join(format!("conbal-3d-{}.{ext}", std::process::id()));
        draw(&sc, &p, 200, false).unwrap();
        assert!(std::fs::metadata(&p).unwrap().len() > 100);
        std::fs::remove_file(&p).ok();
    }
}
