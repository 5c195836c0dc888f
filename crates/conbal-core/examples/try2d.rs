use conbal_core::law::hertz_mindlin;
use conbal_core::material::Material;
use conbal_core::math::*;
use conbal_core::packing::*;
use conbal_core::program::*;
use conbal_core::world::*;
use glam::DMat3;

struct Obs(u64);
impl Observer for Obs {
    fn step(&mut self, run: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        let w = &run.world;
        if w.step % 2000 == 0 {
            let s = w.measures.stress;
            println!(
                "stage {} step {} p {:.1} kPa tau {:.2} n {:.4} c {} unb {:.4} dt {:.3e} g {:.5}",
                run.progress.stage,
                w.step,
                mean_normal(&s, w.dim()) / 1e3,
                tau_invariant(&s, w.dim()) / 1e3,
                w.porosity(),
                w.measures.contacts,
                w.measures.unbalanced,
                w.dt,
                gamma_invariant(&run.stage_strain(), w.dim())
            );
        }
        self.0 += 1;
        Ok(Flow::Continue)
    }
    fn stage_end(
        &mut self,
        run: &Run,
        i: usize,
    ) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        println!(
            "stage {i} ended: {:?} porosity {:.4}",
            run.progress.ended.last(),
            run.world.porosity()
        );
        Ok(Flow::Continue)
    }
}

fn main() {
    let dim = if std::env::args().nth(1).as_deref() == Some("3") {
        Dim::Three
    } else {
        Dim::Two
    };
    let n: usize = std::env::args()
        .nth(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(500);
    let spec = PackingSpec {
        dim,
        count: n,
        radii: vec![0.5e-3, 0.75e-3],
        fractions: vec![0.5, 0.5],
        initial_porosity: if dim == Dim::Two { 0.55 } else { 0.7 },
        seed: 1,
        thickness: None,
    };
    let (cell, parts) = generate(&spec).unwrap();
    let m = Material::GLASS_BEADS;
    let dynm = Dynamics {
        rotation: true,
        local_damping: 0.7,
        density_scaling: 1.0,
        time_step: TimeStep::Stiffness(0.5),
        skin: 0.1 * 0.5e-3,
        retune_every: 100,
    };
    let world = World::new(
        cell,
        parts,
        m,
        LawSpec::Spring(hertz_mindlin(&m, 0.32, 0.0)),
        dynm,
    );
    let p0 = 132e3;
    let d = 1.25e-3;
    let rate = |i: f64| i * (p0 / m.density).sqrt() / d;
    let end = EndRule {
        stress_tolerance: 0.002,
        unbalanced: 0.005,
        max_steps: Some(400000),
    };
    let mut dir = DMat3::ZERO;
    dir.x_axis.x = 0.5;
    dir.y_axis.y = -0.5;
    let dir = normalize_direction(&dir, dim).unwrap();
    let stages = vec![
        Stage {
            name: "compact".into(),
            kind: StageKind::Compact {
                pressure: p0,
                friction: 0.1,
                target_porosity: None,
            },
            end: end.clone(),
            max_rate: rate(0.02),
            gain: 0.05,
        },
        Stage {
            name: "iso".into(),
            kind: StageKind::Isotropic { stress: p0 },
            end: end.clone(),
            max_rate: rate(1e-3),
            gain: 0.05,
        },
        Stage {
            name: "shear".into(),
            kind: StageKind::Shear {
                direction: dir,
                mean_stress: p0,
                strain: 0.01,
                rate: rate(1e-3),
                simple: false,
            },
            end: end.clone(),
            max_rate: rate(1e-2),
            gain: 0.05,
        },
    ];
    let mut run = Run {
        world,
        stages,
        progress: Progress::default(),
    };
    let t = std::time::Instant::now();
    let mut obs = Obs(0);
    run.run(&mut Pipeline::new(), &mut obs).unwrap();
    let w = &run.world;
    println!(
        "done {} steps in {:.2}s, contacts {}, {:.3} us/contact-step",
        w.step,
        t.elapsed().as_secs_f64(),
        w.measures.contacts,
        t.elapsed().as_secs_f64() * 1e6 / (w.step as f64 * w.measures.contacts as f64)
    );
}
