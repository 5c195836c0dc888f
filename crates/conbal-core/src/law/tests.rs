//! Tests of the spring laws against Hertz and Mindlin's closed forms, of the history rotation,
//! and of the lane kernels against the contact-by-contact law.

use super::*;
use crate::material::Material;
use crate::math::lcg;

fn kin(overlap: f64, du: DVec3) -> Kinematics {
    Kinematics {
        overlap,
        overlap_rate: 0.0,
        du_t: du,
        normal: DVec3::X,
        dw: DVec3::ZERO,
        dt: 1e-7,
    }
}

#[test]
fn hertz_force_and_mindlin_stiffness_closed_form() {
    // Two glass spheres R = 1 mm: R* = 0.5 mm. δ = 1 µm.
    let m = Material::GLASS_BEADS;
    let law = hertz_mindlin(&m, 0.32, 0.0);
    let c = PairConst::new(1e-3, 1e-3, 1.0, 1.0);
    let d = 1e-6;
    let mut h = SpringHistory::default();
    let out = law.force(&c, &kin(d, DVec3::ZERO), &mut h);
    let e_star = 69e9 / (2.0 * (1.0 - 0.15f64 * 0.15));
    let n_ref = 4.0 / 3.0 * e_star * (0.5e-3f64).sqrt() * d.powf(1.5);
    assert!(
        (out.fn_total / n_ref - 1.0).abs() < 1e-12,
        "{} vs {}",
        out.fn_total,
        n_ref
    );
    // Tangential: a tiny increment gives T = 8 G* a du.
    let du = 1e-12;
    let out = law.force(&c, &kin(d, DVec3::new(0.0, du, 0.0)), &mut h);
    let g_star = 30e9 / (2.0 * (2.0 - 0.15));
    let a = (0.5e-3 * d).sqrt();
    assert!((out.ft.y / (-8.0 * g_star * a * du) - 1.0).abs() < 1e-12);
    // Coulomb cap: a large increment slides at μN.
    let out = law.force(&c, &kin(d, DVec3::new(0.0, 1e-6, 0.0)), &mut h);
    assert!(out.sliding);
    assert!((out.ft.length() / (0.32 * n_ref) - 1.0).abs() < 1e-12);
    assert!(out.friction_work > 0.0);
}

#[test]
fn rotate_tangent_keeps_length_and_plane() {
    let v = DVec3::new(0.0, 2.0, 0.0);
    let n = DVec3::new(0.1, 1.0, 0.0).normalize();
    let w = rotate_tangent(v, DVec3::new(1.0, 0.1, 0.0).normalize(), 0.0);
    assert!((w.length() - 2.0).abs() < 1e-14);
    assert!(w.dot(DVec3::new(1.0, 0.1, 0.0)).abs() < 1e-14);
    // Twist by π/2 about x3 of a vector in the x1-x2 plane.
    let z = rotate_tangent(DVec3::X, DVec3::Z, std::f64::consts::FRAC_PI_2);
    assert!((z - DVec3::Y).length() < 1e-15);
    assert_eq!(rotate_tangent(DVec3::ZERO, n, 0.3), DVec3::ZERO);
}

#[test]
fn hertz_mindlin_lanes_equal_the_contact_by_contact_law() {
    // The lane kernel must give the scalar kernel's numbers bit for bit, on every branch:
    // zero, tiny (underflowing), ordinary and nearly normal histories; no, small and large
    // twists (the last take the library sine); sticking and sliding; with and without
    // viscous damping.
    let mut seed = 7u64;
    for trial in 0..400 {
        let viscous = if trial % 2 == 0 { 0.0 } else { 0.05 };
        let law = hertz_mindlin(&Material::GLASS_BEADS, 0.32, viscous);
        let m = 1 + (trial * 7) % BLOCK;
        let mut k = Lanes {
            len: m,
            ..Lanes::default()
        };
        let mut pair = [0usize; BLOCK];
        let mut hist = vec![SpringHistory::default(); BLOCK + 3];
        for c in 0..m {
            let n = DVec3::new(lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)).normalize();
            let t = n.any_orthonormal_vector();
            pair[c] = (c * 5 + trial) % (BLOCK + 3);
            // (n·f)²/|f|²: ≈ 1 − 1e-14 (dropped), ≈ 1 − 1e-11 (kept), ≈ 0.08 (the square
            // root), below 1e-6 (the series).
            let ft = match c % 8 {
                0 => DVec3::ZERO,
                1 => t * 1e-170,
                2 => n * 0.01 + t * 1e-9,
                3 => n * 0.01 + t * 3.2e-8,
                4 => (t + n * 0.3) * 0.01,
                _ => (t + n * 1e-4 * lcg(&mut seed)) * 0.02 * lcg(&mut seed),
            };
            hist[pair[c]] = SpringHistory { ft, fn_el: 0.0 };
            let pc = PairConst::new(5e-4 + 1e-6 * pair[c] as f64, 7.5e-4, 1e-6, 2e-6);
            k.r_star[c] = pc.r_star;
            k.m_star[c] = pc.m_star;
            for (a, v) in n.to_array().into_iter().enumerate() {
                k.n[a][c] = v;
            }
            k.overlap[c] = 1e-6 * (0.6 + lcg(&mut seed));
            k.vn[c] = 1e-3 * lcg(&mut seed);
            let du = t.cross(n) * (1e-8 * lcg(&mut seed)) + t * (1e-9 * lcg(&mut seed));
            for (a, v) in du.to_array().into_iter().enumerate() {
                k.du[a][c] = v;
            }
            k.twist[c] = match c % 4 {
                0 => 0.0,
                1 => 1e-5 * lcg(&mut seed),
                2 => 0.05 * lcg(&mut seed),
                _ => 1.99e-3 * lcg(&mut seed),
            };
        }
        let (mut ha, mut hb) = (hist.clone(), hist);
        let (mut oa, mut ob) = (LaneOut::default(), LaneOut::default());
        force_each(&law, &k, 1e-7, &pair, &mut ha, &mut oa);
        law.force_lanes(&k, 1e-7, &pair, &mut hb, &mut ob);
        let bits = |h: &[SpringHistory]| {
            h.iter()
                .flat_map(|h| h.ft.to_array().map(f64::to_bits))
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&ha), bits(&hb), "trial {trial}: histories");
        for c in 0..m {
            let lane = |o: &LaneOut| {
                [
                    o.fn_total[c],
                    o.ft[0][c],
                    o.ft[1][c],
                    o.ft[2][c],
                    o.friction_work[c],
                    o.viscous_work[c],
                ]
                .map(f64::to_bits)
            };
            assert_eq!(lane(&oa), lane(&ob), "trial {trial}, lane {c}");
            assert_eq!(oa.sliding[c], ob.sliding[c], "trial {trial}, lane {c}");
        }
    }
}
