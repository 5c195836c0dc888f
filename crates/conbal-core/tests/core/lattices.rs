//! Regular arrays under isotropic compression against closed forms.
//!
//! Derivation of the incremental moduli (no-slip Hertz–Mindlin contacts, affine deformation, which is
//! the equilibrium motion of these centro-symmetric Bravais lattices): for a compressive strain
//! increment ε (compression positive) the relative displacement across a contact of branch a n is
//! −a ε n, so the normal force grows by k_n a (n·ε·n) and the tangential force by
//! k_t a (ε n − n (n·ε·n)). Summing f ⊗ l over the contacts of one particle and dividing by the
//! volume per particle V gives
//!   dσ_ij = (a²/V) Σ_c [ (k_n − k_t) n_i n_j n_k n_l + k_t δ_ik n_k n_j ] ε_kl,
//! plus the geometric terms from the rotation of the normals, the stretch of the branches and the
//! change of volume, −(N a/V) Σ_c [(εn)_i n_j + n_i (εn)_j − n_i n_j (n·ε·n)] + σ_ij tr ε, which are
//! of relative order N/(k_n a) ≈ δ/a but matter for C12 because k_n − k_t ≈ 0.08 k_n. The test
//! evaluates both sums over the lattice's own contact directions (written out below, not taken from
//! the code). Without geometric terms, the lattice sums give
//!   simple cubic (3 contacts per particle, V = a³):      C11 = k_n/a, C12 = 0, C44 = k_t/(2a);
//!   FCC (6 per particle, V = a³/√2):  C11 = √2 (k_n + k_t)/a, C12 = √2 (k_n − k_t)/(2a),
//!                                      C44 = √2 (k_n + k_t)/(2a);
//!   hexagonal monolayer (3 per particle, V = (√3/2) a² t): a²/V = 2/(√3 t),
//!     C11 = (a²/V)(9k_n + 3k_t)/8, C12 = (a²/V) 3(k_n − k_t)/8, C66 = (a²/V) 3(k_n + k_t)/8;
//! with k_n = 2E*a_c, k_t = 8G*a_c, a_c = √(R* δ), R* = R/2, and C44/C66 per engineering shear γ.
//! The stresses follow from the same sums with the Hertz force N: σ = N/a² (SC), 2√2 N/a² (FCC),
//! √3 N/(a t) (hexagonal). Tolerances: stresses 1e-9 (the overlap is a difference of lengths 1e4
//! times larger, so round-off is amplified 1e4-fold); moduli 2e-4 (what remains is the change of the
//! tangent stiffnesses over the ±1e-8 strain of the central difference and terms of order (δ/a)²).

use conbal_core::control::{default_integral_gain, Component, ControlSpec, DEFAULT_GAIN};
use conbal_core::law::hertz_mindlin;
use conbal_core::law::LawSpec;
use conbal_core::material::Material;
use conbal_core::math::{get, Dim};
use conbal_core::state::Cell;
use conbal_core::state::*;
use conbal_core::step::*;
use glam::{DMat3, DVec3};

const R: f64 = 1e-3;

fn world(dim: Dim, h: DMat3, pos: Vec<DVec3>, thickness: f64) -> World {
    let m = Material::GLASS_BEADS;
    let n = pos.len();
    let mut cell = Cell::orthogonal(dim, DVec3::ONE, thickness);
    cell.h = h;
    let dynamics = Dynamics {
        rotation: true,
        local_damping: 0.7,
        density_scaling: 1.0,
        time_step: TimeStep::Stiffness(0.5),
        skin: 0.1 * R,
        retune_every: 100,
    };
    World::new(
        cell,
        Particles::at_rest(pos, vec![R; n]),
        m,
        LawSpec::Spring(hertz_mindlin(&m, 0.32, 0.0)),
        dynamics,
    )
}

/// Stress after straining the cell by `eps` (compression positive tensor, Voigt) in `steps` steps.
fn strained_stress(w0: &World, eps: [f64; 6], steps: u64) -> DMat3 {
    let mut w = w0.clone();
    let mut p = Pipeline::new();
    p.step(&mut w).unwrap(); // rebuild and first force evaluation at the base state
    let dt = w.dt;
    let mut c = ControlSpec::fixed();
    for (comp, e) in c.components.iter_mut().zip(eps) {
        *comp = Component::Rate(e / (steps as f64 * dt));
    }
    w.params.dynamics.time_step = TimeStep::Fixed(dt);
    w.control = c;
    for _ in 0..steps {
        p.step(&mut w).unwrap();
    }
    w.control = ControlSpec::fixed();
    p.step(&mut w).unwrap();
    w.measures.stress
}

fn hertz(delta: f64) -> (f64, f64, f64) {
    let m = Material::GLASS_BEADS;
    let rs = R / 2.0;
    let a = (rs * delta).sqrt();
    (
        4.0 / 3.0 * m.e_star() * a * delta,
        2.0 * m.e_star() * a,
        8.0 * m.g_star() * a,
    )
}

/// Affine incremental moduli (C11, C12, C44 per engineering shear) from the lattice sums above.
fn analytic(
    normals: &[DVec3],
    a: f64,
    v: f64,
    n: f64,
    kn: f64,
    kt: f64,
    dim: Dim,
) -> (f64, f64, f64) {
    let sigma0: DMat3 = normals
        .iter()
        .map(|m| conbal_core::math::outer(*m, *m) * (n * a / v))
        .fold(DMat3::ZERO, |x, y| x + y);
    let d_sigma = |eps: DMat3| -> DMat3 {
        let tr = match dim {
            Dim::Three => eps.x_axis.x + eps.y_axis.y + eps.z_axis.z,
            Dim::Two => eps.x_axis.x + eps.y_axis.y,
        };
        let mut s = sigma0 * tr;
        for m in normals {
            let en = eps * *m;
            let nen = m.dot(en);
            let o = conbal_core::math::outer;
            s += (o(*m, *m) * ((kn - kt) * nen) + o(en, *m) * kt) * (a * a / v);
            s -= (o(en, *m) + o(*m, en) - o(*m, *m) * nen) * (n * a / v);
        }
        conbal_core::math::sym(&s)
    };
    let e11 = d_sigma(DMat3::from_diagonal(DVec3::new(1.0, 0.0, 0.0)));
    let mut g = DMat3::ZERO;
    g.x_axis.y = 0.5;
    g.y_axis.x = 0.5;
    let e12 = d_sigma(g);
    (get(&e11, 0, 0), get(&e11, 1, 1), get(&e12, 0, 1))
}

fn moduli(w: &World) -> (f64, f64, f64) {
    let e = 1e-8;
    let plus = strained_stress(w, [e, 0.0, 0.0, 0.0, 0.0, 0.0], 4);
    let minus = strained_stress(w, [-e, 0.0, 0.0, 0.0, 0.0, 0.0], 4);
    let c11 = (get(&plus, 0, 0) - get(&minus, 0, 0)) / (2.0 * e);
    let c12 = (get(&plus, 1, 1) - get(&minus, 1, 1)) / (2.0 * e);
    let splus = strained_stress(w, [0.0, 0.0, 0.0, e / 2.0, 0.0, 0.0], 4);
    let sminus = strained_stress(w, [0.0, 0.0, 0.0, -e / 2.0, 0.0, 0.0], 4);
    let c44 = (get(&splus, 0, 1) - get(&sminus, 0, 1)) / (2.0 * e);
    (c11, c12, c44)
}

fn close(x: f64, y: f64, tol: f64, what: &str) {
    assert!((x / y - 1.0).abs() < tol, "{what}: {x} vs analytical {y}");
}

#[test]
fn simple_cubic_one_particle_touching_its_images() {
    let delta = 2e-7; // δ/R = 2e-4
    let a = 2.0 * R - delta;
    let w = world(
        Dim::Three,
        DMat3::from_diagonal(DVec3::splat(a)),
        vec![DVec3::splat(0.3 * a)],
        0.0,
    );
    let mut w1 = w.clone();
    Pipeline::new().step(&mut w1).unwrap();
    assert_eq!(w1.measures.contacts, 3);
    let (n, kn, kt) = hertz(delta);
    for i in 0..3 {
        close(
            get(&w1.measures.stress, i, i),
            n / (a * a),
            1e-9,
            "SC stress",
        );
    }
    let (c11, c12, c44) = moduli(&w);
    // Leading order (no geometric terms): k_n/a, 0, k_t/(2a).
    close(c11, kn / a, 1e-3, "SC C11 leading order");
    close(c44, kt / (2.0 * a), 1e-3, "SC C44 leading order");
    let (a11, a12, a44) = analytic(
        &[DVec3::X, DVec3::Y, DVec3::Z],
        a,
        a * a * a,
        n,
        kn,
        kt,
        Dim::Three,
    );
    close(c11, a11, 2e-4, "SC C11");
    assert!((c12 - a12).abs() < 2e-4 * c11, "SC C12 {c12} vs {a12}");
    close(c44, a44, 2e-4, "SC C44");
}

#[test]
fn face_centred_cubic() {
    let delta = 2e-7;
    let al = 2.0 * R - delta;
    let big = al * 2f64.sqrt();
    let pos = [
        (0.0, 0.0, 0.0),
        (0.0, 0.5, 0.5),
        (0.5, 0.0, 0.5),
        (0.5, 0.5, 0.0),
    ]
    .iter()
    .map(|&(x, y, z)| DVec3::new(x + 0.1, y + 0.1, z + 0.1) * big)
    .collect();
    let w = world(
        Dim::Three,
        DMat3::from_diagonal(DVec3::splat(big)),
        pos,
        0.0,
    );
    let mut w1 = w.clone();
    Pipeline::new().step(&mut w1).unwrap();
    assert_eq!(w1.measures.contacts, 24);
    let (n, kn, kt) = hertz(delta);
    for i in 0..3 {
        close(
            get(&w1.measures.stress, i, i),
            2.0 * 2f64.sqrt() * n / (al * al),
            1e-9,
            "FCC stress",
        );
    }
    let s = 2f64.sqrt() / al;
    let (c11, c12, c44) = moduli(&w);
    close(c11, s * (kn + kt), 1e-3, "FCC C11 leading order");
    close(c44, s * (kn + kt) / 2.0, 1e-3, "FCC C44 leading order");
    let r = 0.5f64.sqrt();
    let normals = [
        DVec3::new(r, r, 0.0),
        DVec3::new(r, -r, 0.0),
        DVec3::new(r, 0.0, r),
        DVec3::new(r, 0.0, -r),
        DVec3::new(0.0, r, r),
        DVec3::new(0.0, r, -r),
    ];
    let (a11, a12, a44) = analytic(
        &normals,
        al,
        al * al * al / 2f64.sqrt(),
        n,
        kn,
        kt,
        Dim::Three,
    );
    close(c11, a11, 2e-4, "FCC C11");
    close(c12, a12, 2e-4, "FCC C12");
    close(c44, a44, 2e-4, "FCC C44");
}

#[test]
fn hexagonal_monolayer() {
    let delta = 2e-7;
    let al = 2.0 * R - delta;
    let t = 2.0 * R;
    let w = hexagonal(delta);
    let mut w1 = w.clone();
    Pipeline::new().step(&mut w1).unwrap();
    assert_eq!(w1.measures.contacts, 6);
    let (n, kn, kt) = hertz(delta);
    for i in 0..2 {
        close(
            get(&w1.measures.stress, i, i),
            3f64.sqrt() * n / (al * t),
            1e-9,
            "hex stress",
        );
    }
    let s = 2.0 / (3f64.sqrt() * t);
    let (c11, c12, c66) = moduli(&w);
    close(
        c11,
        s * (9.0 * kn + 3.0 * kt) / 8.0,
        1e-3,
        "hex C11 leading order",
    );
    close(
        c66,
        s * 3.0 * (kn + kt) / 8.0,
        1e-3,
        "hex C66 leading order",
    );
    let (a11, a12, a66) = hexagonal_moduli(delta);
    close(c11, a11, 2e-4, "hex C11");
    close(c12, a12, 2e-4, "hex C12");
    close(c66, a66, 2e-4, "hex C66");
}

/// Yield-locus probing on a state with a known answer: a square monolayer (one sphere touching its
/// four images, no-slip Hertz–Mindlin contacts far from sliding) responds elastically, so its
/// locus is the ellipse y(θ) = y_O + Δγ (A cos θ, B sin θ) in the plot coordinates (σ11 − σ22, 2σ12),
/// with A = C11 − C12 and B = 2 C66 from the lattice sums above (normals x1 and x2, V = a² t; the
/// isotropic strain the p-servo adds changes neither coordinate, since C11 = C22 and C16 = 0).
/// Tolerance 1 % of the radius: the Hertz stiffness changes by 0.1 % over the probe (Δγ a / δ), the
/// stress measured in a step lags its strain by one step of about 600, and the servo holds p to
/// 0.2 %.
#[test]
fn square_monolayer_locus_is_the_elastic_ellipse() {
    use conbal_core::program::locus::{plane, LocusSpec, NoBranches};
    use conbal_core::program::{EndRule, Progress, Run, Stage, StageKind};
    let delta = 2e-5; // δ/R = 2e-2: the probe's Δγ = 2.4e-5 changes δ by 0.1 %
    let a = 2.0 * R - delta;
    let t = 2.0 * R;
    let mut w = world(
        Dim::Two,
        DMat3::from_diagonal(DVec3::new(a, a, t)),
        vec![DVec3::new(0.3 * a, 0.4 * a, 0.0)],
        t,
    );
    Pipeline::new().step(&mut w).unwrap();
    assert_eq!(w.measures.contacts, 2);
    let (n, kn, kt) = hertz(delta);
    let (c11, c12, c66) = analytic(&[DVec3::X, DVec3::Y], a, a * a * t, n, kn, kt, Dim::Two);
    let (big_a, big_b) = (c11 - c12, 2.0 * c66);
    // k_t ≈ 0.92 k_n for glass: the axes differ by about 10 %, ten times the tolerance.
    assert!(
        (big_a / big_b - 1.0).abs() > 0.05,
        "not an ellipse: {big_a} {big_b}"
    );
    let p = 0.5 * (get(&w.measures.stress, 0, 0) + get(&w.measures.stress, 1, 1));
    let increment = 2.4e-5;
    let mut comp = DMat3::ZERO;
    comp.x_axis.x = 1.0;
    comp.y_axis.y = -1.0;
    let mut shear = DMat3::ZERO;
    shear.x_axis.y = 1.0;
    shear.y_axis.x = 1.0;
    let rate = increment / (600.0 * w.dt);
    let spec = LocusSpec {
        probes: 8,
        increment,
        plane: plane(&comp, &shear, Dim::Two).unwrap(),
        mean_stress: p,
        rate,
        prestrain: None,
    };
    let run = Run {
        world: w,
        stages: vec![Stage {
            name: "locus".into(),
            kind: StageKind::YieldLocus(spec.clone()),
            end: EndRule {
                stress_tolerance: 0.002,
                unbalanced: 0.005,
                max_steps: None,
            },
            max_rate: 10.0 * rate,
            gain: DEFAULT_GAIN,
            integral_gain: default_integral_gain(DEFAULT_GAIN),
        }],
        progress: Progress::default(),
    };
    let loci = conbal_core::program::locus::run_stage(&run, 0, 1, &NoBranches).unwrap();
    assert_eq!(loci.len(), 1);
    let l = &loci[0];
    assert_eq!(l.points.len(), 8);
    let radius = increment * big_a.max(big_b);
    for y in &l.points {
        let (c, s) = (y.angle.cos(), y.angle.sin());
        let want = [
            l.origin[0] + increment * big_a * c,
            l.origin[1] + increment * big_b * s,
        ];
        let err = (y.stress[0] - want[0]).hypot(y.stress[1] - want[1]);
        assert!(
            err < 0.01 * radius,
            "probe {} at {:.0}°: {:?} vs ellipse {:?} (error {:.2} % of the radius)",
            y.probe,
            y.angle.to_degrees(),
            y.stress,
            want,
            100.0 * err / radius
        );
        assert!((y.p / p - 1.0).abs() < 0.005, "p = {} vs {p}", y.p);
        assert!((y.strain[0].hypot(y.strain[1]) / increment - 1.0).abs() < 1e-3);
    }
    // Widths of the ellipse along and across its first axis: 2ΔγA and 2ΔγB.
    let (along, across) = l.widths();
    assert!((along / (2.0 * increment * big_a) - 1.0).abs() < 0.01);
    assert!((across / (2.0 * increment * big_b) - 1.0).abs() < 0.01);
}

/// A hexagonal monolayer, two spheres per cell, at overlap `delta` (m), with the `world` law.
fn hexagonal(delta: f64) -> World {
    let al = 2.0 * R - delta;
    let t = 2.0 * R;
    let h = DMat3::from_diagonal(DVec3::new(al, 3f64.sqrt() * al, t));
    let pos = vec![
        DVec3::new(0.1 * al, 0.1 * al, 0.0),
        DVec3::new(0.6 * al, (0.1 + 3f64.sqrt() / 2.0) * al, 0.0),
    ];
    world(Dim::Two, h, pos, t)
}

/// The closed-form moduli (C11, C12, C66) of the hexagonal monolayer at overlap `delta`.
fn hexagonal_moduli(delta: f64) -> (f64, f64, f64) {
    let al = 2.0 * R - delta;
    let t = 2.0 * R;
    let (n, kn, kt) = hertz(delta);
    let sn = 0.75f64.sqrt();
    let normals = [
        DVec3::X,
        DVec3::new(0.5, sn, 0.0),
        DVec3::new(-0.5, sn, 0.0),
    ];
    analytic(&normals, al, sn * al * al * t, n, kn, kt, Dim::Two)
}

/// The `stiffness` stage on the hexagonal monolayer against the lattice sums: C11 = C22, C12,
/// C66 within 0.3 % (the ±1e-6 probes change the Hertz stiffness by 1e-6 · 2R/δ = 5e-3 of
/// itself, which the central difference cancels to first order), C16 = C26 = 0, and since the
/// lattice is isotropic in its plane, K = (C11 + C12)/2 and G = C66 exactly.
#[test]
fn stiffness_stage_on_the_hexagonal_monolayer() {
    use conbal_core::program::stiffness::{measure, StiffnessSpec};
    let delta = 4e-7;
    let w = hexagonal(delta);
    let spec = StiffnessSpec {
        increment: 1e-6,
        steps: 100,
        unbalanced: 1e-4,
        max_relax: 5000,
    };
    let s = measure(&w, &spec, conbal_core::program::Stop::NEVER).unwrap();
    let (a11, a12, a66) = hexagonal_moduli(delta);
    let m = &s.matrix;
    close(m[0][0], a11, 3e-3, "C11");
    close(m[1][1], a11, 3e-3, "C22");
    close(m[0][1], a12, 3e-3, "C12");
    close(m[2][2], a66, 3e-3, "C66");
    assert!(m[0][2].abs() < 1e-3 * a11 && m[1][2].abs() < 1e-3 * a11);
    close(s.bulk, 0.5 * (a11 + a12), 3e-3, "K");
    close(s.shear, a66, 3e-3, "G");
}

/// Mindlin's damping ratio of a contact at constant normal force under tangential cycles of
/// amplitude r = T*/(μN): the virgin curve u(T) = (3μN / (2 k0)) (1 − (1 − T/μN)^(2/3)), Masing
/// branches u = ±u* ∓ 2 u((T* ∓ T)/2), loop area by Simpson's rule, D = area / (4π · ½ T* u*).
fn mindlin_damping(r: f64) -> f64 {
    let virgin = |t: f64| 1.5 * (1.0 - (1.0 - t).powf(2.0 / 3.0)); // in units μN / k0, t = T/μN
    let us = virgin(r);
    let width = |t: f64| (us - 2.0 * virgin((r - t) / 2.0)) - (-us + 2.0 * virgin((r + t) / 2.0));
    let n = 2000;
    let h = 2.0 * r / n as f64;
    let mut area = width(-r) + width(r);
    for k in 1..n {
        area += width(-r + k as f64 * h) * if k % 2 == 1 { 4.0 } else { 2.0 };
    }
    area *= h / 3.0;
    area / (4.0 * std::f64::consts::PI * 0.5 * r * us)
}

/// The `dynamic-properties` stage on a square monolayer (one sphere touching its images along x1
/// and x2), undrained pure shear γ12: every contact then keeps its normal force and carries a
/// tangential force T = τ a t, so the assembly's loop is the contact's, at r = T*/μN = τa/(μ σ0).
/// With no-slip Hertz–Mindlin contacts the secant modulus is C66 of the lattice sums (within
/// 0.5 %: the cycle changes nothing but the tangential springs) and D is the explicit scheme's
/// one-step lag alone (π / steps per cycle, 1.6e-4 here; below 3e-4); with the
/// Mindlin–Deresiewicz law D is Mindlin's closed form at the measured r, within 5 % (the lag
/// floor is 1 to 3 % of these D) at two amplitudes (r ≈ 0.1 and 0.3).
#[test]
fn dynamic_properties_of_a_square_monolayer_against_mindlin() {
    use conbal_core::law::mindlin_deresiewicz::MdLaw;
    use conbal_core::program::dynamic::{run_stage, DynamicSpec};
    use conbal_core::program::{EndRule, Progress, Run, Stage, StageKind};
    let delta = 2e-5;
    let a = 2.0 * R - delta;
    let t = 2.0 * R;
    let m = Material::GLASS_BEADS;
    let mu = 0.32;
    let mut dir = DMat3::ZERO;
    dir.x_axis.y = 1.0;
    dir.y_axis.x = 1.0;
    let dir = conbal_core::program::normalize_direction(&dir, Dim::Two).unwrap();
    let run_with = |law: LawSpec, amplitudes: Vec<f64>| {
        let mut w = world(
            Dim::Two,
            DMat3::from_diagonal(DVec3::new(a, a, t)),
            vec![DVec3::new(0.3 * a, 0.4 * a, 0.0)],
            t,
        );
        w.law = conbal_core::law::ContactLaw::new(law);
        Pipeline::new().step(&mut w).unwrap();
        assert_eq!(w.measures.contacts, 2);
        let sigma0 = get(&w.measures.stress, 0, 0);
        // A ±1 % cycle in 20,000 steps.
        let rate = 4.0 * 0.01 / (20_000.0 * w.dt);
        let stage = Stage {
            name: "dyn".into(),
            kind: StageKind::DynamicProperties(DynamicSpec {
                amplitudes,
                cycles: 2,
                undrained: true,
                direction: dir,
                simple: false,
                mean_stress: 0.0,
                rate,
                local_damping: None,
            }),
            end: EndRule {
                stress_tolerance: 0.01,
                unbalanced: 0.01,
                max_steps: None,
            },
            max_rate: 10.0 * rate,
            gain: DEFAULT_GAIN,
            integral_gain: default_integral_gain(DEFAULT_GAIN),
        };
        let run = Run {
            world: w,
            stages: vec![stage],
            progress: Progress::default(),
        };
        (
            run_stage(&run, 0, conbal_core::program::Stop::NEVER).unwrap(),
            sigma0,
        )
    };
    let (n, kn, kt) = hertz(delta);
    let (_, _, c66) = analytic(&[DVec3::X, DVec3::Y], a, a * a * t, n, kn, kt, Dim::Two);
    let (hm, _) = run_with(
        LawSpec::Spring(hertz_mindlin(&m, mu, 0.0)),
        vec![1e-5, 1e-4],
    );
    for p in &hm.points {
        close(p.secant_modulus, c66, 5e-3, "square G, Hertz–Mindlin");
        assert!(p.damping_ratio < 3e-4, "no-slip D = {}", p.damping_ratio);
    }
    let (md, sigma0) = run_with(
        LawSpec::Md(MdLaw::new(m.e_star(), m.g_star(), mu, 0.0)),
        vec![4.6e-4, 1.4e-3],
    );
    for p in &md.points {
        let r = p.tau_a / (mu * sigma0);
        assert!(r > 0.05 && r < 0.5, "r = {r}");
        close(p.damping_ratio, mindlin_damping(r), 0.05, "Mindlin D");
        assert!(p.damping_ratio_friction > 0.95 * p.damping_ratio);
    }
}

/// A run of one consolidation stage `kind` from `w`, to equilibrium (unbalanced ratio 1e-6,
/// stresses within 1e-5 of their targets).
fn consolidate(w: &World, kind: conbal_core::program::StageKind) -> World {
    use conbal_core::program::{EndRule, Progress, Run, Stage};
    let mut run = Run {
        world: w.clone(),
        stages: vec![Stage {
            name: "consolidation".into(),
            kind,
            end: EndRule {
                stress_tolerance: 1e-5,
                unbalanced: 1e-6,
                max_steps: Some(200_000),
            },
            max_rate: 1.0,
            gain: DEFAULT_GAIN,
            integral_gain: default_integral_gain(DEFAULT_GAIN),
        }],
        progress: Progress::default(),
    };
    let mut quiet = conbal_core::program::locus::NoBranches;
    run.run(&mut Pipeline::new(), &mut quiet).unwrap();
    assert_eq!(
        run.progress.ended[0].reason,
        conbal_core::program::EndReason::StressTarget,
        "the consolidation met its targets"
    );
    run.world
}

/// K0 consolidation of the hexagonal monolayer from its isotropic state: σ22 raised by 2 % with
/// ε11 = 0 and no shear. The lateral stress follows the lattice's incremental moduli, dσ11 =
/// (C12 / C22) dσ22 (the lattice sums above, geometric terms included); over a 2 % stress step
/// the Hertz stiffnesses change by 0.7 %, kn/kt not at all, so the ratio holds within 2 %.
/// ε11 stays exactly zero; σ12 ends within 1e-3 of p.
#[test]
fn oedometer_on_the_hexagonal_monolayer_follows_its_moduli() {
    use conbal_core::program::{Oedometer, StageKind};
    let delta = 4e-7;
    let mut w0 = hexagonal(delta);
    Pipeline::new().step(&mut w0).unwrap();
    let s0 = w0.measures.stress;
    let target = 1.02 * get(&s0, 1, 1);
    let w = consolidate(
        &w0,
        StageKind::Oedometer(Oedometer {
            stress: target,
            axis: 1,
        }),
    );
    let s = w.measures.stress;
    let (c11, c12, _) = hexagonal_moduli(delta);
    let d22 = get(&s, 1, 1) - get(&s0, 1, 1);
    let d11 = get(&s, 0, 0) - get(&s0, 0, 0);
    close(d11 / d22, c12 / c11, 2e-2, "dσ11/dσ22");
    assert_eq!(get(&(w.strain - w0.strain), 0, 0), 0.0, "no lateral strain");
    let p = 0.5 * (get(&s, 0, 0) + get(&s, 1, 1));
    assert!(get(&s, 0, 1).abs() <= 1e-3 * p, "σ12 = {}", get(&s, 0, 1));
    // K0 = σ3/σ1 of the end state.
    let k0 = conbal_core::math::principal_ratio(&s, Dim::Two);
    close(k0, get(&s, 0, 0) / get(&s, 1, 1), 1e-6, "K0");
}

/// Anisotropic consolidation of the hexagonal monolayer to σ11 = 1.01 σ0, σ22 = 0.99 σ0: the
/// strain reached is the lattice's compliance times the stress step, ε = C⁻¹ Δσ with C =
/// [[C11, C12], [C12, C11]] (within 2 %, as above), and no shear strain or stress.
#[test]
fn anisotropic_consolidation_strains_as_the_lattice_compliance() {
    use conbal_core::program::{Anisotropic, StageKind};
    let delta = 4e-7;
    let mut w0 = hexagonal(delta);
    Pipeline::new().step(&mut w0).unwrap();
    let s0 = w0.measures.stress;
    let sigma0 = get(&s0, 0, 0);
    let w = consolidate(
        &w0,
        StageKind::Anisotropic(Anisotropic {
            stresses: [1.01 * sigma0, 0.99 * sigma0, 0.0],
        }),
    );
    let s = w.measures.stress;
    let (c11, c12, _) = hexagonal_moduli(delta);
    let (d1, d2) = (get(&s, 0, 0) - sigma0, get(&s, 1, 1) - get(&s0, 1, 1));
    let det = c11 * c11 - c12 * c12;
    let (e1, e2) = ((c11 * d1 - c12 * d2) / det, (c11 * d2 - c12 * d1) / det);
    let de = w.strain - w0.strain;
    close(get(&de, 0, 0), e1, 2e-2, "ε11");
    close(get(&de, 1, 1), e2, 2e-2, "ε22");
    assert!(
        get(&s, 0, 1).abs() <= 1e-3 * sigma0,
        "σ12 = {}",
        get(&s, 0, 1)
    );
    assert!(
        get(&de, 0, 1).abs() <= 1e-3 * e1.abs(),
        "ε12 = {}",
        get(&de, 0, 1)
    );
}
