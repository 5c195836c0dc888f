//! conbal-scenario: scenario files. Versioned TOML (`version = 1`), units in values, unknown keys
//! rejected, in one pass from TOML to a fully typed, validated [`Scenario`] with errors that name
//! the key, the bad value and what is allowed. One module per section ([`sections`]), stages as
//! typed variants with their own keys ([`stage`]); the single-contact laboratory's files in
//! [`contact`].
#![warn(missing_docs)]

pub mod contact;
mod ctx;
pub mod sections;
pub mod stage;
pub mod units;

pub use sections::control::Control;
pub use sections::dynamics::DynamicsSection;
pub use stage::{Rate, StageSpec};

/// Servo gain of the compaction of a generated packing, proportional only: the sample
/// preparation of every conbal version so far (the packing a seed gives), whatever `[control]`
/// sets for the stages. Compaction needs no accuracy beyond its stress tolerance, and a faster
/// servo changes the structure a seed gives (equal discs crystallize more).
pub const COMPACTION_GAIN: f64 = 0.05;

use conbal_core::law::LawSpec;
use conbal_core::material::Material;
use conbal_core::math::Dim;
use conbal_core::packing::{self, PackingSpec};
use conbal_core::program::{Compact, EndRule, Progress, Run, Stage, StageKind};
use conbal_core::state::World;
use ctx::Ctx;
use std::path::{Path, PathBuf};
use units::{to_si, Kind, Quantity};

/// An invalid scenario: which key, what value, what is allowed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ScenarioError {
    /// The TOML does not parse or has unknown/missing keys (the parser's message, over several
    /// lines: the line, the column and a caret under the error).
    #[error("{file}: {msg}")]
    Syntax {
        /// File name.
        file: String,
        /// Parser message.
        msg: String,
    },
    /// A value is out of range or of the wrong kind.
    #[error("{file}: `{key}` = {value}: {allowed}")]
    Invalid {
        /// File name.
        file: String,
        /// Dotted key, e.g. `material.poisson_ratio`.
        key: String,
        /// The value as written.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// A key that does not belong to its stage's type.
    #[error("{file}: `{key}` does not belong to a stage of type {kind:?} (its keys: {keys})")]
    ForeignKey {
        /// File name.
        file: String,
        /// The key, e.g. `stage[3].cycles`.
        key: String,
        /// The stage's type.
        kind: String,
        /// The keys that type takes.
        keys: String,
    },
    /// A file the scenario names cannot be read.
    #[error("{file}: `{key}` = {path:?}: cannot read the file ({msg})")]
    MissingFile {
        /// Scenario file.
        file: String,
        /// Key naming the file.
        key: String,
        /// Path as resolved.
        path: String,
        /// OS message.
        msg: String,
    },
}

/// Where the particles come from.
#[derive(Clone, Debug, PartialEq)]
pub enum PackingSource {
    /// Random generation then compaction.
    Generate {
        /// Generation parameters.
        spec: PackingSpec,
        /// Density to reach by compaction (friction lowered step by step if needed).
        target: Option<conbal_core::program::Density>,
        /// The grains' void-ratio limits as given (`packing.void_ratio_limits`).
        limits: Option<conbal_core::packing::VoidRatioLimits>,
        /// Compaction friction.
        compaction_friction: f64,
        /// Compaction pressure (Pa).
        compaction_pressure: f64,
    },
    /// Imported from a CSV file (resolved path).
    File(PathBuf),
}

/// Output settings.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OutputConfig {
    /// A history row every this many steps.
    pub every: u64,
    /// Besides, in a cyclic stage, a row whenever its cycle count has grown by 1 / this since
    /// the last row (0: none).
    pub rows_per_cycle: u32,
    /// A checkpoint every this many steps (0: only at stage ends).
    pub checkpoint_every: u64,
    /// Statistics of the final state of every stage (`stats-stage-K-NAME/`).
    pub stats: bool,
    /// VTK files of every checkpointed state in `vtk/`, with `vtk/run.pvd`.
    pub vtk: bool,
    /// A checkpoint `autosave-STEP.ckpt` every this many minutes of wall time, the last two kept
    /// (0: none).
    pub checkpoint_minutes: f64,
}

/// A validated scenario.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// Name (default: the file stem).
    pub name: String,
    /// Dimension.
    pub dim: Dim,
    /// Material.
    pub material: Material,
    /// Contact law.
    pub law: LawSpec,
    /// Integration.
    pub dynamics: DynamicsSection,
    /// Particles.
    pub packing: PackingSource,
    /// Copies of an imported packing per cell vector (`packing.tile`; [1, 1, 1]: as it is).
    pub tile: [usize; 3],
    /// Output.
    pub output: OutputConfig,
    /// Control defaults.
    pub control: Control,
    /// The stages of the file, in order (the compaction of a generated packing is added by
    /// [`Scenario::stages`]).
    pub stages: Vec<StageSpec>,
    /// 2D monolayer thickness (m), if given.
    pub thickness: Option<f64>,
    /// The file name used in messages.
    pub file: String,
}

/// A TOML reader's message said for a person: an unknown key gets the nearest allowed one
/// ("did you mean"), and Rust's type names become what the value must be.
pub(crate) fn explain(msg: &str) -> String {
    let mut out = msg
        .replace("expected i64", "expected a whole number")
        .replace("expected u64", "expected a whole number ≥ 0")
        .replace("expected f64", "expected a number")
        .replace("expected a boolean", "expected true or false");
    if let Some(rest) = msg.split("unknown field `").nth(1) {
        let key = rest.split('`').next().unwrap_or("");
        let allowed: Vec<&str> = rest
            .split("expected one of ")
            .nth(1)
            .unwrap_or("")
            .split(", ")
            .map(|k| k.trim().trim_matches('`'))
            .filter(|k| !k.is_empty())
            .collect();
        let near = allowed
            .iter()
            .map(|k| (edit_distance(key, k), *k))
            .min()
            .filter(|(d, k)| *d <= (k.len().max(key.len()) / 3).max(2));
        if let Some((_, k)) = near {
            out.push_str(&format!("\ndid you mean `{k}`?"));
        }
    }
    out
}

/// The Levenshtein distance between two keys (characters).
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != cb)).min(row[j] + 1).min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}

/// Parses and validates scenario text. `file` names it in errors; `base` resolves relative paths.
pub fn parse(text: &str, file: &str, base: &Path) -> Result<Scenario, ScenarioError> {
    let raw: sections::Raw = toml::from_str(text).map_err(|e| ScenarioError::Syntax {
        file: file.to_string(),
        msg: format!("\n{}", explain(e.to_string().trim_end())),
    })?;
    let cx = Ctx { file };
    if raw.version != 1 {
        return Err(cx.bad(
            "version",
            raw.version,
            "1 (the only scenario format version)",
        ));
    }
    let dim = match raw.dimension {
        2 => Dim::Two,
        3 => Dim::Three,
        d => return Err(cx.bad("dimension", d, "2 (monolayer) or 3")),
    };
    let name = raw.name.clone().unwrap_or_else(|| {
        Path::new(file)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run".into())
    });
    if name.is_empty() || name.contains(['/', '\\']) {
        return Err(cx.bad(
            "name",
            format!("{name:?}"),
            "a non-empty name without path separators",
        ));
    }
    let material = sections::material::parse(&cx, &raw.material)?;
    let (dynamics, mu_contact) = sections::dynamics::parse(&cx, &raw.dynamics, material.friction)?;
    let law = sections::law::parse(&cx, &raw.contact, &material, mu_contact, dynamics.rotation)?;
    let control = sections::control::parse(&cx, &raw.control)?;
    let output = sections::output::parse(&cx, &raw.output)?;
    // The default compaction pressure: the first stage's stress; a tenth of it when that stage
    // is an oedometer, whose one-dimensional loading must start from below its target (from the
    // target itself it would not load at all, and K0 would read 1).
    let first_stress =
        raw.stage.iter().find_map(|s| match s.get("stress") {
            Some(toml::Value::String(t)) => to_si(&Quantity::Text(t.clone()), Kind::Pressure)
                .ok()
                .map(|p| {
                    if s.get("type").and_then(|v| v.as_str()) == Some("oedometer") {
                        0.1 * p
                    } else {
                        p
                    }
                }),
            _ => None,
        });
    let (packing, thickness) = sections::packing::parse(
        &cx,
        &raw.packing,
        dim,
        raw.seed.unwrap_or(1),
        base,
        mu_contact,
        first_stress,
        0.01 * material.shear_modulus,
    )?;
    let tile = sections::packing::tile(&cx, &raw.packing, dim)?;
    if raw.stage.is_empty() {
        return Err(cx.bad("stage", "(none)", "at least one [[stage]]"));
    }
    // The compaction of a generated packing sets the first mean stress.
    let mut p_current = match &packing {
        PackingSource::Generate {
            compaction_pressure,
            ..
        } => Some(*compaction_pressure),
        PackingSource::File(_) => None,
    };
    let mut stages = Vec::new();
    let mut p_scale = p_current;
    for (idx, t) in raw.stage.iter().enumerate() {
        let mut chain = stage::Chain {
            cx: &cx,
            control,
            dim,
            p_current,
            p_scale,
            max_stress: 0.01 * material.shear_modulus,
        };
        // Stages are numbered as in the file, from 1 (the preparation of a generated packing is
        // stage 0).
        let spec = chain.stage(t, idx + 1)?;
        p_current = chain.p_current;
        p_scale = chain.p_scale;
        stages.push(spec);
    }
    Ok(Scenario {
        name,
        dim,
        material,
        law,
        dynamics,
        packing,
        tile,
        output,
        control,
        stages,
        thickness,
        file: file.to_string(),
    })
}

impl Scenario {
    /// The engine's stages: the compaction of a generated packing, then the file's; rates from
    /// inertial numbers need the packing's mean diameter `mean_diameter` (m).
    pub fn stages(&self, mean_diameter: f64) -> Vec<Stage> {
        let c = self.control;
        let rho = self.material.density;
        let rate_of = |i: f64, p: f64| i * (p / rho).sqrt() / mean_diameter;
        let mut out = Vec::new();
        if let PackingSource::Generate {
            target,
            compaction_friction,
            compaction_pressure,
            ..
        } = &self.packing
        {
            out.push(Stage {
                name: "preparation".into(),
                kind: StageKind::Compact(Compact {
                    pressure: *compaction_pressure,
                    friction: *compaction_friction,
                    target: *target,
                }),
                end: EndRule {
                    stress_tolerance: c.tol.max(0.01),
                    unbalanced: c.unbalanced.max(0.01),
                    max_steps: Some(20_000_000),
                },
                max_rate: rate_of(c.compaction_inertial, *compaction_pressure),
                gain: COMPACTION_GAIN,
                integral_gain: 0.0,
            });
        }
        out.extend(self.stages.iter().map(|s| s.to_stage(rate_of, &c)));
        out
    }

    /// Builds the initial run: generates or imports the packing, then the world and its stages.
    pub fn build(&self) -> Result<Run, ScenarioError> {
        let (cell, particles) = self.packing_whole()?;
        let mut sums = Sums::default();
        particles.radius.iter().for_each(|&r| sums.add(r));
        Ok(self.finish(cell, particles, &sums, None))
    }

    /// The initial run of rank `comm.rank()` of a run spread over ranks: every rank makes or
    /// reads the packing and keeps only its stretch of it (cut by count), so that no rank holds
    /// the whole packing's state: a packing file is read twice (its sums, then the stretch), a
    /// tiled one made from the small one. A generated packing is generated on every rank (random
    /// sequential addition is sequential: its centres and radii, some 90 bytes a particle, for
    /// the moment of the generation). The parts of the run [`Scenario::build`] makes.
    pub fn build_part(
        &self,
        comm: std::sync::Arc<dyn conbal_core::comm::Comm>,
    ) -> Result<Run, ScenarioError> {
        let mut sums = Sums::default();
        let stretch = |n: usize| {
            conbal_core::dist::assemble::count_cut(n as u64, comm.size()).range(comm.rank())
        };
        let (cell, own) = match &self.packing {
            PackingSource::File(path) if self.tile == [1, 1, 1] => {
                let (_, n) = self.read_packing(path, |_, r| sums.add(r))?;
                self.radius_ratio(path, sums.whole.r_min, sums.whole.r_max)?;
                let keep = stretch(n);
                let (mut pos, mut radius, mut k) = (Vec::new(), Vec::new(), 0usize);
                let (cell, _) = self.read_packing(path, |x, r| {
                    if keep.contains(&k) {
                        pos.push(x);
                        radius.push(r);
                    }
                    k += 1;
                })?;
                let mut own = conbal_core::state::Particles::at_rest(pos, radius);
                own.id = (keep.start as u32..keep.end as u32).collect();
                (cell, own)
            }
            PackingSource::File(path) => {
                let (cell, base) = self.read_packing_whole(path)?;
                let copies = self.tiled_count(&base)?;
                for _ in 0..copies {
                    base.radius.iter().for_each(|&r| sums.add(r));
                }
                let cx = Ctx { file: &self.file };
                let t = self.tile;
                conbal_core::state::tile_range(&cell, &base, t, stretch(base.len() * copies))
                    .map_err(|e| cx.bad("packing.tile", format!("{t:?}"), &e.to_string()))?
            }
            PackingSource::Generate { .. } => {
                let (cell, all) = self.packing_whole()?;
                all.radius.iter().for_each(|&r| sums.add(r));
                let keep = stretch(all.len());
                let own = conbal_core::state::Particles {
                    pos: all.pos[keep.clone()].to_vec(),
                    vel: all.vel[keep.clone()].to_vec(),
                    spin: all.spin[keep.clone()].to_vec(),
                    radius: all.radius[keep.clone()].to_vec(),
                    id: all.id[keep].to_vec(),
                };
                (cell, own)
            }
        };
        Ok(self.finish(cell, own, &sums, Some(comm)))
    }

    /// The whole packing: generated, or read (and tiled).
    fn packing_whole(
        &self,
    ) -> Result<(conbal_core::state::Cell, conbal_core::state::Particles), ScenarioError> {
        let cx = Ctx { file: &self.file };
        let (cell, particles) = match &self.packing {
            PackingSource::Generate { spec, .. } => packing::generate(spec)
                .map_err(|e| cx.bad("packing", "(generation)", &e.to_string()))?,
            PackingSource::File(path) => {
                let (cell, parts) = self.read_packing_whole(path)?;
                if self.tile == [1, 1, 1] {
                    (cell, parts)
                } else {
                    self.tiled_count(&parts)?;
                    let t = self.tile;
                    conbal_core::state::tile_packing(&cell, &parts, t)
                        .map_err(|e| cx.bad("packing.tile", format!("{t:?}"), &e.to_string()))?
                }
            }
        };
        Ok((cell, particles))
    }

    /// Reads the packing file `path`, each particle handed to `visit`: its cell and count.
    fn read_packing(
        &self,
        path: &Path,
        visit: impl FnMut(conbal_core::glam::DVec3, f64),
    ) -> Result<(conbal_core::state::Cell, usize), ScenarioError> {
        let cx = Ctx { file: &self.file };
        let file = std::fs::File::open(path).map_err(|e| ScenarioError::MissingFile {
            file: self.file.clone(),
            key: "packing.file".into(),
            path: path.display().to_string(),
            msg: e.to_string(),
        })?;
        let text = std::io::BufReader::with_capacity(1 << 20, file);
        packing::read_csv_with(text, self.dim, visit).map_err(|e| {
            cx.bad(
                "packing.file",
                format!("{:?}", path.display().to_string()),
                &format!("a packing CSV ({e})"),
            )
        })
    }

    /// The whole packing of the file `path`, its radii checked.
    fn read_packing_whole(
        &self,
        path: &Path,
    ) -> Result<(conbal_core::state::Cell, conbal_core::state::Particles), ScenarioError> {
        let (mut pos, mut radius) = (Vec::new(), Vec::new());
        let (cell, _) = self.read_packing(path, |x, r| {
            pos.push(x);
            radius.push(r);
        })?;
        let parts = conbal_core::state::Particles::at_rest(pos, radius);
        let (lo, hi) = parts
            .radius
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), &r| (a.min(r), b.max(r)));
        self.radius_ratio(path, lo, hi)?;
        Ok((cell, parts))
    }

    /// Refuses a packing file whose radii `lo` to `hi` are too far apart.
    fn radius_ratio(&self, path: &Path, lo: f64, hi: f64) -> Result<(), ScenarioError> {
        let cx = Ctx { file: &self.file };
        let max = sections::packing::MAX_RADIUS_RATIO;
        if hi > max * lo {
            return Err(cx.bad(
                "packing.file",
                format!(
                    "{:?} (largest / smallest radius = {})",
                    path.display().to_string(),
                    (hi / lo * 1e3).round() / 1e3
                ),
                &format!("a packing whose radii are within a ratio of {max}"),
            ));
        }
        Ok(())
    }

    /// The copies of `parts` that `packing.tile` makes, refused above 5 × 10⁷ particles.
    fn tiled_count(&self, parts: &conbal_core::state::Particles) -> Result<usize, ScenarioError> {
        let cx = Ctx { file: &self.file };
        let t = self.tile;
        let copies: usize = t.iter().product();
        let total = parts.len().saturating_mul(copies);
        if total > 50_000_000 {
            return Err(cx.bad(
                "packing.tile",
                format!("{t:?} ({} particles × {copies} = {total})", parts.len()),
                "at most 5e7 particles in the tiled packing",
            ));
        }
        Ok(copies)
    }

    /// The run of the packing `particles` (this rank's stretch of it under `comm`, with the whole
    /// packing's `sums`): the world and the stages.
    fn finish(
        &self,
        mut cell: conbal_core::state::Cell,
        particles: conbal_core::state::Particles,
        sums: &Sums,
        comm: Option<std::sync::Arc<dyn conbal_core::comm::Comm>>,
    ) -> Run {
        let mean_d = 2.0 * sums.radius / sums.whole.count as f64;
        if self.dim == Dim::Two {
            cell.thickness = self.thickness.unwrap_or(
                if matches!(self.packing, PackingSource::File(_)) && cell.thickness > 0.0 {
                    cell.thickness
                } else {
                    mean_d
                },
            );
            cell.h.z_axis = conbal_core::glam::DVec3::new(0.0, 0.0, cell.thickness);
        }
        let dynamics = self.dynamics.dynamics(sums.whole.r_min);
        let mut world = World::new(cell, particles, self.material, self.law, dynamics);
        if let PackingSource::Generate { limits, .. } = &self.packing {
            world.params.void_ratio_limits = *limits;
        }
        if let Some(comm) = comm {
            world = conbal_core::dist::assemble::fresh(world, comm, sums.whole);
        }
        let stages = self.stages(mean_d);
        Run {
            world,
            stages,
            progress: Progress::default(),
        }
    }
}

/// Sums over a packing's particles in label order, as one process takes them from the whole
/// packing: the count, the radii, the volumes and areas, the extremes.
struct Sums {
    whole: conbal_core::state::Whole,
    /// Σ r (m).
    radius: f64,
}

impl Default for Sums {
    fn default() -> Sums {
        Sums {
            whole: conbal_core::state::Whole {
                count: 0,
                volume: 0.0,
                area: 0.0,
                r_min: f64::INFINITY,
                r_max: 0.0,
            },
            radius: 0.0,
        }
    }
}

impl Sums {
    /// Counts the next particle, of radius `r` (m).
    fn add(&mut self, r: f64) {
        let pi = std::f64::consts::PI;
        let w = &mut self.whole;
        w.count += 1;
        w.volume += 4.0 / 3.0 * pi * r * r * r;
        w.area += pi * r * r;
        w.r_min = w.r_min.min(r);
        w.r_max = w.r_max.max(r);
        self.radius += r;
    }
}
