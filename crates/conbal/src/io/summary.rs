//! `summary.json`: what a run ended with (its state's measures, its stages and how each ended,
//! what they measured, its cost), written at the end of a run or when it stops.

use super::terminal::VOID_RATIO_TOLERANCE;
use super::write_atomic;
use super::writer::Folder;
use anyhow::Result;
use conbal_core::math::{mean_normal, tau_invariant, Dim};
use conbal_core::program::Run;
use conbal_stats::table::Table;

/// What the run itself says of its cost and end.
pub struct RunFacts<'a> {
    /// Wall time (s).
    pub wall: f64,
    /// Worker threads.
    pub threads: usize,
    /// The step pipeline's timings.
    pub profile: &'a conbal_core::step::Profile,
    /// The run was stopped by a signal in its current stage.
    pub interrupted: bool,
    /// Under mpirun: what each rank held and spent (`rank_load`).
    pub rank_load: Option<&'a [crate::ranks::Load]>,
}

/// Writes `summary.json` in the folder `f`: the sums on every rank (collective), the file on the
/// rank that writes the folder.
pub fn write(f: &Folder, run: &Run, facts: &RunFacts) -> Result<()> {
    let rank_load = facts.rank_load;
    let w = &run.world;
    let dim = w.dim();
    // The collective sums first, on every rank; then rank 0 alone writes.
    let totals = w.contact_totals();
    let (cn, cn_mech) = (totals.cn(), totals.cn_mech());
    let grading = conbal_stats::grading(w);
    if !f.root {
        return Ok(());
    }
    let ranks = crate::ranks::comm().map_or(1, |c| c.size());
    // The triaxial stages' peaks and critical states come from their rows of history.csv.
    let table = std::fs::read_to_string(f.dir.join("history.csv"))
        .ok()
        .and_then(|t| conbal_stats::plot::Table::parse(&t, "history.csv").ok());
    let stages = stages(run, table.as_ref(), facts.interrupted);
    let en = &w.energy;
    let j = serde_json::json!({
        "name": f.name,
        "dimension": dim.n(),
        "particles": w.whole().count,
        "contacts": w.measures.contacts,
        "porosity": w.porosity(),
        "void_ratio": w.void_ratio(),
        "void_ratio_limits": w.params.void_ratio_limits,
        "grading": grading,
        "p": mean_normal(&w.measures.stress, dim),
        "tau_oct": tau_invariant(&w.measures.stress, dim),
        "cn": cn,
        "cn_mech": cn_mech,
        "steps": w.step,
        "time": w.time,
        "time_step": w.dt,
        "wall_seconds": facts.wall,
        "threads": facts.threads,
        "ranks": ranks,
        "neighbour_rebuilds": w.nb.rebuilds,
        "peak_memory_bytes": crate::progress::peak_memory(),
        "stepping": {
            "steps": facts.profile.steps,
            "seconds": facts.profile.total(),
            "contact_steps": facts.profile.contact_steps,
            "us_per_contact_step": facts.profile.us_per_contact_step(),
        },
        "rank_load": rank_load,
        "thickness": if dim == Dim::Two { Some(w.cell.thickness) } else { None },
        "stress_volume": w.cell.volume(),
        "finished": run.finished(),
        "stages": stages,
        "energy": {
            "boundary_work": en.boundary_work,
            "elastic": totals.elastic_energy,
            "kinetic": en.kinetic,
            "friction": en.friction,
            "local_damping": en.local_damping,
            "viscous": en.viscous,
            "rolling": en.rolling,
        },
    });
    let text = serde_json::to_string_pretty(&j)? + "\n";
    write_atomic(&f.dir.join("summary.json"), text.as_bytes())
}

/// Each finished stage's entry (and the interrupted one's), the triaxial ones with their peak
/// and critical state from `table`, the run's `history.csv`.
fn stages(run: &Run, table: Option<&Table>, interrupted: bool) -> Vec<serde_json::Value> {
    let w = &run.world;
    let mut stages: Vec<_> = run
        .progress
        .ended
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let mut j = stage_info(&run.stages[i]);
            j["number"] = serde_json::json!(run.number(i));
            j["name"] = serde_json::json!(e.name);
            j["ended_by"] = serde_json::json!(format!("{:?}", e.reason));
            j["steps"] = serde_json::json!(e.steps);
            j["void_ratio"] = serde_json::json!(e.void_ratio);
            if let Some(l) = &w.params.void_ratio_limits {
                j["relative_density"] = serde_json::json!(l.relative_density(e.void_ratio));
            }
            stage_results(&run.stages[i], e, w, &mut j);
            if let (conbal_core::program::StageKind::Triaxial(t), Some(table)) =
                (&run.stages[i].kind, table)
            {
                if let Ok(Some(s)) = conbal_stats::critical::triaxial(
                    table,
                    run.number(i),
                    t.extension,
                    t.lateral == conbal_core::program::Lateral::Undrained,
                ) {
                    j["peak"] = serde_json::json!(s.peak);
                    j["critical_state"] = serde_json::json!(s.critical_state);
                }
            }
            j
        })
        .collect();
    if interrupted {
        if let Some(st) = run.stages.get(run.progress.stage) {
            let mut j = stage_info(st);
            j["number"] = serde_json::json!(run.number(run.progress.stage));
            j["name"] = serde_json::json!(st.name);
            j["ended_by"] = serde_json::json!("Interrupted");
            j["steps"] = serde_json::json!(run.progress.stage_steps);
            stages.push(j);
        }
    }
    stages
}

/// What summary.json says of what a finished stage measured: `k0` (σ3/σ1 at its end) for a
/// consolidation stage, `cycles_to_liquefaction` for an undrained cyclic stage.
fn stage_results(
    st: &conbal_core::program::Stage,
    e: &conbal_core::program::Ended,
    w: &conbal_core::state::World,
    j: &mut serde_json::Value,
) {
    use conbal_core::program::StageKind;
    let dim = w.dim();
    if let StageKind::Compact(c) = &st.kind {
        if let Some(t) = c.target_porosity(w) {
            let target = t / (1.0 - t);
            j["target_void_ratio"] = serde_json::json!(target);
            j["target_met"] =
                serde_json::json!((e.void_ratio - target).abs() <= VOID_RATIO_TOLERANCE);
        }
    }
    if st.kind.is_consolidation() {
        j["k0"] = serde_json::json!(conbal_core::math::principal_ratio(&e.stress, dim));
    }
    if let (StageKind::Cyclic(c), Some(l)) = (&st.kind, &e.liquefaction) {
        if c.undrained {
            use conbal_core::program::stages::{
                LIQUEFACTION_DOUBLE_AMPLITUDE, LIQUEFACTION_RU, LIQUEFACTION_SINGLE_AMPLITUDE,
            };
            j["cycles_to_liquefaction"] = serde_json::json!({
                "ru": l.ru,
                "double_amplitude": l.double_amplitude,
                "single_amplitude": l.single_amplitude,
                "criteria": {
                    "ru": LIQUEFACTION_RU,
                    "double_amplitude": LIQUEFACTION_DOUBLE_AMPLITUDE,
                    "single_amplitude": LIQUEFACTION_SINGLE_AMPLITUDE,
                },
            });
        }
    }
}

/// What summary.json says of a stage beside its end: its `type`, and for a cyclic stage its
/// direction (Voigt components of the unit direction) and what its legs reverse at, which the
/// plots read.
fn stage_info(st: &conbal_core::program::Stage) -> serde_json::Value {
    use conbal_core::program::{CyclicAmplitude, StageKind};
    let mut j = serde_json::json!({ "type": st.kind.name() });
    if let StageKind::Cyclic(c) = &st.kind {
        let d: Vec<f64> = conbal_core::math::VOIGT
            .iter()
            .map(|&(a, b)| conbal_core::math::get(&c.direction, a, b))
            .collect();
        j["direction"] = serde_json::json!(d);
        j["drainage"] = serde_json::json!(if c.undrained { "undrained" } else { "drained" });
        let (control, key, v) = match c.amplitude {
            CyclicAmplitude::Strain(a) => ("strain", "amplitude", a),
            CyclicAmplitude::Stress(t) => ("stress", "stress_amplitude", t),
            CyclicAmplitude::StressRatio { ratio, .. } => ("stress", "cyclic_stress_ratio", ratio),
            CyclicAmplitude::MeanStressRatio(r) => ("stress", "mean_stress_ratio", r),
        };
        j["control"] = serde_json::json!(control);
        j[key] = serde_json::json!(v);
    }
    j
}
