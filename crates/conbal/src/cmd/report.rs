//! `conbal report RUN_DIR`: one self-contained `report.html` with the scenario, the summary, the
//! plots of the run, and for the final state of each stage its force-chain picture and statistics
//! (figures inlined as SVG, so the file needs nothing beside it).

use crate::io::checkpoint::read_checkpoint;
use crate::io::loci::loci_figure;
use crate::io::{read_table, run_meta};
use crate::InputError;
use anyhow::{Context, Result};
use conbal_core::math::Dim;
use conbal_stats::plot;
use std::path::{Path, PathBuf};

/// Circles a report's force-chain picture draws at most: of a larger state it shows a window.
const READABLE: usize = 1500;

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// The stage checkpoints of a run folder, in stage order.
fn stage_checkpoints(dir: &Path) -> Vec<(usize, String, PathBuf)> {
    let mut v = Vec::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if let Some(rest) = name
                .strip_prefix("stage-")
                .and_then(|r| r.strip_suffix(".ckpt"))
            {
                if let Some((k, label)) = rest.split_once('-') {
                    if let Ok(k) = k.parse::<usize>() {
                        v.push((k, label.to_string(), e.path()));
                    }
                }
            }
        }
    }
    v.sort();
    v
}

/// The files `BASE.EXT` and `BASE-stage-K.EXT` of a run folder (in `plots/` for figures).
fn experiment_files(dir: &Path, base: &str, ext: &str) -> Vec<String> {
    let folder = if ext == "svg" {
        dir.join("plots")
    } else {
        dir.to_path_buf()
    };
    let mut v: Vec<String> = std::fs::read_dir(folder)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| {
            n.strip_suffix(&format!(".{ext}"))
                .is_some_and(|s| s == base || s.starts_with(&format!("{base}-stage-")))
        })
        .collect();
    v.sort();
    v
}

/// `conbal report DIR`: writes `DIR/report.html`.
pub fn run(dir: &Path) -> Result<()> {
    if !dir.join("history.csv").exists() {
        return Err(InputError(format!(
            "{}: not a run folder (no history.csv)",
            dir.display()
        ))
        .into());
    }
    let out = write(dir)?;
    println!("conbal report: {}", out.display());
    Ok(())
}

/// The summary table of a run, with units, and its stages' table.
fn summary_section(summary: &serde_json::Value, html: &mut String) {
    html.push_str("<h2>Summary</h2><table>");
    let num = |k: &str| summary.get(k).and_then(|v| v.as_f64());
    let rows: [(&str, Option<String>); 9] = [
        ("particles", num("particles").map(|v| format!("{v:.0}"))),
        ("contacts", num("contacts").map(|v| format!("{v:.0}"))),
        ("porosity", num("porosity").map(|v| format!("{v:.4}"))),
        (
            "mean stress p",
            num("p").map(|v| format!("{:.2} kPa", 1e-3 * v)),
        ),
        ("coordination number", num("cn").map(|v| format!("{v:.3}"))),
        (
            "mechanical coordination number",
            num("cn_mech").map(|v| format!("{v:.3}")),
        ),
        ("steps", num("steps").map(|v| format!("{v:.0}"))),
        ("time step", num("time_step").map(|v| format!("{v:.3e} s"))),
        (
            "wall time",
            num("wall_seconds").map(|v| format!("{v:.1} s")),
        ),
    ];
    for (k, v) in rows {
        if let Some(v) = v {
            html.push_str(&format!("<tr><th>{k}</th><td>{v}</td></tr>"));
        }
    }
    html.push_str("</table>");
    if let Some(st) = summary["stages"].as_array() {
        html.push_str(
            "<h3>Stages</h3><table><tr><th>stage</th><th>name</th><th>type</th><th>steps</th><th>ended by</th></tr>",
        );
        for s in st {
            // An experiment runs on copies of the state: the run itself takes no step in it.
            let steps = if s["ended_by"] == "Experiment" {
                "on copies of the state".to_string()
            } else {
                s["steps"].to_string()
            };
            html.push_str(&format!(
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                s["number"],
                escape(s["name"].as_str().unwrap_or("")),
                escape(s["type"].as_str().unwrap_or("")),
                steps,
                escape(s["ended_by"].as_str().unwrap_or(""))
            ));
        }
        html.push_str("</table>");
    }
}

/// The yield loci of a run, with the table of their widths.
fn loci_section(dir: &Path, dim: Dim, work: &Path, html: &mut String) -> Result<()> {
    if let Some(f) = loci_figure(dir, dim)? {
        let files = plot::write(&f, work)?;
        html.push_str(&format!(
            "<h2>Yield loci</h2><div>{}</div>",
            std::fs::read_to_string(&files[1])?
        ));
        if let Ok(sum) = read_table(&dir.join("loci-summary.csv")) {
            html.push_str(
                "<table><tr><th>locus</th><th>prestrain (%)</th><th>width along (kPa)</th>\
                 <th>width across (kPa)</th></tr>",
            );
            let cols = ["locus", "level", "width_along", "width_across"].map(|c| sum.col(c));
            if let [Ok(id), Ok(level), Ok(along), Ok(across)] = cols {
                for k in 0..sum.rows() {
                    html.push_str(&format!(
                        "<tr><td>{}</td><td>{:.2}</td><td>{:.1}</td><td>{:.1}</td></tr>",
                        id[k],
                        100.0 * level[k],
                        along[k] * 1e-3,
                        across[k] * 1e-3
                    ));
                }
            }
            html.push_str("</table>");
        }
    }
    Ok(())
}

/// The modulus-reduction and damping figures and the stiffness matrices of a run's experiments.
fn experiment_sections(dir: &Path, html: &mut String) -> Result<()> {
    for f in experiment_files(dir, "dynamic_properties", "svg") {
        let svg = std::fs::read_to_string(dir.join("plots").join(&f))?;
        html.push_str(&format!(
            "<h2>Modulus reduction and damping ({})</h2><div>{svg}</div>",
            escape(&f)
        ));
    }
    for f in experiment_files(dir, "stiffness", "json") {
        let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join(&f))?)?;
        html.push_str(&format!(
            "<h2>Stiffness ({})</h2><table><tr><th></th>",
            escape(&f)
        ));
        let comps: Vec<String> = j["components"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|c| c.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default();
        for c in &comps {
            html.push_str(&format!("<th>ε{c}</th>"));
        }
        html.push_str("</tr>");
        for (i, c) in comps.iter().enumerate() {
            html.push_str(&format!("<tr><th>σ{c}</th>"));
            for x in j["matrix"][i].as_array().into_iter().flatten() {
                html.push_str(&format!(
                    "<td>{:.1} MPa</td>",
                    1e-6 * x.as_f64().unwrap_or(0.0)
                ));
            }
            html.push_str("</tr>");
        }
        html.push_str(&format!(
            "</table><p>Isotropic part: K = {:.1} MPa, G = {:.1} MPa, ν = {:.3}.</p>",
            1e-6 * j["bulk_modulus"].as_f64().unwrap_or(0.0),
            1e-6 * j["shear_modulus"].as_f64().unwrap_or(0.0),
            j["poisson_ratio"].as_f64().unwrap_or(0.0)
        ));
    }
    Ok(())
}

/// The final state of each stage: its force-chain picture and its statistics.
fn stage_sections(dir: &Path, work: &Path, html: &mut String) -> Result<()> {
    for (k, label, ck) in stage_checkpoints(dir) {
        let c = read_checkpoint(&ck)?;
        let w = &c.run.world;
        let st = conbal_stats::stats(w, &conbal_stats::Options::default());
        let sub = work.join(format!("stage-{k}"));
        std::fs::create_dir_all(&sub)?;
        conbal_stats::figure::write(&st, &sub)?;
        let pic = sub.join("chains.svg");
        let mut style = conbal_stats::picture::Style {
            sliding: true,
            sizes: false,
            caption: super::picture::caption(&c.run),
        };
        let mut scene = conbal_stats::picture::scene(w);
        // A picture stays readable up to some 1500 circles: of a larger state, a window of
        // the cell's corner that holds about as many.
        if scene.discs.len() > READABLE {
            let f = (READABLE as f64 / scene.discs.len() as f64).sqrt();
            let view = conbal_stats::picture::View {
                window: [0.0, 0.0, f, f],
                ..Default::default()
            };
            scene = conbal_stats::picture::scene_of(w, &view);
            style
                .caption
                .push_str(&format!("; the window 0–{f:.2} of h1 and h2"));
        }
        conbal_stats::picture::draw_with(&scene, &pic, 700, &style)?;
        html.push_str(&format!(
            "<h2>End of stage {k}: {}</h2><p>{} contacts, cn {:.3}, mechanical cn {:.3}, {} rattlers, \
             sliding {:.1} %, ⟨fn⟩ = {:.4e} N; fabric deviator F11 − F22 = {:.4}.</p><div class=\"grid\">\
             <div>{}</div><div>{}</div></div>",
            escape(&label),
            st.contacts,
            st.cn,
            st.cn_mech,
            st.rattlers,
            100.0 * st.sliding_fraction,
            st.mean_normal_force,
            st.fabric[0][0] - st.fabric[1][1],
            std::fs::read_to_string(&pic)?,
            std::fs::read_to_string(sub.join("stats.svg"))?
        ));
    }
    Ok(())
}

/// Writes `DIR/report.html`; returns its path.
pub fn write(dir: &Path) -> Result<PathBuf> {
    let table = read_table(&dir.join("history.csv"))?;
    let (dim, names) = run_meta(dir, &table);
    let summary: serde_json::Value = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or(serde_json::Value::Null);
    // Figures are drawn here, inlined, and the folder removed: report.html is one file.
    let work = dir.join(".report-work");
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    let mut html = String::new();
    let title = summary["name"].as_str().unwrap_or("conbal run").to_string();
    html.push_str(&format!(
        "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>{t}</title><style>\
         body{{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em;color:#222}}\
         svg{{max-width:100%;height:auto}} table{{border-collapse:collapse}}\
         td,th{{border:1px solid #bbb;padding:2px 8px;text-align:right}}\
         pre{{background:#f4f4f4;padding:8px;overflow:auto}} .grid{{display:flex;flex-wrap:wrap;gap:8px}}\
         .grid>div{{flex:1 1 100%}}</style></head><body><h1>{t}</h1>",
        t = escape(&title)
    ));
    summary_section(&summary, &mut html);
    // Plots.
    html.push_str("<h2>Response</h2><div class=\"grid\">");
    for f in plot::run_figures(&table, dim, &names)? {
        let files = plot::write(&f, &work)?;
        let svg = std::fs::read_to_string(&files[1])?;
        html.push_str(&format!("<div>{svg}</div>"));
    }
    html.push_str("</div>");
    loci_section(dir, dim, &work, &mut html)?;
    experiment_sections(dir, &mut html)?;
    stage_sections(dir, &work, &mut html)?;
    // Scenario.
    if let Ok(sc) = std::fs::read_to_string(dir.join("scenario.toml")) {
        html.push_str(&format!("<h2>Scenario</h2><pre>{}</pre>", escape(&sc)));
    }
    html.push_str("</body></html>\n");
    let out = dir.join("report.html");
    crate::io::write_atomic(&out, html.as_bytes())?;
    std::fs::remove_dir_all(&work).ok();
    Ok(out)
}
