//! On one thread the force loop sums each particle's forces and torques itself, in pair order; on
//! more it writes one output per pair for the integration to gather in the same order. The two
//! paths must give the same state bit for bit: a 3D and a 2D packing compressed until they carry
//! load (with the spring law and with the full Mindlin–Deresiewicz law), and spheres in a cell
//! narrower than a diameter, each touching its own images (pairs with i = j, summed −F then +F)
//! and its neighbours, moving and spinning so that every force and torque term is non-zero.

use crate::common::{dynamics, loose};
use conbal_core::control::{Component, ControlSpec};
use conbal_core::law::mindlin_deresiewicz::MdLaw;
use conbal_core::law::{hertz_mindlin, LawSpec};
use conbal_core::material::Material;
use conbal_core::math::Dim;
use conbal_core::packing::generate;
use conbal_core::state::{Cell, Particles, World};
use conbal_core::step::Pipeline;
use glam::{DMat3, DVec3};

/// `n` spheres at porosity 0.7 (3D) or 0.55 (2D), to be compressed at a fixed strain rate.
fn packing(dim: Dim, n: usize, law: LawSpec) -> World {
    let spec = loose(dim, n, 12);
    let (cell, parts) = generate(&spec).unwrap();
    let mut w = World::new(cell, parts, Material::GLASS_BEADS, law, dynamics());
    let mut c = ControlSpec::fixed();
    let axes = if dim == Dim::Two { 2 } else { 3 };
    for comp in c.components.iter_mut().take(axes) {
        *comp = Component::Rate(40.0);
    }
    w.control = c;
    w
}

/// Nine spheres of radius 1 mm in a cell a little narrower than a diameter along x (each touches
/// its own images there: pairs with i = j) and three diameters wide along y and z, on a jittered
/// 3 × 3 grid across it, moving and spinning, compressed along y and z.
fn narrow_cell() -> World {
    let r = 1e-3;
    let (a, b) = (2.0 * r - 2e-7, 6.0 * r + 3e-6);
    let mut cell = Cell::orthogonal(Dim::Three, DVec3::ONE, 0.0);
    cell.h = DMat3::from_diagonal(DVec3::new(a, b, b));
    let mut seed = 7u64;
    let mut rnd = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let mut pos = Vec::new();
    for iy in 0..3 {
        for iz in 0..3 {
            let (y, z) = ((iy as f64 + 0.5) * b / 3.0, (iz as f64 + 0.5) * b / 3.0);
            pos.push(DVec3::new(
                a * (0.5 + rnd()),
                y + 1e-6 * rnd(),
                z + 1e-6 * rnd(),
            ));
        }
    }
    let mut parts = Particles::at_rest(pos, vec![r; 9]);
    for k in 0..9 {
        parts.vel[k] = DVec3::new(rnd(), rnd(), rnd()) * 2e-3;
        parts.spin[k] = DVec3::new(rnd(), rnd(), rnd()) * 4.0;
    }
    let m = Material::GLASS_BEADS;
    let law = LawSpec::Spring(hertz_mindlin(&m, 0.32, 0.0));
    let mut w = World::new(cell, parts, m, law, dynamics());
    let mut c = ControlSpec::fixed();
    c.components[1] = Component::Rate(2.0);
    c.components[2] = Component::Rate(2.0);
    w.control = c;
    w
}

/// `w` stepped on a pool of `threads` threads until it has `contacts` contacts (at most 10⁵ steps),
/// then `steps` steps more.
fn stepped(w: &World, contacts: usize, steps: usize, threads: usize) -> World {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut w = w.clone();
        let mut pipe = Pipeline::new();
        while w.measures.contacts < contacts && w.step < 100_000 {
            pipe.step(&mut w).unwrap();
        }
        for _ in 0..steps {
            pipe.step(&mut w).unwrap();
        }
        w
    })
}

fn bits(v: &[DVec3]) -> Vec<[u64; 3]> {
    v.iter().map(|x| x.to_array().map(f64::to_bits)).collect()
}

/// The state of `w` on one thread and on two, `steps` steps after it first has `contacts` contacts:
/// the step count, positions, velocities, spins and the stress bit for bit.
fn same_on_one_and_two_threads(label: &str, w: &World, steps: usize, contacts: usize) {
    let a = stepped(w, contacts, steps, 1);
    let b = stepped(w, contacts, steps, 2);
    assert_eq!(a.step, b.step, "{label}: steps");
    assert!(
        a.step < 100_000 + steps as u64 && 3 * a.measures.contacts >= 2 * contacts,
        "{label}: {} contacts at step {}, the test needs {contacts} first",
        a.measures.contacts,
        a.step
    );
    assert!(
        a.measures.sliding > 0 || label == "narrow cell",
        "{label}: slip"
    );
    let (pa, pb) = (&a.particles, &b.particles);
    assert_eq!(bits(&pa.pos), bits(&pb.pos), "{label}: positions");
    assert_eq!(bits(&pa.vel), bits(&pb.vel), "{label}: velocities");
    assert_eq!(bits(&pa.spin), bits(&pb.spin), "{label}: spins");
    let s = |w: &World| w.measures.stress.to_cols_array().map(f64::to_bits);
    assert_eq!(s(&a), s(&b), "{label}: stress");
}

#[test]
fn one_thread_sums_equal_the_gathered_sums() {
    let m = Material::GLASS_BEADS;
    let hm = || LawSpec::Spring(hertz_mindlin(&m, 0.32, 0.0));
    let md = || LawSpec::Md(MdLaw::new(m.e_star(), m.g_star(), 0.32, 0.0));
    same_on_one_and_two_threads(
        "3D hertz-mindlin",
        &packing(Dim::Three, 400, hm()),
        500,
        400,
    );
    same_on_one_and_two_threads("2D hertz-mindlin", &packing(Dim::Two, 300, hm()), 500, 300);
    same_on_one_and_two_threads(
        "3D mindlin-deresiewicz",
        &packing(Dim::Three, 300, md()),
        500,
        300,
    );
    same_on_one_and_two_threads("narrow cell", &narrow_cell(), 2000, 14);
}
