//! A world spread over ranks (here threads of one process, `comm::Threads`) steps to the same
//! bits as the whole world: positions, velocities, spins, the pair list and every contact
//! history, the stress and the energy account, for 1 to 4 ranks, both laws, 2D and 3D, through
//! neighbour rebuilds, migrations and lattice reductions.

use crate::common::loose;
use conbal_core::comm::Threads;
use conbal_core::contact::Pair;
use conbal_core::control::{default_integral_gain, ControlSpec, DEFAULT_GAIN};
use conbal_core::dist;
use conbal_core::law::{hertz_mindlin, LawSpec, MdLaw};
use conbal_core::material::Material;
use conbal_core::math::Dim;
use conbal_core::packing::generate;
use conbal_core::program::*;
use conbal_core::state::*;
use conbal_core::step::Pipeline;
use glam::DMat3;

fn world(dim: Dim, n: usize, law: LawSpec) -> World {
    let spec = loose(dim, n, 9);
    let (cell, parts) = generate(&spec).unwrap();
    let dynamics = Dynamics {
        rotation: true,
        local_damping: 0.3,
        density_scaling: 1.0,
        time_step: TimeStep::Stiffness(0.5),
        skin: 0.02e-3,
        retune_every: 20,
    };
    World::new(cell, parts, Material::GLASS_BEADS, law, dynamics)
}

/// A run that compacts `w` and then shears it (simple shear γ12 at constant p), `steps` steps in
/// all.
fn program(w: World, steps: u64, max_rate: f64) -> Run {
    let stage = |name: &str, kind, max| Stage {
        name: String::from(name),
        kind,
        end: EndRule {
            stress_tolerance: 1e-9,
            unbalanced: 1e-9,
            max_steps: Some(max),
        },
        max_rate,
        gain: DEFAULT_GAIN,
        integral_gain: default_integral_gain(DEFAULT_GAIN),
    };
    let dim = w.dim();
    let mut d = DMat3::ZERO;
    d.x_axis.y = 1.0;
    d.y_axis.x = 1.0;
    let stages = vec![
        stage(
            "compact",
            StageKind::Compact(Compact {
                pressure: 200e3,
                friction: 0.1,
                target: None,
            }),
            steps / 2,
        ),
        stage(
            "shear",
            StageKind::Shear(Shear {
                direction: normalize_direction(&d, dim).unwrap(),
                mean_stress: 200e3,
                strain: 1.0,
                rate: 20.0,
                simple: true,
            }),
            steps - steps / 2,
        ),
    ];
    let mut w = w;
    w.control = ControlSpec::fixed();
    Run {
        world: w,
        stages,
        progress: Progress::default(),
    }
}

struct Quiet;
impl Observer for Quiet {
    fn step(&mut self, _: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        Ok(Flow::Continue)
    }
}

/// Every number of the state that the whole world and the gathered parts must share, as bits.
fn assert_same(a: &World, b: &World, what: &str) {
    let first = |x: &[glam::DVec3], y: &[glam::DVec3]| {
        x.iter()
            .zip(y)
            .position(|(p, q)| p.to_array().map(f64::to_bits) != q.to_array().map(f64::to_bits))
    };
    assert_eq!(a.step, b.step, "{what}: step");
    assert_eq!(a.particles.id, b.particles.id, "{what}: order");
    assert_eq!(
        first(&a.particles.pos, &b.particles.pos),
        None,
        "{what}: positions"
    );
    assert_eq!(
        first(&a.particles.vel, &b.particles.vel),
        None,
        "{what}: velocities"
    );
    assert_eq!(
        first(&a.particles.spin, &b.particles.spin),
        None,
        "{what}: spins"
    );
    assert!(a.nb.pairs == b.nb.pairs, "{what}: pairs");
    assert_eq!(a.nb.rebuilds, b.nb.rebuilds, "{what}: rebuilds");
    assert!(a.law == b.law, "{what}: histories");
    let h = |w: &World| w.cell.h.to_cols_array().map(f64::to_bits);
    assert_eq!(h(a), h(b), "{what}: cell");
    assert_eq!(a.measures, b.measures, "{what}: measures");
    assert_eq!(a.energy, b.energy, "{what}: energy");
    assert_eq!(a.dt.to_bits(), b.dt.to_bits(), "{what}: dt");
}

fn check(w: World, steps: u64, what: &str) {
    check_with(w, steps, what, &[1, 2, 3, 4], |_| ());
}

/// [`check`] on `ranks`, with `change` applied to the dense world before the runs.
fn check_with(w: World, steps: u64, what: &str, ranks: &[usize], change: impl Fn(&mut World)) {
    // Denser first, on the whole world: the parts start from a listed state with contacts.
    let t = std::time::Instant::now();
    let mut dense = program(w, 6000, 1000.0);
    dense.stages.truncate(1);
    dense.run(&mut Pipeline::new(), &mut Quiet).unwrap();
    let mut w = dense.world;
    eprintln!(
        "{what}: {} contacts after {} steps, {:?}",
        w.measures.contacts,
        w.step,
        t.elapsed()
    );
    change(&mut w);
    let mut whole = program(w.clone(), steps, 50.0);
    whole.run(&mut Pipeline::new(), &mut Quiet).unwrap();
    assert!(
        whole.world.nb.rebuilds > 3,
        "{what}: rebuilds {}",
        whole.world.nb.rebuilds
    );
    for &ranks in ranks {
        let got = Threads::run(ranks, |comm| {
            let root = comm.rank() == 0;
            // Parts as a run makes them (rank 0 alone holds the whole and sends them) on even
            // rank counts, as every rank cuts them from the whole on odd ones: the same parts.
            let part = if ranks % 2 == 0 {
                let whole = (comm.rank() == 0).then_some((&w, &ranks));
                let (part, x) = dist::scatter(whole, comm);
                assert_eq!(x, ranks, "rank 0's extra");
                part
            } else {
                dist::split(&w, comm)
            };
            let start = dist::gather_to(&part, Some(0));
            let mut run = program(part, steps, 50.0);
            run.run(&mut Pipeline::new(), &mut Quiet).unwrap();
            // The world streamed to rank 0 in pieces, as checkpoints are written.
            let mut bytes = Vec::new();
            dist::stream::encode_world(&run.world, root.then_some(&mut bytes)).unwrap();
            (start, dist::gather_to(&run.world, Some(0)), bytes)
        });
        let (start, gathered, bytes) = got.into_iter().next().unwrap();
        assert!(
            bytes == postcard::to_allocvec(&whole.world).unwrap(),
            "{what}, {ranks} ranks: the streamed encoding of the world"
        );
        // Read back in pieces on another number of ranks: the same world.
        let m = ranks % 4 + 1;
        let back = Threads::run(m, |comm| {
            let (part, _) = dist::load::read_part(|| Ok(&bytes[..]), comm).unwrap();
            dist::gather_to(&part, Some(0))
        });
        let back = back.into_iter().next().unwrap().unwrap();
        assert_same(
            &whole.world,
            &back,
            &format!("{what}, {ranks} ranks read on {m}"),
        );
        assert_eq!(back.whole(), whole.world.whole(), "{what}: sums");
        assert_eq!(back.nb.disp, whole.world.nb.disp, "{what}: displacements");
        assert_same(&w, &start.unwrap(), &format!("{what}, {ranks} ranks, cut"));
        let gathered = gathered.unwrap();
        eprintln!("{what}: {ranks} ranks {:?}", t.elapsed());
        assert_same(&whole.world, &gathered, &format!("{what}, {ranks} ranks"));
    }
}

#[test]
fn parts_step_like_the_whole_world_3d_hertz_mindlin() {
    let law = LawSpec::Spring(hertz_mindlin(&Material::GLASS_BEADS, 0.3, 0.0));
    check(world(Dim::Three, 1600, law), 300, "3D hertz-mindlin");
}

#[test]
fn parts_step_like_the_whole_world_2d_hertz_mindlin() {
    let law = LawSpec::Spring(hertz_mindlin(&Material::GLASS_BEADS, 0.3, 0.0));
    check(world(Dim::Two, 1800, law), 300, "2D hertz-mindlin");
}

#[test]
fn parts_step_like_the_whole_world_3d_mindlin_deresiewicz() {
    let m = Material::GLASS_BEADS;
    let law = LawSpec::Md(MdLaw::new(m.e_star(), m.g_star(), 0.3, 0.0));
    check(world(Dim::Three, 1600, law), 300, "3D mindlin-deresiewicz");
}

#[test]
fn parts_step_like_the_whole_world_2d_mindlin_deresiewicz() {
    let m = Material::GLASS_BEADS;
    let law = LawSpec::Md(MdLaw::new(m.e_star(), m.g_star(), 0.3, 0.0));
    check(world(Dim::Two, 1800, law), 300, "2D mindlin-deresiewicz");
}

/// The same lattice in a skewed basis (h2 ← h2 + h1, every image index re-expressed): the
/// physical state is unchanged, and the first rebuild reduces the basis again, re-expressing
/// every image and carrying every history through it, in the parts as in the whole world. With 3
/// ranks over 2 chunks, one rank owns nothing.
#[test]
fn parts_follow_a_lattice_reduction_and_ranks_may_own_nothing() {
    let law = LawSpec::Spring(hertz_mindlin(&Material::GLASS_BEADS, 0.3, 0.0));
    let skew = |w: &mut World| {
        let h0 = w.cell.h.col(0);
        *w.cell.h.col_mut(1) += h0;
        for p in w.nb.pairs.iter_mut() {
            p.k[0] -= p.k[1];
        }
        w.nb.pending = true;
        let mut c = w.cell.clone();
        assert_ne!(
            c.reduce(),
            [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
            "the basis is reduced"
        );
    };
    check_with(
        world(Dim::Three, 1000, law),
        200,
        "3D skewed basis",
        &[1, 2, 3],
        skew,
    );
}

/// An uneven packing: dense below the mid-plane of the third axis, a quarter of the spheres kept
/// above. The first rebuild cuts the parts by particle count (the list before it is empty); the
/// work of the new list (one plus the listed pairs of each particle) makes the parts be cut
/// again, so that no rank's work exceeds the best cut's by more than 5 %; and the runs still
/// step bit for bit like the whole world.
#[test]
fn uneven_packings_are_balanced_by_work() {
    let law = LawSpec::Spring(hertz_mindlin(&Material::GLASS_BEADS, 0.3, 0.0));
    let mut dense = program(world(Dim::Three, 8000, law), 6000, 1000.0);
    dense.stages.truncate(1);
    dense.run(&mut Pipeline::new(), &mut Quiet).unwrap();
    let d = dense.world;
    let top = d.cell.h.col(2).z * 0.5;
    let keep: Vec<usize> = (0..d.particles.len())
        .filter(|&i| d.particles.pos[i].z < top || i % 4 == 0)
        .collect();
    let parts = Particles::at_rest(
        keep.iter().map(|&i| d.particles.pos[i]).collect(),
        keep.iter().map(|&i| d.particles.radius[i]).collect(),
    );
    let w = World::new(
        d.cell.clone(),
        parts,
        Material::GLASS_BEADS,
        law,
        d.params.dynamics.clone(),
    );
    let mut whole = program(w.clone(), 100, 50.0);
    whole.run(&mut Pipeline::new(), &mut Quiet).unwrap();
    // The best cut of the whole world's list, by chunks of 512 particles.
    let mut degree = vec![1u64; whole.world.particles.len()];
    for p in &whole.world.nb.pairs {
        degree[p.i as usize] += 1;
        degree[p.j as usize] += 1;
    }
    let chunk_work: Vec<u64> = degree.chunks(512).map(|c| c.iter().sum()).collect();
    let n = degree.len();
    let cut = conbal_core::domain::Partition::from_chunk_work(&chunk_work, 2, 512, n);
    let best = (0..2)
        .map(|r| degree[cut.range(r)].iter().sum::<u64>())
        .max()
        .unwrap();
    let by_count = (0..2)
        .map(|r| {
            degree[r * n.div_ceil(1024) * 512..((r + 1) * n.div_ceil(1024) * 512).min(n)]
                .iter()
                .sum::<u64>()
        })
        .max()
        .unwrap();
    assert!(
        by_count as f64 > 1.08 * best as f64,
        "the packing is uneven: {by_count} vs {best}"
    );
    let got = Threads::run(2, |comm| {
        let mut run = program(dist::split(&w, comm), 100, 50.0);
        run.run(&mut Pipeline::new(), &mut Quiet).unwrap();
        let part = run.world.ranks.part().cloned().unwrap();
        let mut deg = vec![1u64; run.world.particles.len()];
        for p in &run.world.nb.pairs {
            deg[p.i as usize] += 1;
            deg[p.j as usize] += 1;
        }
        let work: u64 = deg[part.own.clone()].iter().sum();
        (dist::gather_to(&run.world, Some(0)), work)
    });
    let most = got.iter().map(|g| g.1).max().unwrap();
    assert!(
        most as f64 <= 1.05 * best as f64,
        "work {most} against the best cut's {best}"
    );
    let gathered = got.into_iter().next().unwrap().0.unwrap();
    assert_same(&whole.world, &gathered, "uneven, 2 ranks");
}

/// Rolling and twisting resistance: the moments of pairs across parts, and their histories
/// carried through distributed rebuilds, step bit for bit like the whole world.
#[test]
fn parts_step_like_the_whole_world_with_rolling_resistance() {
    let m = Material::GLASS_BEADS;
    let res = Some(conbal_core::law::Resistance {
        rolling: 0.3,
        twisting: 0.2,
        rolling_damping: 0.1,
        ..Default::default()
    });
    let law = LawSpec::Spring(hertz_mindlin(&m, 0.3, 0.0)).with_resistance(res);
    check(
        world(Dim::Three, 1600, law),
        300,
        "3D hertz-mindlin + rolling",
    );
    let law = LawSpec::Md(MdLaw::new(m.e_star(), m.g_star(), 0.3, 0.0)).with_resistance(res);
    check(
        world(Dim::Two, 1800, law),
        300,
        "2D mindlin-deresiewicz + rolling",
    );
}

/// A tiling made on the ranks (each its copies and their pairs, no rank the whole) is the tiled
/// whole world: gathered, the same bits, sums and displacements; stepped through rebuilds and
/// migrations, still the same bits as the whole tiled world stepped in one process.
#[test]
fn a_tiling_made_on_the_ranks_is_the_tiled_world() {
    let m = Material::GLASS_BEADS;
    let md = LawSpec::Md(MdLaw::new(m.e_star(), m.g_star(), 0.3, 0.0));
    let hm = LawSpec::Spring(hertz_mindlin(&m, 0.3, 0.0));
    for (dim, n, law, k) in [
        (Dim::Three, 400, hm, [2, 1, 2]),
        (Dim::Two, 500, md, [3, 2, 1]),
    ] {
        let what = format!("{dim:?} tiled {k:?}");
        let mut dense = program(world(dim, n, law), 6000, 1000.0);
        dense.stages.truncate(1);
        dense.run(&mut Pipeline::new(), &mut Quiet).unwrap();
        let base = dense.world;
        assert!(base.measures.contacts > 0, "{what}: contacts to tile");
        let tiled = base.tiled(k).unwrap();
        let mut whole = program(tiled.clone(), 200, 50.0);
        whole.run(&mut Pipeline::new(), &mut Quiet).unwrap();
        assert!(whole.world.nb.rebuilds > 1, "{what}: rebuilds");
        for ranks in 1..=4 {
            let got = Threads::run(ranks, |comm| {
                let part = dist::assemble::tiled(&base, k, comm).unwrap();
                let own = part.ranks.own(part.particles.len()).len();
                // This rank holds the tiled pairs with an owned end, their histories, and as
                // ghosts exactly their other ends.
                let p = part.ranks.part().unwrap();
                let owned: std::collections::BTreeSet<u64> =
                    p.own.clone().map(|i| p.global[i]).collect();
                let keep: Vec<usize> = (0..tiled.nb.pairs.len())
                    .filter(|&q| {
                        let e = &tiled.nb.pairs[q];
                        owned.contains(&(e.i as u64)) || owned.contains(&(e.j as u64))
                    })
                    .collect();
                let global: Vec<Pair> = part
                    .nb
                    .pairs
                    .iter()
                    .map(|e| Pair {
                        i: p.global[e.i as usize] as u32,
                        j: p.global[e.j as usize] as u32,
                        k: e.k,
                    })
                    .collect();
                let expected: Vec<Pair> = keep.iter().map(|&q| tiled.nb.pairs[q]).collect();
                // Checked after the collectives: a rank that failed would leave the others
                // waiting.
                let same = [global == expected, part.law == tiled.law.pick(&keep)];
                let mut held: std::collections::BTreeSet<u64> = global
                    .iter()
                    .flat_map(|e| [e.i as u64, e.j as u64])
                    .collect();
                held.extend(owned.iter().copied());
                let same = [
                    same[0],
                    same[1],
                    held.into_iter().eq(p.global.iter().copied()),
                ];
                let start = dist::gather_to(&part, Some(0));
                let mut run = program(part, 200, 50.0);
                run.run(&mut Pipeline::new(), &mut Quiet).unwrap();
                (start, dist::gather_to(&run.world, Some(0)), own, same)
            });
            let at = format!("{what}, {ranks} ranks");
            let owned: usize = got.iter().map(|g| g.2).sum();
            assert_eq!(owned, tiled.particles.len(), "{at}: owned");
            for (r, g) in got.iter().enumerate() {
                assert_eq!(
                    g.3,
                    [true; 3],
                    "{at}, rank {r}: the tiled pairs with an owned end, their histories, the ghosts"
                );
            }
            let (start, end, _, _) = got.into_iter().next().unwrap();
            let start = start.unwrap();
            assert_same(&tiled, &start, &format!("{at}, made"));
            assert_eq!(start.whole(), tiled.whole(), "{at}: sums");
            assert_eq!(start.nb.disp, tiled.nb.disp, "{at}: displacements");
            assert_same(&whole.world, &end.unwrap(), &format!("{at}, stepped"));
        }
    }
}
