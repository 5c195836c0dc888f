//! Engine physics: periodicity, stress control, energy balance.

use crate::common::{dynamics, loose};
use conbal_core::contact::*;
use conbal_core::control::{default_integral_gain, ControlSpec, DEFAULT_GAIN};
use conbal_core::law::{hertz_mindlin, NormalModel, SpringLaw, TangentialModel};
use conbal_core::law::{ContactLaw, LawSpec};
use conbal_core::material::Material;
use conbal_core::math::{get, mean_normal, Dim};
use conbal_core::packing::generate;
use conbal_core::program::*;
use conbal_core::state::*;
use conbal_core::step::*;
use glam::{DMat3, DVec3};

/// Per step: the stage, p, and the fraction of the stage done.
struct Record {
    p: Vec<(usize, f64, f64)>,
}
impl Observer for Record {
    fn step(&mut self, run: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        self.p.push((
            run.progress.stage,
            mean_normal(&run.world.measures.stress, run.world.dim()),
            run.stage_fraction().unwrap_or(0.0),
        ));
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

fn end() -> EndRule {
    EndRule {
        stress_tolerance: 0.002,
        unbalanced: 0.005,
        max_steps: Some(2_000_000),
    }
}

fn packed(dim: Dim, n: usize, law: LawSpec, p0: f64, extra: Vec<Stage>) -> Run {
    let spec = loose(dim, n, 5);
    let (cell, parts) = generate(&spec).unwrap();
    let m = Material::GLASS_BEADS;
    let world = World::new(cell, parts, m, law, dynamics());
    let rate = |i: f64| i * (p0 / m.density).sqrt() / 1.25e-3;
    let mut stages = vec![
        Stage {
            name: "compact".into(),
            kind: StageKind::Compact(Compact {
                pressure: p0,
                friction: 0.1,
                target: None,
            }),
            end: EndRule {
                stress_tolerance: 0.01,
                unbalanced: 0.01,
                ..end()
            },
            max_rate: rate(0.02),
            gain: DEFAULT_GAIN,
            integral_gain: default_integral_gain(DEFAULT_GAIN),
        },
        Stage {
            name: "iso".into(),
            kind: StageKind::Isotropic(Isotropic { stress: p0 }),
            end: end(),
            max_rate: rate(1e-3),
            gain: DEFAULT_GAIN,
            integral_gain: default_integral_gain(DEFAULT_GAIN),
        },
    ];
    stages.extend(extra);
    Run {
        world,
        stages,
        progress: Progress::default(),
    }
}

fn hm() -> LawSpec {
    LawSpec::Spring(hertz_mindlin(&Material::GLASS_BEADS, 0.32, 0.0))
}

/// A stage of `kind` at strain rate `rate` (1/s) with the default servo and end rule.
fn servo_stage(name: &str, kind: StageKind, rate: f64) -> Stage {
    Stage {
        name: name.into(),
        kind,
        end: end(),
        max_rate: 10.0 * rate,
        gain: DEFAULT_GAIN,
        integral_gain: default_integral_gain(DEFAULT_GAIN),
    }
}

/// The unit direction of simple shear γ12 in 2D.
fn gamma12() -> DMat3 {
    let mut d = DMat3::ZERO;
    d.x_axis.y = 1.0;
    d.y_axis.x = 1.0;
    normalize_direction(&d, Dim::Two).unwrap()
}

/// Stops a run at the end of stage `.0` (from 1).
struct StopAfter(usize);
impl Observer for StopAfter {
    fn step(&mut self, _: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        Ok(Flow::Continue)
    }
    fn stage_end(
        &mut self,
        _: &Run,
        i: usize,
    ) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        Ok(if i + 1 == self.0 {
            Flow::Stop
        } else {
            Flow::Continue
        })
    }
}

fn shear(dim: Dim, p0: f64, strain: f64) -> Stage {
    let mut d = DMat3::ZERO;
    d.x_axis.x = 1.0;
    d.y_axis.y = -1.0;
    let rate = 2e-3 * (p0 / 2500.0f64).sqrt() / 1.25e-3;
    let kind = StageKind::Shear(Shear {
        direction: normalize_direction(&d, dim).unwrap(),
        mean_stress: p0,
        strain,
        rate,
        simple: false,
    });
    servo_stage("shear", kind, rate)
}

/// Control: isotropic compression reaches σ0 within 0.5 % in equilibrium (each normal component)
/// with every shear stress within 0.1 % of σ0, and shear at constant p holds p on average within 0.2 % and at every step after the first
/// 0.05 % of strain within 0.5 % (2D and 3D): the proportional–integral servo removes the lag of
/// a proportional one (0.5 % to 3 % above the target at these rates).
#[test]
fn isotropic_target_and_constant_p_shear() {
    for (dim, n) in [(Dim::Two, 200), (Dim::Three, 250)] {
        let p0 = 132e3;
        let mut run = packed(dim, n, hm(), p0, vec![shear(dim, p0, 0.005)]);
        let mut rec = Record { p: Vec::new() };
        // Run the compaction and isotropic stages, then inspect the isotropic end state.
        let mut pipe = Pipeline::new();
        run.run(&mut pipe, &mut StopAfter(2)).unwrap();
        assert_eq!(run.progress.ended[1].reason, EndReason::StressTarget);
        for a in 0..dim.n() {
            let s = get(&run.world.measures.stress, a, a);
            assert!(
                (s / p0 - 1.0).abs() <= 0.005,
                "{dim:?}: σ{a}{a} = {s} vs σ0 = {p0}"
            );
        }
        assert!(run.world.measures.unbalanced <= 0.005);
        // Isotropic means no shear stress either: every shear component within 1e-3 of p
        // (a random packing is left with σ12/p of a few per cent by its generation otherwise).
        let s = &run.world.measures.stress;
        for (a, b) in [(0, 1), (0, 2), (1, 2)] {
            if b < dim.n() {
                assert!(
                    get(s, a, b).abs() <= 1e-3 * p0,
                    "{dim:?}: σ{a}{b}/p = {}",
                    get(s, a, b) / p0
                );
            }
        }
        run.run(&mut pipe, &mut rec).unwrap();
        assert!(run.finished());
        let strain = 0.005;
        let errors: Vec<f64> = rec
            .p
            .iter()
            .filter(|(st, _, f)| *st == 2 && f * strain >= 5e-4)
            .map(|(_, p, _)| p / p0 - 1.0)
            .collect();
        assert!(errors.len() > 100, "{dim:?}: {} steps", errors.len());
        let mean = errors.iter().sum::<f64>() / errors.len() as f64;
        let worst = errors.iter().fold(0.0f64, |m, e| m.max(e.abs()));
        assert!(mean.abs() < 0.002, "{dim:?}: mean p error {mean}");
        assert!(worst < 0.005, "{dim:?}: p deviates by {worst} in a step");
    }
}

/// Per step of the last stage: the normal stresses and the largest strain component since the
/// stage start.
struct Targets {
    rows: Vec<([f64; 3], f64)>,
    stage: usize,
}
impl Observer for Targets {
    fn step(&mut self, run: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        if run.progress.stage == self.stage {
            let s = &run.world.measures.stress;
            let d = run.stage_strain();
            let big = (0..3)
                .flat_map(|a| (0..3).map(move |b| (a, b)))
                .map(|(a, b)| get(&d, a, b).abs())
                .fold(0.0, f64::max);
            self.rows
                .push(([get(s, 0, 0), get(s, 1, 1), get(s, 2, 2)], big));
        }
        Ok(Flow::Continue)
    }
}

/// Mean and largest relative error of `value(row)` against `target` after 0.05 % of strain.
fn target_errors(
    rows: &[([f64; 3], f64)],
    value: impl Fn(&[f64; 3]) -> f64,
    target: f64,
) -> (f64, f64) {
    let e: Vec<f64> = rows
        .iter()
        .filter(|(_, big)| *big >= 5e-4)
        .map(|(s, _)| value(s) / target - 1.0)
        .collect();
    assert!(e.len() > 100, "{} steps after 0.05 % of strain", e.len());
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    (mean, e.iter().fold(0.0f64, |m, x| m.max(x.abs())))
}

/// Servo accuracy at the inertial number 2e-3: the stress targets of a 3D `strain` stage (ε11
/// imposed, σ22 = σ33 = σ0) and p of a 2D cyclic stage (400 spheres, two reversals and back to
/// zero) are held on average within 0.2 % and at every step after the first 0.05 % of strain
/// within 0.5 % (the strain stage) and 0.6 % (the cyclic stage's reversals). A proportional servo
/// at the former gain 0.05 misses both: σ22 10 % high on average, p 1.6 % off after a reversal.
#[test]
fn strain_and_cyclic_stages_hold_their_stress_targets() {
    let p0 = 100e3;
    let rate = 2e-3 * (p0 / 2500.0f64).sqrt() / 1.25e-3;
    let stage = |kind: StageKind| servo_stage("servo", kind, rate);
    let mut stress = [None; 6];
    stress[1] = Some(p0);
    stress[2] = Some(p0);
    let strain = stage(StageKind::Strain(StrainPath {
        increments: [0.003, 0.0, 0.0, 0.0, 0.0, 0.0],
        stress,
        rate,
    }));
    let mut run = packed(Dim::Three, 250, hm(), p0, vec![strain]);
    let mut t = Targets {
        rows: Vec::new(),
        stage: 2,
    };
    run.run(&mut Pipeline::new(), &mut t).unwrap();
    for c in [1, 2] {
        let (mean, worst) = target_errors(&t.rows, |s| s[c], p0);
        let k = c + 1;
        assert!(mean.abs() < 0.002, "σ{k}{k}: mean error {mean}");
        assert!(worst < 0.005, "σ{k}{k}: error {worst} in a step");
    }

    let mut d = DMat3::ZERO;
    d.x_axis.x = 1.0;
    d.y_axis.y = -1.0;
    let cyclic = stage(StageKind::Cyclic(Cyclic {
        direction: normalize_direction(&d, Dim::Two).unwrap(),
        mean_stress: p0,
        undrained: false,
        until_ru: None,
        until_double_amplitude: None,
        amplitude: CyclicAmplitude::Strain(0.002),
        cycles: 1,
        rate,
        simple: false,
    }));
    let mut run = packed(Dim::Two, 400, hm(), p0, vec![cyclic]);
    let mut t = Targets {
        rows: Vec::new(),
        stage: 2,
    };
    run.run(&mut Pipeline::new(), &mut t).unwrap();
    let (mean, worst) = target_errors(&t.rows, |s| 0.5 * (s[0] + s[1]), p0);
    assert!(mean.abs() < 0.002, "cyclic p: mean error {mean}");
    // The worst single step is at a reversal, where the imposed strain turns at once: 0.51 % on
    // this packing (0.3–0.5 % on others), against 1.6 % for the former proportional servo.
    assert!(worst < 0.006, "cyclic p: error {worst} in a step");
}

/// Undrained (constant-volume) cyclic shear: the volume stays at its stage-start value to
/// round-off (the imposed rate is deviatoric and nothing else moves), the shear goes through its
/// cycles and back, and p is free: it falls as the loose packing tries to contract (positive pore
/// pressure ratio ru = 1 − p/p0), the mechanism of liquefaction.
#[test]
fn undrained_cyclic_shear_holds_the_volume_and_frees_p() {
    let p0 = 100e3;
    let rate = 1e-3 * (p0 / 2500.0f64).sqrt() / 1.25e-3;
    let cyclic = undrained_stage(rate, None);
    let mut run = packed(Dim::Two, 200, hm(), p0, vec![cyclic]);
    let mut t = Targets {
        rows: Vec::new(),
        stage: 2,
    };
    let mut pipe = Pipeline::new();
    run.run(&mut pipe, &mut StopAfter(2)).unwrap();
    let (v0, s0, e0) = (
        run.world.cell.volume(),
        run.world.measures.stress,
        run.world.strain,
    );
    let p_start = 0.5 * (get(&s0, 0, 0) + get(&s0, 1, 1));
    run.run(&mut pipe, &mut t).unwrap();
    assert!(run.finished());
    // The strain measure's trace stays zero to round-off; the cell's volume drifts at second
    // order, (γ̇ Δt)² per step of the explicit update H ← (I + L Δt) H (some 1e-8 here).
    let strain = run.world.strain - e0;
    let ev = get(&strain, 0, 0) + get(&strain, 1, 1);
    assert!(ev.abs() < 1e-14, "volumetric strain {ev}");
    let v1 = run.world.cell.volume();
    assert!(
        (v1 / v0 - 1.0).abs() < 1e-7,
        "volume changed by {}",
        v1 / v0 - 1.0
    );
    assert!(
        get(&strain, 0, 1).abs() < 1e-4,
        "back to zero shear: {}",
        get(&strain, 0, 1)
    );
    let p_end = 0.5 * (t.rows.last().unwrap().0[0] + t.rows.last().unwrap().0[1]);
    let ru = 1.0 - p_end / p_start;
    assert!(ru > 0.01, "p must fall under undrained cycles: ru = {ru}");
    assert!(ru < 1.0, "p stays positive: ru = {ru}");
    // `until`: the same cycles end at the step where ru first reaches half of that.
    let limit = 0.5 * ru;
    let mut run = packed(
        Dim::Two,
        200,
        hm(),
        p0,
        vec![undrained_stage(rate, Some(limit))],
    );
    run.run(&mut Pipeline::new(), &mut Record { p: Vec::new() })
        .unwrap();
    assert!(run.finished());
    let reason = run.progress.ended.last().unwrap().reason.clone();
    assert_eq!(reason, EndReason::PorePressureRatio);
    let s = &run.world.measures.stress;
    let ru_end = 1.0 - 0.5 * (get(s, 0, 0) + get(s, 1, 1)) / p_start;
    assert!(ru_end >= limit, "ended at ru = {ru_end} < {limit}");
}

/// Records, per leg of a cyclic stage (stage index `.0`, from 0), the extreme shear stress along
/// the direction (Pa) and the strain along it.
struct Legs(usize, DMat3, Vec<(usize, f64, f64)>);
impl Observer for Legs {
    fn step(&mut self, run: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        if run.progress.stage == self.0 {
            let w = &run.world;
            let tau = shear_stress_along(&w.measures.stress, &self.1, w.dim());
            let xi = strain_along(&run.stage_strain(), &self.1, w.dim());
            self.2.push((run.progress.leg, tau, xi));
        }
        Ok(Flow::Continue)
    }
}

/// Stress-controlled undrained cycles: every leg reverses once τ12 has reached the amplitude
/// τa = CSR p0, overshooting by no more than the stress change of a few steps (2 % of τa: at
/// the inertial number 1e-3 a step changes τ by ~0.1 % of τa), the last leg ends at τ = 0, and
/// `until.double_amplitude_strain` ends the stage at the first step whose strain from the last
/// reversal reaches the limit.
#[test]
fn stress_controlled_cycles_reverse_at_the_stress_amplitude() {
    let p0 = 100e3;
    let rate = 1e-3 * (p0 / 2500.0f64).sqrt() / 1.25e-3;
    let csr = 0.1;
    let cyc = |until: Option<f64>| {
        let kind = StageKind::Cyclic(Cyclic {
            direction: gamma12(),
            mean_stress: 0.0,
            undrained: true,
            until_ru: None,
            until_double_amplitude: until,
            amplitude: CyclicAmplitude::MeanStressRatio(csr),
            cycles: 3,
            rate,
            simple: true,
        });
        servo_stage("stress-cycles", kind, rate)
    };
    let mut run = packed(Dim::Two, 200, hm(), p0, vec![cyc(None)]);
    let mut pipe = Pipeline::new();
    run.run(&mut pipe, &mut StopAfter(2)).unwrap();
    let s = &run.world.measures.stress;
    let tau_a = csr * 0.5 * (get(s, 0, 0) + get(s, 1, 1));
    let mut legs = Legs(2, gamma12(), Vec::new());
    run.run(&mut pipe, &mut legs).unwrap();
    assert_eq!(
        run.progress.ended.last().unwrap().reason,
        EndReason::StressTarget
    );
    let mut double = 0.0f64;
    for leg in 0..6 {
        // The step that reaches the amplitude is the first recorded under the next leg.
        let first_next = legs.2.iter().position(|r| r.0 == leg + 1).unwrap();
        let t: Vec<(f64, f64)> = legs.2[..=first_next]
            .iter()
            .filter(|r| r.0 >= leg)
            .map(|r| (r.1, r.2))
            .collect();
        let peak = if leg % 2 == 0 {
            t.iter().map(|r| r.0).fold(f64::MIN, f64::max)
        } else {
            -t.iter().map(|r| r.0).fold(f64::MAX, f64::min)
        };
        assert!(
            peak >= tau_a && peak <= 1.02 * tau_a,
            "leg {leg}: peak τ {peak} against τa {tau_a}"
        );
        let (lo, hi) = t
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), r| (l.min(r.1), h.max(r.1)));
        double = double.max(hi - lo);
    }
    let w = &run.world;
    let end = shear_stress_along(&w.measures.stress, &gamma12(), w.dim());
    assert!(
        end >= 0.0 && end < 0.02 * tau_a,
        "last leg ends at τ = {end}"
    );
    // The same cycles with a double-amplitude limit at half the largest leg's strain range.
    let limit = 0.5 * double;
    let mut run = packed(Dim::Two, 200, hm(), p0, vec![cyc(Some(limit))]);
    run.run(&mut pipe, &mut StopAfter(2)).unwrap();
    let mut legs = Legs(2, gamma12(), Vec::new());
    run.run(&mut pipe, &mut legs).unwrap();
    assert_eq!(
        run.progress.ended.last().unwrap().reason,
        EndReason::DoubleAmplitudeStrain
    );
    let (start, _) = run.stage_start(3);
    let xi_end = strain_along(&(run.world.strain - start), &gamma12(), Dim::Two);
    // The reversal step is the first recorded under its new leg.
    let leg = legs.2.last().unwrap().0;
    let reversal = legs.2.iter().find(|r| r.0 == leg).map_or(0.0, |r| r.2);
    let before = legs.2.last().unwrap().2;
    let reversal = if leg == 0 { 0.0 } else { reversal };
    assert!((xi_end - reversal).abs() >= limit, "ended before the limit");
    assert!((before - reversal).abs() < limit, "went on past the limit");
}

/// Three undrained cycles of ±0.3 % γ12, ending at the pore pressure ratio `until` if given.
fn undrained_stage(rate: f64, until: Option<f64>) -> Stage {
    let kind = StageKind::Cyclic(Cyclic {
        direction: gamma12(),
        mean_stress: 0.0,
        undrained: true,
        until_ru: until,
        until_double_amplitude: None,
        amplitude: CyclicAmplitude::Strain(0.003),
        cycles: 3,
        rate,
        simple: false,
    });
    servo_stage("undrained", kind, rate)
}

/// Periodicity: shifting every particle by a cell vector or relabelling them changes the stress only
/// by round-off (relative 1e-9: overlaps are differences of coordinates ~1e3 times larger), and a
/// contact across the boundary gives the same force as the same contact inside the cell.
#[test]
fn periodic_invariances() {
    let mut run = packed(Dim::Three, 120, hm(), 100e3, vec![]);
    run.run(&mut Pipeline::new(), &mut Record { p: Vec::new() })
        .unwrap();
    let base = run.world.clone();
    let stress_of = |w: &World| {
        let mut w = w.clone();
        w.nb.pending = true;
        w.control = conbal_core::control::ControlSpec::fixed();
        Pipeline::new().step(&mut w).unwrap();
        w.measures.stress
    };
    let s0 = stress_of(&base);
    let rel = |a: &DMat3, b: &DMat3| {
        let d = *a - *b;
        conbal_core::math::ddot(&d, &d).sqrt() / conbal_core::math::ddot(b, b).sqrt()
    };
    let mut shifted = base.clone();
    let shift = base.cell.h.x_axis - 2.0 * base.cell.h.z_axis;
    for x in shifted.particles.pos.iter_mut() {
        *x += shift;
    }
    shifted.nb.pairs.clear();
    shifted.law = ContactLaw::new(shifted.law.spec());
    let mut fresh = base.clone();
    fresh.nb.pairs.clear();
    fresh.law = ContactLaw::new(fresh.law.spec());
    // Histories are cleared in both, so only geometry and normal forces compare.
    let sf = stress_of(&fresh);
    assert!(rel(&stress_of(&shifted), &sf) < 1e-9);
    // Relabel: reverse the particle order.
    let mut rev = fresh.clone();
    rev.particles.pos.reverse();
    rev.particles.vel.reverse();
    rev.particles.spin.reverse();
    rev.particles.radius.reverse();
    rev.mass.reverse();
    rev.inertia.reverse();
    assert!(rel(&stress_of(&rev), &sf) < 1e-9);
    assert!(
        rel(&s0, &sf) < 0.2,
        "tangential forces are a minority of the stress"
    );

    // Two spheres: across the boundary vs inside.
    let m = Material::GLASS_BEADS;
    let two = |x1: DVec3, x2: DVec3| {
        let cell = conbal_core::state::Cell::orthogonal(Dim::Three, DVec3::splat(10e-3), 0.0);
        let mut w = World::new(
            cell,
            Particles::at_rest(vec![x1, x2], vec![1e-3, 1e-3]),
            m,
            hm(),
            dynamics(),
        );
        w.particles.vel[1] = DVec3::new(0.0, 1e-3, 0.0);
        let mut p = Pipeline::new();
        // A free pair separates within about ten steps: compare after three.
        for _ in 0..3 {
            p.step(&mut w).unwrap();
        }
        w.measures.stress
    };
    let d = DVec3::new(1.999e-3, 0.0, 0.0);
    let inside = two(
        DVec3::new(5e-3, 5e-3, 5e-3),
        DVec3::new(5e-3, 5e-3, 5e-3) + d,
    );
    let across = two(
        DVec3::new(9.5e-3, 5e-3, 5e-3),
        DVec3::new(9.5e-3, 5e-3, 5e-3) + d - DVec3::new(10e-3, 0.0, 0.0),
    );
    assert!(rel(&across, &inside) < 1e-9, "{across:?} vs {inside:?}");
    assert!(
        get(&inside, 0, 1).abs() > 0.0,
        "the pair carries a tangential force"
    );
}

/// Worst relative deviation of kinetic + elastic energy over `steps` steps.
/// The first step is not counted: it releases the tangential springs left by the frictional
/// packing (their energy goes at once when μ becomes 0).
/// Measured: 0.16 % retuned, 0.14 % at the fixed step, 0.036 % at half of it (ratio 3.8).
fn energy_error(mut w: conbal_core::state::World, steps: usize) -> f64 {
    let mut p = Pipeline::new();
    w.retune();
    p.step(&mut w).unwrap();
    let mut totals = Vec::new();
    for _ in 0..steps {
        let el = w.elastic_energy();
        p.step(&mut w).unwrap();
        totals.push(el + w.energy.kinetic);
    }
    let first = totals[0];
    totals
        .iter()
        .map(|t| (t / first - 1.0).abs())
        .fold(0.0, f64::max)
}

/// Energy: without friction and damping, kinetic + elastic energy is conserved. Central
/// differences are symplectic at a fixed step: the error stays bounded and scales as dt², so
/// halving a fixed step must cut it about fourfold (we require > 2.5× to leave room for the chaotic
/// trajectories). With the step re-estimated from the contact stiffnesses every 100 steps (the
/// default, safety 0.5) it must stay within 0.5 %.
#[test]
fn energy_conserved_without_dissipation() {
    let mut run = packed(Dim::Three, 120, hm(), 100e3, vec![]);
    run.run(&mut Pipeline::new(), &mut Record { p: Vec::new() })
        .unwrap();
    let mut w = run.world.clone();
    w.law.set_friction(0.0);
    w.params.dynamics.local_damping = 0.0;
    w.control = conbal_core::control::ControlSpec::fixed();
    // Kick the particles: kinetic energy comparable to the stored energy.
    let e0 = w.elastic_energy();
    let mut s = 1u64;
    for v in w.particles.vel.iter_mut() {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let u = |k: u64| ((s >> k) & 0xffff) as f64 / 65535.0 - 0.5;
        *v = DVec3::new(u(0), u(16), u(32));
    }
    let ke: f64 = w
        .particles
        .vel
        .iter()
        .zip(&w.mass)
        .map(|(v, m)| 0.5 * m * v.length_squared())
        .sum();
    let scale = (e0 / ke).sqrt();
    for v in w.particles.vel.iter_mut() {
        *v *= scale;
    }
    // The new velocities are those of a fresh start at −dt/2, not the end of the last step.
    w.dt_prev = 0.0;
    let retuned = energy_error(w.clone(), 5000);
    assert!(retuned < 5e-3, "energy error with retuned dt: {retuned}");
    let dt = w.dt;
    let mut fixed = w.clone();
    fixed.params.dynamics.time_step = conbal_core::state::TimeStep::Fixed(dt);
    let coarse = energy_error(fixed.clone(), 5000);
    fixed.params.dynamics.time_step = conbal_core::state::TimeStep::Fixed(0.5 * dt);
    let fine = energy_error(fixed, 10000);
    assert!(coarse < 5e-3, "energy error at fixed dt: {coarse}");
    assert!(
        coarse / fine > 2.5,
        "not second order: {coarse} at dt, {fine} at dt/2"
    );
}

/// Energy: with friction and damping, boundary work = stored elastic + kinetic + dissipated within
/// 1 % (linear law, whose stored energy is exact), over compaction, isotropic hold and shear.
#[test]
fn energy_balance_with_friction() {
    let law = linear();
    let p0 = 100e3;
    let mut run = packed(Dim::Two, 150, law, p0, vec![shear(Dim::Two, p0, 0.01)]);
    run.run(&mut Pipeline::new(), &mut Record { p: Vec::new() })
        .unwrap();
    assert_energy_balance(&run.world, 0.05, "linear");
}

/// The linear law of the energy tests: constant stiffnesses, whose stored energy is exact.
fn linear() -> LawSpec {
    LawSpec::Spring(SpringLaw {
        normal: NormalModel::Linear { stiffness: 2e6 },
        tangential: TangentialModel::Linear { stiffness: 1.5e6 },
        friction: 0.32,
        viscous_damping: 0.0,
    })
}

/// Boundary work = stored elastic + kinetic + dissipated (rolling slip included) within 1 %,
/// with friction doing at least `min_friction` of the work (so that the test exercises it).
fn assert_energy_balance(w: &World, min_friction: f64, label: &str) {
    let e = &w.energy;
    let out = w.elastic_energy() + e.kinetic + e.friction + e.local_damping + e.viscous + e.rolling;
    assert!(
        e.friction > min_friction * e.boundary_work,
        "{label}: friction must matter in this test"
    );
    assert!(
        (out / e.boundary_work - 1.0).abs() < 0.01,
        "{label}: work {} vs stored + dissipated {}",
        e.boundary_work,
        out
    );
}

/// The `mindlin-deresiewicz` law in the engine, 2D and 3D, with and without rotation: boundary
/// work = stored (Hertz + tangential springs) + kinetic + dissipated within 1 % over compaction,
/// isotropic hold and constant-p shear (measured 1.5e-4 in 2D, 1.7e-4 in 3D), and p held within 1 %.
#[test]
fn mindlin_deresiewicz_in_the_engine() {
    let m = Material::GLASS_BEADS;
    for (dim, rotation) in [(Dim::Two, true), (Dim::Three, false)] {
        let law = LawSpec::Md(conbal_core::law::mindlin_deresiewicz::MdLaw::new(
            m.e_star(),
            m.g_star(),
            0.32,
            0.0,
        ));
        let p0 = 100e3;
        let mut run = packed(dim, 150, law, p0, vec![shear(dim, p0, 0.01)]);
        run.world.params.dynamics.rotation = rotation;
        run.run(&mut Pipeline::new(), &mut Record { p: Vec::new() })
            .unwrap();
        let w = &run.world;
        assert_energy_balance(w, 0.02, &format!("{dim:?}"));
        let p = mean_normal(&w.measures.stress, dim);
        assert!((p / p0 - 1.0).abs() < 0.01, "{dim:?}: p = {p}");
    }
}

/// Renumbering at a rebuild (Morton order) keeps every contact and its history: keyed by input
/// labels, oriented from the lower label, the same contacts carry bit-identical tangential forces
/// before and after a forced rebuild, although particles (and the ends of pairs) changed index.
#[test]
fn renumbering_keeps_contacts_and_histories() {
    let mut run = packed(Dim::Three, 150, hm(), 100e3, vec![]);
    run.run(&mut Pipeline::new(), &mut Record { p: Vec::new() })
        .unwrap();
    let mut w = run.world.clone();
    // Scramble the order so that the rebuild must move particles and swap pair ends.
    let n = w.particles.len();
    let perm: Vec<usize> = (0..n).map(|k| (k * 37 + 11) % n).collect();
    assert_eq!(
        {
            let mut s = perm.clone();
            s.sort();
            s
        },
        (0..n).collect::<Vec<_>>()
    );
    let contacts = |w: &World| {
        let id = &w.particles.id;
        let mut v = Vec::new();
        w.for_each_contact(|c| {
            let (a, b) = (id[c.pair.i as usize], id[c.pair.j as usize]);
            let (key, ft) = if a < b {
                ((a, b), c.ft)
            } else {
                ((b, a), -c.ft)
            };
            v.push((key, [ft.x, ft.y, ft.z], c.overlap));
        });
        v.sort_by_key(|x| x.0);
        v
    };
    let before = contacts(&w);
    assert!(before.iter().any(|c| c.1 != [0.0; 3]), "histories to carry");
    // Apply the scramble as a relabelling of the arrays; histories follow by a rebuild from a
    // list expressed in the scrambled numbering.
    let inv = {
        let mut inv = vec![0usize; n];
        for (new, &old) in perm.iter().enumerate() {
            inv[old] = new;
        }
        inv
    };
    let p = w.particles.clone();
    for (new, &old) in perm.iter().enumerate() {
        w.particles.pos[new] = p.pos[old];
        w.particles.vel[new] = p.vel[old];
        w.particles.spin[new] = p.spin[old];
        w.particles.radius[new] = p.radius[old];
        w.particles.id[new] = p.id[old];
        w.mass[new] = run.world.mass[old];
        w.inertia[new] = run.world.inertia[old];
    }
    let ContactLaw::Spring { hist: h, .. } = &mut w.law else {
        panic!("spring law expected")
    };
    let mut keyed: Vec<(Pair, conbal_core::law::SpringHistory)> =
        w.nb.pairs
            .iter()
            .zip(h.iter())
            .map(|(q, hh)| {
                let (a, b) = (inv[q.i as usize] as u32, inv[q.j as usize] as u32);
                if a < b {
                    (Pair { i: a, j: b, k: q.k }, *hh)
                } else {
                    let k = [-q.k[0], -q.k[1], -q.k[2]];
                    let mut m = *hh;
                    m.ft = -m.ft;
                    (Pair { i: b, j: a, k }, m)
                }
            })
            .collect();
    keyed.sort_by_key(|x| x.0);
    w.nb.pairs = keyed.iter().map(|x| x.0).collect();
    *h = keyed.iter().map(|x| x.1).collect();
    let same =
        |a: &[((u32, u32), [f64; 3], f64)], b: &[((u32, u32), [f64; 3], f64)], what: &str| {
            assert_eq!(a.len(), b.len(), "{what}: contact count");
            for (x, y) in a.iter().zip(b) {
                assert_eq!(x.0, y.0, "{what}: contact");
                assert_eq!(x.1, y.1, "{what}: history of contact {:?}", x.0);
                assert!((x.2 - y.2).abs() < 1e-15, "{what}: overlap of {:?}", x.0);
            }
        };
    same(&contacts(&w), &before, "scrambled");
    conbal_core::step::Pipeline::new().rebuild(&mut w);
    assert_ne!(
        w.particles.id,
        (0..n as u32)
            .map(|k| perm[k as usize] as u32)
            .collect::<Vec<_>>(),
        "the rebuild renumbered the particles"
    );
    same(&contacts(&w), &before, "renumbered");
}

/// Large simple shear: after an affine shear γ12 = 1.3 of a packed 2D cell (and 0.9 of a 3D one),
/// a rebuild reduces the cell basis and finds exactly the contacts of a brute-force search over
/// all images of the sheared (unreduced) lattice, with the same overlaps to 1e-15 m (round-off of
/// millimetre coordinates re-expressed in another basis: about 10 ulp of 1 mm).
#[test]
fn large_shear_reduces_cell_and_keeps_contacts() {
    for (dim, n, gamma) in [(Dim::Two, 200, 1.3), (Dim::Three, 150, 0.9)] {
        let mut run = packed(dim, n, hm(), 100e3, vec![]);
        run.run(&mut Pipeline::new(), &mut Record { p: Vec::new() })
            .unwrap();
        let mut w = run.world.clone();
        let mut f = DMat3::IDENTITY;
        f.y_axis.x = gamma;
        // Compress slightly too, so that the sheared state has many contacts.
        w.cell.h = f * w.cell.h * 0.999;
        for x in w.particles.pos.iter_mut() {
            *x = f * *x * 0.999;
            if dim == Dim::Two {
                x.z = 0.0;
            }
        }
        let unreduced = w.cell.clone();
        let (pos, rad) = (w.particles.pos.clone(), w.particles.radius.clone());
        let mut brute = Vec::new();
        let r = 4;
        let kz = if dim == Dim::Three { r } else { 0 };
        for i in 0..pos.len() {
            for j in i..pos.len() {
                for a in -r..=r {
                    for b in -r..=r {
                        for c in -kz..=kz {
                            if i == j && (a, b, c) <= (0, 0, 0) {
                                continue;
                            }
                            let k = glam::IVec3::new(a, b, c);
                            let d = (pos[j] + unreduced.shift(k) - pos[i]).length();
                            let ov = rad[i] + rad[j] - d;
                            if ov > 0.0 {
                                brute.push(ov);
                            }
                        }
                    }
                }
            }
        }
        w.nb.pending = true;
        conbal_core::step::Pipeline::new().rebuild(&mut w);
        let mut found = Vec::new();
        w.for_each_contact(|c| found.push(c.overlap));
        brute.sort_by(f64::total_cmp);
        found.sort_by(f64::total_cmp);
        assert!(brute.len() > n, "{dim:?}: contacts {}", brute.len());
        assert_eq!(found.len(), brute.len(), "{dim:?}: contact count");
        for (a, b) in found.iter().zip(&brute) {
            assert!((a - b).abs() < 1e-15, "{dim:?}: overlap {a} vs {b}");
        }
        let h = w.cell.h;
        assert!(
            (h.y_axis.dot(h.x_axis) / h.x_axis.length_squared()).abs() <= 0.5 + 1e-12,
            "{dim:?}: cell not reduced"
        );
        assert!(w.cell.widths().min_element() > unreduced.widths().min_element());
        assert!((w.cell.volume() / unreduced.volume() - 1.0).abs() < 1e-12);
    }
}

/// A pipeline keeps per-pair scratch between steps (which pairs touched, their outputs). Reused on
/// a different state of the world (an earlier copy, as a program going back to a saved state
/// does), it must give the same histories and steps bit for bit as a fresh pipeline. The packing is shaken hard (1 m/s, about one overlap per step) so
/// that contacts open at the first step of the copy.
#[test]
fn reused_pipeline_equals_a_fresh_one() {
    const STEPS: usize = 20;
    let p0 = 100e3;
    let mut run = packed(Dim::Three, 150, hm(), p0, vec![shear(Dim::Three, p0, 0.01)]);
    run.run(&mut Pipeline::new(), &mut Record { p: Vec::new() })
        .unwrap();
    let mut base = run.world.clone();
    for (i, v) in base.particles.vel.iter_mut().enumerate() {
        let x = i as f64;
        *v = DVec3::new(x.sin(), (1.3 * x).cos(), (2.1 * x).sin());
    }
    // One step first, for the neighbour rebuild the run may have left pending.
    Pipeline::new().step(&mut base).unwrap();
    let bits = |w: &World| {
        let mut v: Vec<u64> = w
            .particles
            .pos
            .iter()
            .flat_map(|x| x.to_array())
            .map(f64::to_bits)
            .collect();
        v.extend(w.measures.stress.to_cols_array().map(f64::to_bits));
        v
    };
    let mut pipe = Pipeline::new();
    let mut a = base.clone();
    for _ in 0..STEPS {
        pipe.step(&mut a).unwrap();
    }
    // The same pipeline, back at the start, against a fresh one: the histories after the first
    // step (where stale flags from `a` would keep those of contacts that just opened), then the
    // states.
    let mut b = base.clone();
    let mut c = base.clone();
    let mut fresh = Pipeline::new();
    pipe.step(&mut b).unwrap();
    fresh.step(&mut c).unwrap();
    assert!(b.law == c.law, "histories differ after the first step");
    for _ in 1..STEPS {
        pipe.step(&mut b).unwrap();
        fresh.step(&mut c).unwrap();
    }
    assert_eq!(
        a.nb.rebuilds, base.nb.rebuilds,
        "no rebuild in the steps compared"
    );
    assert_ne!(a.measures.contacts, base.measures.contacts);
    assert_eq!(bits(&b), bits(&c));
    assert_eq!(bits(&a), bits(&c));
}

/// Structural checks of a state read from outside (`Run::check`): a run in progress passes; each
/// kind of damage that would make the engine index out of range or compute with non-finite
/// numbers is refused, naming what is wrong.
#[test]
fn damaged_states_are_refused() {
    let mut run = packed(Dim::Two, 120, hm(), 100e3, vec![]);
    run.run(&mut Pipeline::new(), &mut StopAfter(1)).unwrap();
    assert!(run.world.nb.pairs.len() > 100);
    run.check().unwrap();
    let n = run.world.particles.len() as u32;
    type Damage = Box<dyn Fn(&mut Run)>;
    let damaged: Vec<(&str, Damage)> = vec![
        ("pair 3", Box::new(move |r| r.world.nb.pairs[3].j = n + 7)),
        ("not sorted", Box::new(|r| r.world.nb.pairs.swap(1, 2))),
        (
            "contact histories for",
            Box::new(|r| {
                let ContactLaw::Spring { hist, .. } = &mut r.world.law else {
                    unreachable!()
                };
                hist.pop();
            }),
        ),
        (
            "non-finite position",
            Box::new(|r| r.world.particles.vel[5].x = f64::NAN),
        ),
        ("label", Box::new(|r| r.world.particles.id[4] = 0)),
        ("radius", Box::new(|r| r.world.particles.radius[2] = -1.0)),
        ("masses for", Box::new(|r| r.world.mass.truncate(10))),
        ("time step", Box::new(|r| r.world.dt = f64::INFINITY)),
        ("cell matrix", Box::new(|r| r.world.cell.h.x_axis.x = 0.0)),
        ("of a programme", Box::new(|r| r.progress.stage = 9)),
    ];
    for (what, damage) in damaged {
        let mut r = run.clone();
        damage(&mut r);
        let e = r.check().expect_err(what).to_string();
        assert!(e.contains(what), "{what}: {e}");
    }
}

/// A run that blows up stops with an error naming the step and the particle, while its state is
/// still finite: a packed state stepped with a fixed time step 300 times its stable one.
#[test]
fn runaway_states_stop_the_run() {
    let mut run = packed(Dim::Two, 120, hm(), 100e3, vec![]);
    run.run(&mut Pipeline::new(), &mut StopAfter(1)).unwrap();
    let w = &mut run.world;
    let dt = 300.0 * w.dt;
    w.params.dynamics.time_step = TimeStep::Fixed(dt);
    w.dt = dt;
    let mut pipe = Pipeline::new();
    let err = (0..10_000)
        .find_map(|_| pipe.step(w).err())
        .expect("the run must blow up");
    match err {
        StepError::Runaway {
            label,
            moved,
            limit,
            step,
        } => {
            assert!(moved > limit && (label as usize) < w.particles.len() && step > 0);
            w.check().expect("the state at the stop is finite");
        }
        e => panic!("expected a runaway, got {e}"),
    }
    // A strain rate that would turn the cell inside out in one step stops before anything moves.
    let mut run = packed(Dim::Three, 120, hm(), 100e3, vec![]);
    run.run(&mut Pipeline::new(), &mut StopAfter(1)).unwrap();
    let w = &mut run.world;
    w.control.components[0] = conbal_core::control::Component::Rate(2.0 / w.dt);
    let (h, step) = (w.cell.h, w.step);
    match Pipeline::new().step(w) {
        Err(StepError::Cell { step: s, .. }) => {
            assert_eq!(s, step);
            assert_eq!(w.cell.h, h, "the cell is as it was");
            w.check().expect("the state at the stop is valid");
        }
        r => panic!("expected a cell failure, got {r:?}"),
    }
}

/// A tiled state is the same mechanical state: a sheared packing (tangential histories built up,
/// some sliding) tiled 2 × 2 × 2 in 3D and 3 × 2 in 2D, then stepped with its copy's control,
/// gives K times the contacts and energies and the same stress as the state it was tiled from,
/// and every copy of a particle follows the original shifted by its cell vector. The copies differ
/// only at round-off (their coordinates are offset), so the tolerance is 1e-9 relative after 30
/// steps, far below any physical difference and far above round-off growth in so few steps.
#[test]
fn a_tiled_state_is_the_same_mechanical_state() {
    let m = Material::GLASS_BEADS;
    let md = || {
        LawSpec::Md(conbal_core::law::mindlin_deresiewicz::MdLaw::new(
            m.e_star(),
            m.g_star(),
            0.32,
            0.0,
        ))
    };
    for (dim, law, k) in [(Dim::Three, hm(), [2, 2, 2]), (Dim::Two, md(), [3, 2, 1])] {
        let mut run = packed(dim, 60, law, 100e3, vec![]);
        run.run(&mut Pipeline::new(), &mut Record { p: Vec::new() })
            .unwrap();
        let mut base = run.world.clone();
        let mut c = ControlSpec::fixed();
        c.components[3] = conbal_core::control::Component::Rate(2.0);
        base.control = c;
        let mut pipe = Pipeline::new();
        for _ in 0..300 {
            pipe.step(&mut base).unwrap();
        }
        assert!(base.measures.sliding > 0, "{dim:?}: some contacts slide");
        let mut tiled = base.tiled(k).unwrap();
        let copies = k.iter().product::<usize>();
        assert_eq!(tiled.particles.len(), copies * base.particles.len());
        // The tiled state rebuilds its list (and re-estimates its time step) at its first step:
        // so does the original.
        base.nb.pending = true;
        let mut tp = Pipeline::new();
        for _ in 0..30 {
            pipe.step(&mut base).unwrap();
            tp.step(&mut tiled).unwrap();
        }
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-300);
        assert_eq!(
            tiled.measures.contacts,
            copies * base.measures.contacts,
            "{dim:?}"
        );
        assert_eq!(
            tiled.nb.pairs.len(),
            copies * base.nb.pairs.len(),
            "{dim:?}"
        );
        let s = base.measures.stress;
        let scale = ddot_norm(&s);
        let ds = ddot_norm(&(tiled.measures.stress - s));
        assert!(
            ds < 1e-9 * scale,
            "{dim:?}: stress differs by {ds} of {scale}"
        );
        for (a, b) in [
            (tiled.energy.friction, base.energy.friction),
            (tiled.energy.kinetic, base.energy.kinetic),
            (tiled.energy.boundary_work, base.energy.boundary_work),
        ] {
            assert!(
                rel(a, copies as f64 * b) < 1e-9,
                "{dim:?}: {a} against {copies} × {b}"
            );
        }
        // Copy (a, b, c) of the particle labelled l has label l + N (a + K1 (b + K2 c)); its
        // position, modulo the large cell, is the original's plus H (a, b, c).
        let n = base.particles.len();
        let by_label = |w: &World| {
            let mut v = vec![0usize; w.particles.len()];
            for (i, &l) in w.particles.id.iter().enumerate() {
                v[l as usize] = i;
            }
            v
        };
        let (bl, tl) = (by_label(&base), by_label(&tiled));
        let h_inv = tiled.cell.h.inverse();
        let size = base.cell.h.x_axis.length();
        for copy in 0..copies {
            let v = DVec3::new(
                (copy % k[0]) as f64,
                ((copy / k[0]) % k[1]) as f64,
                (copy / (k[0] * k[1])) as f64,
            );
            for l in 0..n {
                let want = base.particles.pos[bl[l]] + base.cell.h * v;
                let got = tiled.particles.pos[tl[copy * n + l]];
                let mut f = h_inv * (got - want);
                for a in 0..dim.n() {
                    f[a] -= f[a].round();
                }
                let d = (tiled.cell.h * f).length();
                assert!(d < 1e-9 * size, "{dim:?}: copy {copy} of {l} is {d} m off");
            }
        }
    }
}

fn ddot_norm(a: &DMat3) -> f64 {
    (0..3)
        .map(|c| a.col(c).length_squared())
        .sum::<f64>()
        .sqrt()
}

/// Rolling and twisting resistance in the engine (linear law, whose stored energies are exact;
/// 2D and 3D): boundary work = stored (springs and moments) + kinetic + dissipated within 1 %
/// over compaction, isotropic hold and constant-p shear, with rolling slip doing a part of the
/// work; and the moments make the packing stronger: τ/p at the end of the shear exceeds the
/// smooth spheres'.
#[test]
fn rolling_resistance_balances_energy_and_adds_strength() {
    let linear = linear();
    let rolling = linear.with_resistance(Some(conbal_core::law::Resistance {
        rolling: 0.3,
        twisting: 0.3,
        ..Default::default()
    }));
    let p0 = 100e3;
    for dim in [Dim::Two, Dim::Three] {
        let mut ratios = Vec::new();
        for law in [linear, rolling] {
            let mut run = packed(dim, 150, law, p0, vec![shear(dim, p0, 0.02)]);
            run.run(&mut Pipeline::new(), &mut Record { p: Vec::new() })
                .unwrap();
            let w = &run.world;
            let e = &w.energy;
            if law.resistance().is_some() {
                assert!(
                    e.rolling > 0.01 * e.boundary_work,
                    "{dim:?}: rolling slip must matter ({} of {})",
                    e.rolling,
                    e.boundary_work
                );
            } else {
                assert_eq!(e.rolling, 0.0);
            }
            assert_energy_balance(w, 0.05, &format!("{dim:?} {:?}", law.resistance()));
            let s = &w.measures.stress;
            ratios.push(conbal_core::math::tau_invariant(s, dim) / mean_normal(s, dim));
            eprintln!(
                "{dim:?} {:?}: τ/p {:.4}, rolling {:.3e} of work {:.3e}",
                law.resistance().map(|r| r.rolling),
                ratios.last().unwrap(),
                e.rolling,
                e.boundary_work
            );
        }
        assert!(
            ratios[1] > 1.05 * ratios[0],
            "{dim:?}: τ/p with rolling resistance {} vs without {}",
            ratios[1],
            ratios[0]
        );
    }
}
