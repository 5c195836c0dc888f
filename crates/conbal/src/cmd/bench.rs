//! `conbal bench`: the speed figures of the engine issue, measured on a chosen problem.
//!
//! Reference problem: a 3D periodic cell of glass-bead spheres (radii 0.5 and 0.75 mm in equal
//! numbers), compacted with friction 0.32 to 100 kPa, then triaxial compression at constant
//! p = 100 kPa with `hertz-mindlin`, time step 0.25 of the Rayleigh step of the small sphere. Only
//! the shear steps are timed; the compacted state is cached in the system temp folder.

use anyhow::{Context, Result};
use conbal_core::law::ContactLaw;
use conbal_core::program::{Flow, Observer, Run};
use conbal_core::state::TimeStep;
use conbal_core::step::Pipeline;

/// `println!` on the rank that reports (rank 0 under mpirun, else the only process).
macro_rules! say {
    ($($t:tt)*) => {
        if crate::ranks::is_root() {
            println!($($t)*)
        }
    };
}

/// `eprintln!` on the rank that reports.
macro_rules! note {
    ($($t:tt)*) => {
        if crate::ranks::is_root() {
            eprintln!($($t)*)
        }
    };
}

/// Options of `conbal bench`.
#[derive(clap::Args)]
pub struct BenchArgs {
    /// Particles in the 3D reference problem. Above 8000 the compacted packing is a smaller one
    /// tiled K × K × K times (the smallest K that divides the count into at most 8000), e.g.
    /// 1,000,000 = 8000 × 5³, as with `--tile`.
    #[arg(long, default_value_t = 8000)]
    particles: usize,
    /// Copies K per cell vector of the compacted packing (K³ times the particles, contacts and
    /// histories; the same mechanical state, made in seconds).
    #[arg(long)]
    tile: Option<usize>,
    /// Timed shear steps per measurement.
    #[arg(long, default_value_t = 2000)]
    steps: u64,
    /// Repetitions (the median is reported).
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// Thread counts to measure, comma separated.
    #[arg(long, default_value = "1,2", value_delimiter = ',')]
    threads: Vec<usize>,
    /// Skip the 2D quick-start measurement.
    #[arg(long)]
    no_2d: bool,
    /// Contact law of the 3D problem: `hertz-mindlin` (the reference) or `mindlin-deresiewicz`.
    #[arg(long, default_value = "hertz-mindlin")]
    law: String,
    /// Cells M of the 3D problem's `mindlin-deresiewicz` grid for paths that turn (default 64).
    #[arg(long)]
    cells: Option<usize>,
    /// `mindlin-deresiewicz`: keep contacts in full sliding on the M cells instead of the grid of
    /// pairs (`contact.sliding_pairs = false`).
    #[arg(long)]
    no_sliding_pairs: bool,
    /// Verlet skin as a fraction of the smallest radius (default: the scenario default, 0.1).
    #[arg(long)]
    skin: Option<f64>,
    /// Rolling resistance μr (with the default rolling stiffness, no twisting) on the prepared
    /// packings: the cost of the rolling slot.
    #[arg(long)]
    rolling_resistance: Option<f64>,
    /// Instead: the wall time of a whole scenario (`conbal run --quiet` in a temporary folder), on
    /// the first of `--threads`, e.g. `scenarios/report/fig9.toml` (the yield-locus issue's figure).
    #[arg(long)]
    scenario: Option<std::path::PathBuf>,
}

/// The rolling slot of `--rolling-resistance`, if given (a coefficient in (0, 10]).
fn rolling_slot(args: &BenchArgs) -> Result<Option<conbal_core::law::Resistance>> {
    match args.rolling_resistance {
        None => Ok(None),
        Some(m) if m > 0.0 && m <= 10.0 => Ok(Some(conbal_core::law::Resistance {
            rolling: m,
            ..Default::default()
        })),
        Some(m) => Err(crate::InputError(format!(
            "--rolling-resistance {m}: a coefficient μr in (0, 10]"
        ))
        .into()),
    }
}

/// Wall time of `conbal run` on a scenario, median of `repeat` runs.
fn scenario_time(path: &std::path::Path, args: &BenchArgs) -> Result<()> {
    let exe = std::env::current_exe().context("locating the conbal executable")?;
    let threads = args.threads.first().copied().unwrap_or(2);
    let mut times = Vec::new();
    for _ in 0..args.repeat {
        let dir = tempfile::tempdir().context("temporary folder")?;
        let t = std::time::Instant::now();
        let out = std::process::Command::new(&exe)
            .args(["run", "--quiet", "--threads", &threads.to_string(), "--out"])
            .arg(dir.path().join("out"))
            .arg(path)
            .output()
            .context("running conbal")?;
        if !out.status.success() {
            let m = format!(
                "bench: {}: {}",
                path.display(),
                String::from_utf8_lossy(&out.stderr).trim()
            );
            // The scenario itself was bad input: keep its exit code.
            if out.status.code() == Some(2) {
                return Err(crate::InputError(m).into());
            }
            anyhow::bail!(m);
        }
        times.push(t.elapsed().as_secs_f64());
    }
    say!(
        "{}: {:.1} s wall time on {threads} thread(s) (median of {}; all: {})",
        path.display(),
        median(times.clone()),
        times.len(),
        times
            .iter()
            .map(|t| format!("{t:.1}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}

/// Stops a run at the first stage end, or after the first step when `after_step` is set.
struct StopEarly {
    after_step: bool,
}
impl Observer for StopEarly {
    fn step(&mut self, _: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        Ok(if self.after_step {
            Flow::Stop
        } else {
            Flow::Continue
        })
    }
    fn stage_end(
        &mut self,
        _: &Run,
        _: usize,
    ) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        Ok(Flow::Stop)
    }
}

fn scenario_3d(n: usize, law: &str, cells: Option<usize>, pairs: bool) -> String {
    let mut cells = cells.map(|m| format!("cells = {m}\n")).unwrap_or_default();
    if !pairs {
        cells.push_str("sliding_pairs = false\n");
    }
    format!(
        r#"version = 1
name = "bench3d"
dimension = 3
seed = 11
[material]
preset = "glass-beads"
[contact]
law = "{law}"
{cells}[dynamics]
time_step = {{ rayleigh = 0.25 }}
[packing]
count = {n}
radii = ["0.5 mm", "0.75 mm"]
fractions = [0.5, 0.5]
compaction_friction = 0.32
compaction_pressure = "100 kPa"
[[stage]]
type = "triaxial"
mean_stress = "100 kPa"
strain = "5 %"
"#
    )
}

/// Runs `run` until its current stage ends (the compaction), with a pool of `threads`.
fn prepare(text: &str, cache: &std::path::Path) -> Result<Run> {
    let Some(c) = crate::ranks::comm() else {
        return prepare_here(text, cache, false);
    };
    // Rank 0 compacts and writes the cache; the others read it once it is there.
    let mine = match c.rank() {
        0 => prepare_here(text, cache, true).map(Some),
        _ => Ok(None),
    };
    match crate::ranks::agree_ok(&*c, mine)? {
        Some(run) => Ok(run),
        None => postcard::from_bytes::<Run>(
            &std::fs::read(cache).with_context(|| format!("reading {}", cache.display()))?,
        )
        .with_context(|| format!("decoding {}", cache.display())),
    }
}

/// [`prepare`] in this process; `must_cache`: a cache that cannot be written is an error (the
/// other ranks read it).
fn prepare_here(text: &str, cache: &std::path::Path, must_cache: bool) -> Result<Run> {
    if let Ok(bytes) = std::fs::read(cache) {
        // A cache that does not decode or fails the state's checks is made again.
        if let Ok(run) = postcard::from_bytes::<Run>(&bytes) {
            if run.check().is_ok() {
                return Ok(run);
            }
        }
    }
    let sc = conbal_scenario::parse(text, "bench.toml", std::path::Path::new("."))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut run = sc.build().map_err(|e| anyhow::anyhow!("{e}"))?;
    note!(
        "bench: compacting {} particles (cached in {})",
        run.world.particles.len(),
        cache.display()
    );
    run.run(&mut Pipeline::new(), &mut StopEarly { after_step: false })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let written = crate::io::write_atomic(cache, &postcard::to_stdvec(&run)?);
    if must_cache {
        written?;
    }
    Ok(run)
}

/// Bytes of the state per particle by kind, on every rank together (ghosts and pairs held on two
/// ranks counted on each): where the memory goes.
struct Memory {
    /// Per-particle arrays: pos, vel, spin, disp (4 × 24 B); radius, mass, inertia and their
    /// inverses (5 × 8 B); label 4 B; where its pairs start as i and as j (2 × 4 B).
    particles: f64,
    /// Per listed pair: key 12 B, index as j 4 B, touched flag 1 B.
    keys: f64,
    /// Per listed pair: the pipeline's output, 64 B (88 B with a rolling moment).
    outputs: f64,
    /// Per listed pair: the history itself.
    histories: f64,
    /// What the histories allocate, for contacts only: the `mindlin-deresiewicz` records (header
    /// and cells on the grid, header and pieces on a line), with the allocator's header.
    fields: f64,
}

impl Memory {
    /// Measures `run`'s state. Collective.
    fn of(run: &Run) -> Memory {
        use conbal_core::law::{MdHistory, Rolled, SpringHistory};
        use std::mem::size_of;
        let w = &run.world;
        let (n, p) = (w.particles.len(), w.nb.pairs.len());
        // The record a contact allocates, and the allocator's 8 bytes of header rounded to 16.
        let field = |h: &MdHistory| match h.record_bytes() {
            0 => 0,
            b => (b + 8).next_multiple_of(16),
        };
        let (history, output, fields) = match &w.law {
            ContactLaw::Spring { .. } => (size_of::<SpringHistory>(), 64, 0),
            ContactLaw::Md { hist, .. } => {
                (size_of::<MdHistory>(), 64, hist.iter().map(field).sum())
            }
            ContactLaw::SpringRolling { .. } => (size_of::<Rolled<SpringHistory>>(), 88, 0),
            ContactLaw::MdRolling { hist, .. } => (
                size_of::<Rolled<MdHistory>>(),
                88,
                hist.iter().map(|x| field(&x.base)).sum(),
            ),
        };
        let here = [
            n * (4 * 24 + 5 * 8 + 4 + 8),
            p * (12 + 4 + 1),
            p * output,
            p * history,
            fields,
        ]
        .map(|x| x as u64);
        let all = w.ranks.sum_u64s(&here);
        let per = |x: u64| x as f64 / w.ranks.total(n) as f64;
        Memory {
            particles: per(all[0]),
            keys: per(all[1]),
            outputs: per(all[2]),
            histories: per(all[3]),
            fields: per(all[4]),
        }
    }

    /// Bytes per particle in all.
    fn total(&self) -> f64 {
        self.particles + self.keys + self.outputs + self.histories + self.fields
    }
}

/// Pairs listed in the whole world (each once: on several ranks, by the owner of its first end).
/// Collective.
fn listed_pairs(w: &conbal_core::state::World) -> u64 {
    let own = w.ranks.own(w.particles.len());
    let mine =
        w.nb.pairs
            .iter()
            .filter(|p| own.contains(&(p.i as usize)))
            .count();
    w.ranks.sum_u64s(&[mine as u64])[0]
}

fn time_steps(run: &Run, steps: u64, threads: usize) -> Result<(f64, f64, usize)> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("thread pool")?;
    // Under mpirun the ranks step the parts of the state; every rank times the same steps.
    let mut r = run.clone();
    let particles = r.world.ranks.total(r.world.particles.len());
    let mut pipe = Pipeline::new();
    pool.install(|| -> Result<(f64, f64, usize)> {
        // Warm-up: a few steps so the first rebuild and buffer growth are not timed.
        for _ in 0..50 {
            pipe.step(&mut r.world)?;
        }
        let mut contact_steps = 0.0;
        let rebuilds = r.world.nb.rebuilds;
        pipe.profile = Default::default();
        let t = std::time::Instant::now();
        for _ in 0..steps {
            pipe.step(&mut r.world)?;
            contact_steps += r.world.measures.contacts as f64;
        }
        let s = t.elapsed().as_secs_f64();
        if std::env::var_os("CONBAL_BENCH_VERBOSE").is_some() {
            let f = pipe.profile;
            let per = |x: f64| x * 1e6 / contact_steps;
            note!(
                "bench: µs/contact-step by stage: forces {:.4}, integrate {:.4}, rebuild {:.4}, \
                 retune {:.4}, prepare {:.4}, finish {:.4} (total {:.4} of {:.4} timed)",
                per(f.forces),
                per(f.integrate),
                per(f.rebuild),
                per(f.retune),
                per(f.prepare),
                per(f.finish),
                per(f.total()),
                per(s)
            );
            note!(
                "bench: {} neighbour rebuilds in {steps} steps",
                r.world.nb.rebuilds - rebuilds
            );
            if let ContactLaw::Md { hist: h, .. } = &r.world.law {
                let line: Vec<usize> = h
                    .iter()
                    .filter(|x| !x.on_grid() && x.pieces() > 0)
                    .map(|x| x.pieces())
                    .collect();
                let grid = h.iter().filter(|x| x.on_grid()).count();
                note!(
                    "bench: {grid} histories on the grid, {} on a line ({:.1} pieces on average)",
                    line.len(),
                    line.iter().sum::<usize>() as f64 / line.len().max(1) as f64
                );
            }
        }
        Ok((
            s * 1e6 / contact_steps,
            s * 1e6 / (steps as f64 * particles as f64),
            r.world.measures.contacts,
        ))
    })
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Enters the shear stage of `run` (its control set up by one step of it) and describes it.
fn enter(label: &str, mut run: Run) -> Result<Run> {
    run.progress.started = false;
    run.run(&mut Pipeline::new(), &mut StopEarly { after_step: true })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let w = &run.world;
    let (pairs, m) = (listed_pairs(w), Memory::of(&run));
    let memory = m.total();
    say!(
        "{label}: {} particles, {} contacts ({pairs} listed pairs), porosity {:.4}, dt {:.3e} s, memory ≈ {memory:.0} B/particle",
        w.ranks.total(w.particles.len()),
        w.measures.contacts,
        w.porosity(),
        w.dt,
    );
    if std::env::var_os("CONBAL_BENCH_VERBOSE").is_some() {
        note!(
            "bench: B/particle: particles {:.0}, pair keys {:.0}, pair outputs {:.0}, histories {:.0}, their fields {:.0}",
            m.particles,
            m.keys,
            m.outputs,
            m.histories,
            m.fields
        );
    }
    Ok(run)
}

/// Times `run` on each thread count; with `small` (the packing it was tiled from), each
/// repetition times the small one just before, and the ratio of the two is reported too, so that
/// the drift of the machine's speed cancels.
fn report(label: &str, run: Run, small: Option<Run>, args: &BenchArgs) -> Result<()> {
    let probe = enter(label, run)?;
    let small = match small {
        Some(s) => Some(enter("  tiled from", s)?),
        None => None,
    };
    let mut base = None;
    for &t in &args.threads {
        let (mut per_c, mut per_p, mut ratio) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..args.repeat {
            let reference = match &small {
                Some(s) => Some(time_steps(s, args.steps.max(1000), t)?.0),
                None => None,
            };
            let (c, p, _) = time_steps(&probe, args.steps, t)?;
            per_c.push(c);
            per_p.push(p);
            if let Some(r) = reference {
                ratio.push(c / r);
            }
        }
        let (c, p) = (median(per_c), median(per_p));
        let speedup = base.map(|b: f64| b / c).unwrap_or(1.0);
        if base.is_none() {
            base = Some(c);
        }
        say!("  {t} thread(s): {c:.4} µs/contact-step, {p:.4} µs/particle-step (median of {}), speed-up {speedup:.2}×", args.repeat);
        if !ratio.is_empty() {
            say!(
                "    against the packing it was tiled from, timed just before each: {:.3}× (median; all: {})",
                median(ratio.clone()),
                ratio.iter().map(|r| format!("{r:.3}")).collect::<Vec<_>>().join(", ")
            );
        }
    }
    Ok(())
}

/// Rejects options no measurement can be made with (exit code 2, as other bad input).
fn check(args: &BenchArgs) -> Result<()> {
    let bad = |m: String| Err(crate::InputError(format!("bench: {m}")).into());
    if args.steps == 0 {
        return bad("--steps 0: the number of timed steps must be ≥ 1".into());
    }
    if args.repeat == 0 {
        return bad("--repeat 0: the number of repetitions must be ≥ 1".into());
    }
    if args.threads.is_empty() || args.threads.contains(&0) {
        return bad("--threads: thread counts must be ≥ 1, e.g. --threads 1,2".into());
    }
    if !(2..=50_000_000).contains(&args.particles) {
        return bad(format!(
            "--particles {}: a number of spheres in [2, 50000000]",
            args.particles
        ));
    }
    if !matches!(args.law.as_str(), "hertz-mindlin" | "mindlin-deresiewicz") {
        return bad(format!(
            "--law {:?}: one of hertz-mindlin, mindlin-deresiewicz",
            args.law
        ));
    }
    if let Some(m) = args.cells {
        if args.law != "mindlin-deresiewicz"
            || !conbal_core::law::mindlin_deresiewicz::cells_allowed(m)
        {
            return bad(format!(
                "--cells {m}: an even number of cells in [4, 1024], with --law mindlin-deresiewicz"
            ));
        }
    }
    if args.no_sliding_pairs && args.law != "mindlin-deresiewicz" {
        return bad("--no-sliding-pairs: only with --law mindlin-deresiewicz".to_string());
    }
    if args.tile == Some(0) {
        return bad("--tile 0: copies per axis must be ≥ 1".to_string());
    }
    if let Some(skin) = args.skin {
        if !(skin.is_finite() && (0.001..=2.0).contains(&skin)) {
            return bad(format!(
                "--skin {skin}: a fraction of the smallest radius in [0.001, 2]"
            ));
        }
    }
    Ok(())
}

/// Largest packing the benchmark compacts itself; larger ones are tiled from a smaller one.
const MAX_COMPACTED: usize = 8000;

/// The compacted particles and copies per axis that make `--particles` (with `--tile`).
fn base_and_tile(args: &BenchArgs) -> Result<(usize, usize)> {
    if let Some(k) = args.tile {
        return Ok((args.particles, k));
    }
    let n = args.particles;
    if n <= MAX_COMPACTED {
        return Ok((n, 1));
    }
    (2..=n)
        .take_while(|k| k * k * k <= n)
        .find(|k| n.is_multiple_of(k * k * k) && n / (k * k * k) <= MAX_COMPACTED)
        .map(|k| (n / (k * k * k), k))
        .ok_or_else(|| {
            crate::InputError(format!(
                "bench: --particles {n}: above {MAX_COMPACTED} the count must be N × K³ with \
                 N ≤ {MAX_COMPACTED} (the packing is tiled), e.g. 1000000 = 8000 × 5³; or give \
                 --tile K to tile {n} particles"
            ))
            .into()
        })
}

/// `run` tiled K × K × K times; under mpirun each rank makes only its part of the tiling.
fn tile(run: &Run, k: usize) -> Result<Run> {
    let bad =
        |e: conbal_core::state::TileError| crate::InputError(format!("bench: --tile {k}: {e}"));
    let world = match crate::ranks::comm() {
        Some(c) => conbal_core::dist::assemble::tiled(&run.world, [k, k, k], c).map_err(bad)?,
        None => run.world.tiled([k, k, k]).map_err(bad)?,
    };
    Ok(Run {
        world,
        stages: run.stages.clone(),
        progress: run.progress.clone(),
    })
}

/// `run` (whole, the same on every rank) as this rank's part under mpirun; as it is in one
/// process.
fn spread(mut run: Run) -> Run {
    if let Some(c) = crate::ranks::comm() {
        run.world = conbal_core::dist::split(&run.world, c);
    }
    run
}

/// Runs the benchmark.
pub fn run(args: BenchArgs) -> Result<()> {
    check(&args)?;
    if let (Some(c), Some(_)) = (crate::ranks::comm(), &args.scenario) {
        return Err(crate::InputError(format!(
            "bench --scenario times `conbal run` in one process; under mpirun ({} ranks) time \
             `mpirun conbal run` itself",
            c.size()
        ))
        .into());
    }
    if let Some(path) = &args.scenario {
        return scenario_time(path, &args);
    }
    // The law's name and resolution name the cache: a history of another resolution is reset.
    let mut law = match args.cells {
        Some(m) => format!("{}-m{m}", args.law),
        None => args.law.clone(),
    };
    if args.no_sliding_pairs {
        law.push_str("-nopairs");
    }
    let (base, k) = base_and_tile(&args)?;
    let cache = std::env::temp_dir().join(format!(
        "conbal-bench3d-{base}-{law}-f{}.bin",
        crate::io::checkpoint::FORMAT
    ));
    let whole = prepare(
        &scenario_3d(base, &args.law, args.cells, !args.no_sliding_pairs),
        &cache,
    )?;
    let (mut run3, mut small) = if k > 1 {
        let t = std::time::Instant::now();
        let tiled = tile(&whole, k)?;
        say!(
            "bench: {base} compacted particles tiled {k} × {k} × {k} = {} particles in {:.1} s",
            base * k * k * k,
            t.elapsed().as_secs_f64()
        );
        (tiled, Some(spread(whole)))
    } else {
        (spread(whole), None)
    };
    if !matches!(run3.world.params.dynamics.time_step, TimeStep::Rayleigh(_)) {
        anyhow::bail!("bench: unexpected time-step rule");
    }
    if let Some(skin) = args.skin {
        for w in std::iter::once(&mut run3.world).chain(small.as_mut().map(|s| &mut s.world)) {
            w.params.dynamics.skin = skin * w.r_min();
            w.nb.pending = true;
        }
    }
    let rolling = rolling_slot(&args)?;
    if rolling.is_some() {
        for w in std::iter::once(&mut run3.world).chain(small.as_mut().map(|s| &mut s.world)) {
            w.law = w.law.clone().with_resistance(rolling);
        }
    }
    report(
        &format!(
            "3D triaxial, {}{}",
            args.law,
            rolling.map_or(String::new(), |r| format!(
                " + rolling resistance {}",
                r.rolling
            ))
        ),
        run3,
        small,
        &args,
    )?;
    if !args.no_2d {
        // The quick start with the chosen law (its own default is `hertz-mindlin`).
        if !crate::run::QUICKSTART.contains("law = \"hertz-mindlin\"") {
            anyhow::bail!("bench: the quick start's law line is not `law = \"hertz-mindlin\"`");
        }
        let text = crate::run::QUICKSTART.replace(
            "law = \"hertz-mindlin\"",
            &format!("law = \"{}\"", args.law),
        );
        let cache2 = std::env::temp_dir().join(format!(
            "conbal-bench2d-quickstart-{}-f{}.bin",
            args.law,
            crate::io::checkpoint::FORMAT
        ));
        let mut run2 = spread(prepare(&text, &cache2)?);
        if rolling.is_some() {
            run2.world.law = run2.world.law.clone().with_resistance(rolling);
        }
        // Skip the isotropic hold: time the constant-p shear stage.
        run2.progress.stage = run2.stages.len() - 1;
        report(
            &format!("2D quick start (shear), {}", args.law),
            run2,
            None,
            &args,
        )?;
    }
    Ok(())
}
