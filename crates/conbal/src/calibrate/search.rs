//! The bounded derivative-free search of a calibration, on the unit cube of the scaled
//! parameters: Bayesian optimisation. A seeded Latin-hypercube design of 3d + 1 points, then
//! batches of candidates that maximise the expected improvement of a Gaussian-process model of
//! the misfit (Matérn 5/2 kernel, its length scale and noise chosen by the marginal likelihood
//! each batch; a batch's later members by the "kriging believer" rule), the last batch taking
//! the model's minimum first. A DEM misfit is rough (a small change of a parameter changes the
//! grains' history), so the model's noise term smooths it, and the best fit is the evaluated
//! candidate of lowest modelled misfit, not the luckiest run. Every candidate follows from the
//! seed and the misfits before it, never from how many runs go at once, so a calibration is
//! reproducible and replays over its finished evaluations.

use rand_chacha::rand_core::{RngCore, SeedableRng};

/// Why a candidate was evaluated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// The initial Latin-hypercube design.
    Design,
    /// The model's largest expected improvement.
    Improvement,
    /// The model's minimum (the last batch).
    Minimum,
}

impl Phase {
    /// Its name in `calibration.csv`.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Design => "design",
            Phase::Improvement => "improvement",
            Phase::Minimum => "minimum",
        }
    }
}

/// The search's settings.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Parameters (the cube's dimension, ≥ 1).
    pub dimension: usize,
    /// Evaluations at most.
    pub evaluations: usize,
    /// The seed of the design and of the candidate sets.
    pub seed: u64,
    /// Candidates per batch after the design (run at the same time; ≥ 1).
    pub batch: usize,
    /// Candidates closer than this to an evaluated one (in every scaled parameter) are not
    /// asked for again: the resolution of the search, a fraction of each range.
    pub tolerance: f64,
}

/// One evaluation: where, why, and its misfit (NaN when the run failed).
#[derive(Clone, Debug)]
pub struct Evaluated {
    /// The point in the unit cube.
    pub u: Vec<f64>,
    /// Why it was evaluated.
    pub phase: Phase,
    /// Its misfit.
    pub misfit: f64,
}

/// The search's record.
#[derive(Clone, Debug)]
pub struct Trace {
    /// The evaluations in the order they were asked for.
    pub evaluations: Vec<Evaluated>,
    /// The modelled misfit at each evaluation (the final model's mean; NaN without a model).
    pub modelled: Vec<f64>,
    /// The index of the best: the lowest modelled misfit (the lowest misfit without a model).
    pub best: Option<usize>,
    /// Whether the model expected no further improvement beyond the tolerance (else the
    /// evaluations ran out, or the search was stopped).
    pub converged: bool,
}

/// The size of the initial design for `d` parameters.
pub fn design_size(d: usize) -> usize {
    3 * d + 1
}

/// A uniform number in [0, 1).
fn uniform(r: &mut rand_chacha::ChaCha8Rng) -> f64 {
    (r.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A Latin-hypercube design of `n` points in [0, 1]^d: one point in each of the n strata of
/// every parameter, the strata paired at random.
pub fn latin_hypercube(n: usize, d: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut pts = vec![vec![0.0; d]; n];
    for k in 0..d {
        let mut strata: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let j = (r.next_u64() % (i as u64 + 1)) as usize;
            strata.swap(i, j);
        }
        for (p, s) in pts.iter_mut().zip(strata) {
            p[k] = (s as f64 + uniform(&mut r)) / n as f64;
        }
    }
    pts
}

/// The Matérn 5/2 correlation of two points at length scale `l`.
fn kernel(a: &[f64], b: &[f64], l: f64) -> f64 {
    let r = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
        / l;
    let s = 5f64.sqrt() * r;
    (1.0 + s + s * s / 3.0) * (-s).exp()
}

/// The lower Cholesky factor of the n×n matrix `a` (row-major), or `None` if not positive.
fn cholesky(a: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = a[i * n + j] - (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum::<f64>();
            if i == j {
                if s <= 0.0 {
                    return None;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    Some(l)
}

/// Solves L z = b (forward).
fn forward(l: &[f64], n: usize, b: &[f64]) -> Vec<f64> {
    let mut z = vec![0.0; n];
    for i in 0..n {
        z[i] = (b[i] - (0..i).map(|k| l[i * n + k] * z[k]).sum::<f64>()) / l[i * n + i];
    }
    z
}

/// Solves Lᵀ z = b (backward).
fn backward(l: &[f64], n: usize, b: &[f64]) -> Vec<f64> {
    let mut z = vec![0.0; n];
    for i in (0..n).rev() {
        z[i] = (b[i] - (i + 1..n).map(|k| l[k * n + i] * z[k]).sum::<f64>()) / l[i * n + i];
    }
    z
}

/// A Gaussian-process model of the misfit over the evaluated points.
#[derive(Clone)]
struct Model {
    x: Vec<Vec<f64>>,
    /// The misfits standardised (mean 0, unit variance).
    y: Vec<f64>,
    mean: f64,
    sd: f64,
    length: f64,
    noise: f64,
    l: Vec<f64>,
    alpha: Vec<f64>,
}

/// The length scales (of the unit cube) and noise variances (of the standardised misfit)
/// among which the marginal likelihood chooses.
const LENGTHS: [f64; 8] = [0.03, 0.06, 0.1, 0.15, 0.22, 0.33, 0.5, 0.8];
const NOISES: [f64; 6] = [1e-6, 1e-3, 0.01, 0.03, 0.1, 0.3];

impl Model {
    /// The model with `length` and `noise` over (x, standardised y), with its log marginal
    /// likelihood; `None` if the matrix is not positive.
    fn with(
        x: &[Vec<f64>],
        y: &[f64],
        mean: f64,
        sd: f64,
        length: f64,
        noise: f64,
    ) -> Option<(Model, f64)> {
        let n = x.len();
        let mut k = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                k[i * n + j] =
                    kernel(&x[i], &x[j], length) + if i == j { noise + 1e-10 } else { 0.0 };
            }
        }
        let l = cholesky(&k, n)?;
        let alpha = backward(&l, n, &forward(&l, n, y));
        let fit: f64 = y.iter().zip(&alpha).map(|(a, b)| a * b).sum();
        let logdet: f64 = (0..n).map(|i| l[i * n + i].ln()).sum();
        let lml = -0.5 * fit - logdet;
        Some((
            Model {
                x: x.to_vec(),
                y: y.to_vec(),
                mean,
                sd,
                length,
                noise,
                l,
                alpha,
            },
            lml,
        ))
    }

    /// The model of misfits `f` at `x` (failed runs, NaN, taken as the worst misfit seen),
    /// its length scale and noise of largest marginal likelihood; `None` below two finite
    /// misfits.
    fn fit(x: &[Vec<f64>], f: &[f64]) -> Option<Model> {
        let finite: Vec<f64> = f.iter().copied().filter(|v| v.is_finite()).collect();
        if finite.len() < 2 {
            return None;
        }
        let worst = finite.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b));
        // The model is of the squared misfit: smooth (parabolic) at a minimum where the misfit,
        // a root mean square, has a corner.
        let f: Vec<f64> = f
            .iter()
            .map(|v| if v.is_finite() { v * v } else { worst * worst })
            .collect();
        let mean = f.iter().sum::<f64>() / f.len() as f64;
        let sd = (f.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / f.len() as f64).sqrt();
        let sd = if sd > 0.0 { sd } else { 1.0 };
        let y: Vec<f64> = f.iter().map(|v| (v - mean) / sd).collect();
        let mut best: Option<(Model, f64)> = None;
        for &length in &LENGTHS {
            for &noise in &NOISES {
                if let Some((m, lml)) = Model::with(x, &y, mean, sd, length, noise) {
                    if best.as_ref().is_none_or(|(_, b)| lml > *b) {
                        best = Some((m, lml));
                    }
                }
            }
        }
        best.map(|(m, _)| m)
    }

    /// The model's mean and standard deviation (standardised units) at `u`.
    fn predict(&self, u: &[f64]) -> (f64, f64) {
        let n = self.x.len();
        let ks: Vec<f64> = self.x.iter().map(|x| kernel(x, u, self.length)).collect();
        let mu = ks.iter().zip(&self.alpha).map(|(a, b)| a * b).sum();
        let v = forward(&self.l, n, &ks);
        let var = (1.0 - v.iter().map(|x| x * x).sum::<f64>()).max(1e-12);
        (mu, var.sqrt())
    }

    /// The modelled misfit at `u`.
    fn misfit(&self, u: &[f64]) -> f64 {
        (self.mean + self.sd * self.predict(u).0).max(0.0).sqrt()
    }

    /// The same model with (u, its own mean) added: a batch's "kriging believer".
    fn believing(&self, u: &[f64]) -> Model {
        let mu = self.predict(u).0;
        let mut x = self.x.clone();
        x.push(u.to_vec());
        let mut y = self.y.clone();
        y.push(mu);
        Model::with(&x, &y, self.mean, self.sd, self.length, self.noise)
            .map(|(m, _)| m)
            .unwrap_or_else(|| self.clone())
    }
}

/// The standard normal density and distribution function.
fn phi(z: f64) -> f64 {
    (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

fn big_phi(z: f64) -> f64 {
    // Abramowitz & Stegun 7.1.26 for erf (|error| < 1.5e-7), enough to rank candidates.
    let x = z.abs() / 2f64.sqrt();
    let t = 1.0 / (1.0 + 0.3275911 * x);
    let poly = t
        * (0.254829592
            + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))));
    let erf = 1.0 - poly * (-x * x).exp();
    if z >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
    }
}

/// The expected improvement below `best` (standardised) at `u`.
fn improvement(m: &Model, u: &[f64], best: f64) -> f64 {
    let (mu, s) = m.predict(u);
    let z = (best - mu) / s;
    (best - mu) * big_phi(z) + s * phi(z)
}

/// The candidates a batch chooses among: a fine grid in one dimension, else seeded random
/// points and small steps around the best evaluated ones.
fn candidates(d: usize, seed: u64, round: u64, near: &[Vec<f64>]) -> Vec<Vec<f64>> {
    if d == 1 {
        return (0..=2000).map(|k| vec![k as f64 / 2000.0]).collect();
    }
    let mut r =
        rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ (round.wrapping_mul(0x9E37_79B9_7F4A_7C15)));
    let mut c: Vec<Vec<f64>> = (0..4096)
        .map(|_| (0..d).map(|_| uniform(&mut r)).collect())
        .collect();
    for p in near {
        for scale in [0.1, 0.03, 0.01] {
            for _ in 0..64 {
                c.push(
                    p.iter()
                        .map(|x| (x + scale * (2.0 * uniform(&mut r) - 1.0)).clamp(0.0, 1.0))
                        .collect(),
                );
            }
        }
    }
    c
}

/// Whether `u` is within the tolerance of any of `pts` in every parameter.
fn taken(u: &[f64], pts: &[Vec<f64>], tol: f64) -> bool {
    pts.iter()
        .any(|p| p.iter().zip(u).all(|(a, b)| (a - b).abs() < tol))
}

/// The index of the evaluation of lowest modelled misfit (of lowest misfit without a model).
fn best_of(done: &[Evaluated], model: Option<&Model>) -> Option<usize> {
    let score = |e: &Evaluated| match model {
        Some(m) if e.misfit.is_finite() => m.misfit(&e.u),
        _ if e.misfit.is_finite() => e.misfit,
        _ => f64::INFINITY,
    };
    (0..done.len())
        .filter(|&k| done[k].misfit.is_finite())
        .min_by(|&a, &b| score(&done[a]).total_cmp(&score(&done[b])))
}

/// Minimises the misfit over the unit cube. `evaluate` gets each batch of new candidates (and
/// why they are asked for) and returns their misfits (NaN for a failed run), or `None` to stop
/// the search (an interrupt).
pub fn minimise(
    settings: &Settings,
    mut evaluate: impl FnMut(&[Vec<f64>], Phase) -> Option<Vec<f64>>,
) -> Trace {
    let d = settings.dimension;
    let mut done: Vec<Evaluated> = Vec::new();
    let mut stopped = false;
    let mut ask = |batch: Vec<Vec<f64>>, phase: Phase, done: &mut Vec<Evaluated>| -> bool {
        match evaluate(&batch, phase) {
            Some(m) => {
                done.extend(batch.into_iter().zip(m).map(|(u, misfit)| Evaluated {
                    u,
                    phase,
                    misfit,
                }));
                true
            }
            None => false,
        }
    };
    let mut design = latin_hypercube(design_size(d), d, settings.seed);
    design.truncate(settings.evaluations);
    stopped |= !ask(design, Phase::Design, &mut done);
    let mut converged = false;
    let mut round = 0;
    while !stopped && done.len() < settings.evaluations {
        round += 1;
        let x: Vec<Vec<f64>> = done.iter().map(|e| e.u.clone()).collect();
        let f: Vec<f64> = done.iter().map(|e| e.misfit).collect();
        let room = settings.evaluations - done.len();
        let size = settings.batch.min(room);
        let mut batch: Vec<Vec<f64>> = Vec::new();
        let mut phase = Phase::Improvement;
        match Model::fit(&x, &f) {
            None => {
                // Fewer than two runs finished: more of the cube, at random.
                let mut r =
                    rand_chacha::ChaCha8Rng::seed_from_u64(settings.seed.wrapping_add(round));
                batch = (0..size)
                    .map(|_| (0..d).map(|_| uniform(&mut r)).collect())
                    .collect();
            }
            Some(model) => {
                let order = {
                    let mut k: Vec<usize> = (0..done.len())
                        .filter(|&k| done[k].misfit.is_finite())
                        .collect();
                    k.sort_by(|&a, &b| {
                        model
                            .misfit(&done[a].u)
                            .total_cmp(&model.misfit(&done[b].u))
                    });
                    k
                };
                let near: Vec<Vec<f64>> =
                    order.iter().take(5).map(|&k| done[k].u.clone()).collect();
                let cands = candidates(d, settings.seed, round, &near);
                let mut m = model.clone();
                // The last batch exploits: the model's minimum first.
                if room <= settings.batch {
                    let lowest = cands
                        .iter()
                        .filter(|c| !taken(c, &x, settings.tolerance))
                        .min_by(|a, b| model.predict(a).0.total_cmp(&model.predict(b).0));
                    if let Some(c) = lowest {
                        batch.push(c.clone());
                        m = m.believing(c);
                        phase = Phase::Minimum;
                    }
                }
                while batch.len() < size {
                    let best = order
                        .iter()
                        .map(|&k| m.predict(&done[k].u).0)
                        .fold(f64::INFINITY, f64::min);
                    let mut all = x.clone();
                    all.extend(batch.iter().cloned());
                    let pick = cands
                        .iter()
                        .filter(|c| !taken(c, &all, settings.tolerance))
                        .map(|c| (c, improvement(&m, c, best)))
                        .max_by(|a, b| a.1.total_cmp(&b.1));
                    match pick {
                        Some((c, ei)) if ei > 1e-9 => {
                            m = m.believing(c);
                            batch.push(c.clone());
                        }
                        _ => break,
                    }
                }
            }
        }
        if batch.is_empty() {
            converged = true;
            break;
        }
        stopped |= !ask(batch, phase, &mut done);
    }
    let x: Vec<Vec<f64>> = done.iter().map(|e| e.u.clone()).collect();
    let f: Vec<f64> = done.iter().map(|e| e.misfit).collect();
    let model = Model::fit(&x, &f);
    let modelled = done
        .iter()
        .map(|e| model.as_ref().map(|m| m.misfit(&e.u)).unwrap_or(f64::NAN))
        .collect();
    Trace {
        best: best_of(&done, model.as_ref()),
        evaluations: done,
        modelled,
        converged,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(d: usize, n: usize) -> Settings {
        Settings {
            dimension: d,
            evaluations: n,
            seed: 7,
            batch: 2,
            tolerance: 1e-3,
        }
    }

    fn run(s: &Settings, f: impl Fn(&[f64]) -> f64) -> Trace {
        minimise(s, |batch, _| Some(batch.iter().map(|u| f(u)).collect()))
    }

    /// A deterministic roughness in [−1, 1] that changes completely within 1e-3 of the cube,
    /// as a DEM misfit does with its parameters.
    fn rough(u: &[f64]) -> f64 {
        let h = u.iter().fold(0u64, |a, x| {
            a.wrapping_mul(31).wrapping_add((x * 1e6) as u64)
        });
        let h = h.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 11;
        2.0 * h as f64 / (1u64 << 53) as f64 - 1.0
    }

    fn best(t: &Trace) -> &[f64] {
        &t.evaluations[t.best.expect("a best")].u
    }

    #[test]
    fn the_design_fills_every_stratum() {
        let pts = latin_hypercube(7, 3, 11);
        for k in 0..3 {
            let mut strata: Vec<usize> = pts.iter().map(|p| (p[k] * 7.0) as usize).collect();
            strata.sort();
            assert_eq!(strata, (0..7).collect::<Vec<_>>());
        }
        assert_eq!(pts, latin_hypercube(7, 3, 11));
        assert_ne!(pts, latin_hypercube(7, 3, 12));
    }

    #[test]
    fn the_normal_distribution_function() {
        // Φ(0) = 1/2, Φ(1.959964) = 0.975, Φ(−1) = 0.158655 (tables), to the 1.5e-7 of A&S.
        assert!((big_phi(0.0) - 0.5).abs() < 1e-7);
        assert!((big_phi(1.959964) - 0.975).abs() < 2e-7);
        assert!((big_phi(-1.0) - 0.158655).abs() < 2e-6);
    }

    #[test]
    fn finds_the_minimum_of_a_smooth_and_of_a_rough_misfit() {
        // 1D, V-shaped as a root-mean-square misfit is: within 0.01 of 0.3127 in 16.
        let t = run(&settings(1, 16), |u| (u[0] - 0.3127).abs());
        assert!((best(&t)[0] - 0.3127).abs() < 0.01, "{:?}", best(&t));
        // The same with roughness of 0.03 (a tenth of the misfit's range over a third of the
        // box): within 0.05.
        let t = run(&settings(1, 20), |u| {
            (u[0] - 0.3127).abs() + 0.03 * rough(u)
        });
        assert!((best(&t)[0] - 0.3127).abs() < 0.05, "{:?}", best(&t));
        // 2D, anisotropic and rotated: within 0.03 of (0.71, 0.18) in 40.
        let f = |u: &[f64]| {
            let (x, y) = (u[0] - 0.71, u[1] - 0.18);
            ((x + 0.5 * y).powi(2) + 10.0 * (y - 0.2 * x).powi(2)).sqrt()
        };
        let t = run(&settings(2, 40), f);
        let b = best(&t);
        assert!(
            (b[0] - 0.71).abs() < 0.03 && (b[1] - 0.18).abs() < 0.03,
            "{b:?}"
        );
    }

    #[test]
    fn keeps_to_the_bounds_and_survives_failed_runs() {
        // The minimum outside the box: the best is on its edge; runs failing (NaN) on a third
        // of the box do not stop the search.
        let t = run(&settings(2, 30), |u| {
            if u[1] > 0.66 {
                f64::NAN
            } else {
                ((u[0] - 1.4).powi(2) + (u[1] - 0.4).powi(2)).sqrt()
            }
        });
        assert!(t
            .evaluations
            .iter()
            .all(|e| e.u.iter().all(|x| (0.0..=1.0).contains(x))));
        let b = best(&t);
        assert!(b[0] > 0.95 && (b[1] - 0.4).abs() < 0.05, "{b:?}");
    }

    #[test]
    fn the_budget_and_a_stop_are_honoured() {
        let f = |u: &[f64]| (u[0] - 0.2).abs() + (u[1] - 0.9).powi(2);
        assert_eq!(run(&settings(2, 12), f).evaluations.len(), 12);
        // Stopped after the design: its 7 evaluations, then nothing.
        let mut calls = 0;
        let t = minimise(&settings(2, 40), |b, _| {
            calls += 1;
            (calls == 1).then(|| b.iter().map(|u| f(u)).collect())
        });
        assert_eq!(t.evaluations.len(), 7);
        // The same seed, the same candidates; another seed, others.
        let a = run(&settings(2, 12), f);
        let b = run(&settings(2, 12), f);
        let us = |t: &Trace| {
            t.evaluations
                .iter()
                .map(|e| e.u.clone())
                .collect::<Vec<_>>()
        };
        assert_eq!(us(&a), us(&b));
        let mut s = settings(2, 12);
        s.seed = 8;
        assert_ne!(us(&a), us(&run(&s, f)));
    }
}
