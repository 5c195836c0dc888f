//! The outputs of experiment stages on copies of the state: `dynamic_properties.csv`,
//! `dynamic_properties.json`, `dynamic_loops.csv` and the figure `plots/dynamic_properties.png`
//! of a dynamic-properties stage; `stiffness.csv` and `stiffness.json` of a stiffness stage. A
//! run's first stage of a kind writes these names; a later one of the same kind adds
//! `-stage-K` (K its stage number) so nothing is overwritten.

use super::write_atomic;
use anyhow::Result;
use conbal_core::program::dynamic::DynamicResult;
use conbal_core::program::stiffness::Stiffness;
use conbal_core::program::{Experiment, Run, StageKind};
use conbal_stats::dynamic as curves;
use std::path::Path;

/// The file stem of stage `index`'s outputs named `base`.
fn stem(run: &Run, index: usize, base: &str) -> String {
    let same = |k: &StageKind| {
        std::mem::discriminant(k) == std::mem::discriminant(&run.stages[index].kind)
    };
    let first = run.stages.iter().position(|s| same(&s.kind));
    if first == Some(index) {
        base.to_string()
    } else {
        format!("{base}-stage-{}", run.number(index))
    }
}

/// Writes the outputs of experiment stage `index` into `dir`.
pub fn write(dir: &Path, run: &Run, index: usize, e: &Experiment) -> Result<()> {
    match e {
        Experiment::Dynamic(d) => dynamic(dir, run, index, d),
        Experiment::Stiffness(s) => stiffness(dir, run, index, s),
    }
}

fn dynamic(dir: &Path, run: &Run, index: usize, d: &DynamicResult) -> Result<()> {
    let name = stem(run, index, "dynamic_properties");
    let mut csv = String::from(
        "amplitude,secant_modulus,g_over_gmax,damping_ratio,damping_ratio_friction,\
         damping_ratio_numerical,volumetric_strain,pore_pressure_ratio,cycles\n",
    );
    for p in &d.points {
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{}\n",
            p.amplitude,
            p.secant_modulus,
            p.g_over_gmax,
            p.damping_ratio,
            p.damping_ratio_friction,
            p.damping_ratio_numerical,
            p.volumetric_strain,
            p.pore_pressure_ratio,
            p.cycles
        ));
    }
    write_atomic(&dir.join(format!("{name}.csv")), csv.as_bytes())?;
    let mut loops = String::from("amplitude,gamma,tau\n");
    for p in &d.points {
        for (x, t) in &p.loop_points {
            loops.push_str(&format!("{},{x},{t}\n", p.amplitude));
        }
    }
    let loops_name = name.replace("dynamic_properties", "dynamic_loops");
    write_atomic(&dir.join(format!("{loops_name}.csv")), loops.as_bytes())?;
    let StageKind::DynamicProperties(spec) = &run.stages[index].kind else {
        return Ok(());
    };
    let j = serde_json::json!({
        "stage": run.number(index),
        "name": run.stages[index].name,
        "drainage": if spec.undrained { "undrained" } else { "drained" },
        "p0": d.p0,
        "gmax": d.gmax,
        "linear_threshold": d.linear_threshold,
        "linear_threshold_g_over_gmax": conbal_core::program::dynamic::LINEAR_LIMIT,
        "volumetric_threshold": d.volumetric_threshold,
        "volumetric_tolerance": d.volumetric_tolerance,
        "volumetric_tolerance_of": if spec.undrained { "pore_pressure_ratio" } else { "volumetric_strain" },
        "cycles": spec.cycles,
        "rate_at_one_percent": spec.rate,
        "period": 4.0 * conbal_core::program::dynamic::REFERENCE_AMPLITUDE / spec.rate,
        "reference_curves": {
            "darendeli_2001_reference_strain": curves::darendeli_reference_strain(d.p0),
            "darendeli_2001_minimum_damping": curves::darendeli_minimum_damping(d.p0),
        },
    });
    let text = serde_json::to_string_pretty(&j)? + "\n";
    write_atomic(&dir.join(format!("{name}.json")), text.as_bytes())?;
    let plots = dir.join("plots");
    std::fs::create_dir_all(&plots)?;
    curves::write_figure(&[curves::Measured::from(d)], d.p0, &plots, &name)?;
    Ok(())
}

fn stiffness(dir: &Path, run: &Run, index: usize, s: &Stiffness) -> Result<()> {
    let name = stem(run, index, "stiffness");
    let mut csv = String::from("component");
    for c in &s.components {
        csv.push_str(&format!(",e{c}"));
    }
    csv.push('\n');
    for (i, c) in s.components.iter().enumerate() {
        csv.push_str(&format!("s{c}"));
        for x in &s.matrix[i] {
            csv.push_str(&format!(",{x}"));
        }
        csv.push('\n');
    }
    write_atomic(&dir.join(format!("{name}.csv")), csv.as_bytes())?;
    let j = serde_json::json!({
        "stage": run.number(index),
        "name": run.stages[index].name,
        "components": s.components,
        "matrix": s.matrix,
        "bulk_modulus": s.bulk,
        "shear_modulus": s.shear,
        "poisson_ratio": s.poisson,
        "p": s.p,
        "asymmetry": s.asymmetry,
        "unbalanced": s.unbalanced,
    });
    let text = serde_json::to_string_pretty(&j)? + "\n";
    write_atomic(&dir.join(format!("{name}.json")), text.as_bytes())
}
