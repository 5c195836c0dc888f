//! Small-strain stiffness by strain probes (docs/physics.md, "Cyclic element tests"): from copies
//! of the state at the stage start, each Voigt strain component in turn is changed by +δ and by
//! −δ (every other component held at zero strain), the copy is let come to equilibrium in the
//! fixed cell, and column J of the tangent stiffness is the central difference
//! C_IJ = (σ_I(+δ) − σ_I(−δ)) / (2δ). Shear components are probed by engineering strain
//! (γ12 = 2ε12 = δ), so C is the usual Voigt matrix (3D: 11, 22, 33, 12, 13, 23; 2D: 11, 22, 12)
//! and an isotropic medium has C44 = G. The probes run in parallel and deterministically.

use super::{RunError, Stop};
use crate::control::{Component, ControlSpec};
use crate::math::{get, Dim, VOIGT};
use crate::state::{TimeStep, World};
use crate::step::Pipeline;
use serde::{Deserialize, Serialize};

/// A stiffness stage.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StiffnessSpec {
    /// Probe strain δ (engineering strain for shear components).
    pub increment: f64,
    /// Steps over which each probe's strain is applied.
    pub steps: u64,
    /// Equilibrium after a probe: the unbalanced-force ratio at most this.
    pub unbalanced: f64,
    /// At most this many steps of relaxation after a probe.
    pub max_relax: u64,
}

/// The measured stiffness.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stiffness {
    /// Voigt components probed, as names ("11", "22", ...).
    pub components: Vec<String>,
    /// C_IJ (Pa): row I the stress component, column J the strain component.
    pub matrix: Vec<Vec<f64>>,
    /// Bulk modulus of the isotropic part (Pa): 3D K = (A + 2B)/9 (Voigt average); 2D, of the
    /// plane, K = (C11 + C22 + 2 C12)/4.
    pub bulk: f64,
    /// Shear modulus of the isotropic part (Pa): 3D G = (A − B + 3C)/15; 2D
    /// G = (C11 + C22 − 2 C12 + 4 C66)/8.
    pub shear: f64,
    /// Poisson's ratio of the isotropic part: 3D (3K − 2G)/(2(3K + G)); 2D (K − G)/(K + G).
    pub poisson: f64,
    /// Mean stress of the state (Pa).
    pub p: f64,
    /// Relative asymmetry max |C_IJ − C_JI| / max |C_II|.
    pub asymmetry: f64,
    /// The largest unbalanced-force ratio at which a probe was measured.
    pub unbalanced: f64,
}

/// Voigt indices of the components of `dim`.
fn components(dim: Dim) -> Vec<usize> {
    (0..6).filter(|&c| dim.has_component(c)).collect()
}

/// The stress after probe component `c` by engineering strain `e` from `w0`.
fn probe(
    w0: &World,
    spec: &StiffnessSpec,
    c: usize,
    e: f64,
    stop: Stop,
) -> Result<(glam::DMat3, f64), RunError> {
    let mut w = w0.clone();
    let mut pipe = Pipeline::new();
    w.control = ControlSpec::fixed();
    pipe.step(&mut w)?;
    let dt = w.dt;
    w.params.dynamics.time_step = TimeStep::Fixed(dt);
    let tensor = if c < 3 { e } else { 0.5 * e };
    let mut ctl = ControlSpec::fixed();
    ctl.components[c] = Component::Rate(tensor / (spec.steps as f64 * dt));
    w.control = ctl;
    for _ in 0..spec.steps {
        pipe.step(&mut w)?;
        if stop.now() {
            return Err(RunError::Stopped);
        }
    }
    w.control = ControlSpec::fixed();
    let mut k = 0;
    loop {
        pipe.step(&mut w)?;
        if stop.now() {
            return Err(RunError::Stopped);
        }
        k += 1;
        if (k > 10 && w.measures.unbalanced <= spec.unbalanced) || k >= spec.max_relax {
            break;
        }
    }
    Ok((w.measures.stress, w.measures.unbalanced))
}

/// Measures the tangent stiffness of `world` (which is not changed); [`RunError::Stopped`] when
/// `stop` asks for it during a probe.
pub fn measure(world: &World, spec: &StiffnessSpec, stop: Stop) -> Result<Stiffness, RunError> {
    let dim = world.dim();
    let comps = components(dim);
    let jobs: Vec<(usize, f64)> = comps
        .iter()
        .flat_map(|&c| [(c, spec.increment), (c, -spec.increment)])
        .collect();
    let results = world
        .ranks
        .each(&jobs, |&(c, e)| probe(world, spec, c, e, stop))?;
    let n = comps.len();
    let mut m = vec![vec![0.0; n]; n];
    let mut worst = 0.0f64;
    for (j, _) in comps.iter().enumerate() {
        let (plus, up) = results[2 * j];
        let (minus, um) = results[2 * j + 1];
        worst = worst.max(up).max(um);
        for (i, &ci) in comps.iter().enumerate() {
            let (a, b) = VOIGT[ci];
            m[i][j] = (get(&plus, a, b) - get(&minus, a, b)) / (2.0 * spec.increment);
        }
    }
    let (bulk, shear, poisson) = isotropic_part(&m, dim);
    let diag = (0..n).fold(0.0f64, |x, i| x.max(m[i][i].abs()));
    let mut asym = 0.0f64;
    for (i, row) in m.iter().enumerate() {
        for (j, x) in row.iter().enumerate() {
            asym = asym.max((x - m[j][i]).abs());
        }
    }
    Ok(Stiffness {
        components: comps
            .iter()
            .map(|&c| crate::math::VOIGT_NAMES[c].to_string())
            .collect(),
        matrix: m,
        bulk,
        shear,
        poisson,
        p: crate::math::mean_normal(&world.measures.stress, dim),
        asymmetry: if diag > 0.0 { asym / diag } else { 0.0 },
        unbalanced: worst,
    })
}

/// Bulk and shear moduli and Poisson's ratio of the isotropic part of a Voigt stiffness (see
/// [`Stiffness`]).
pub fn isotropic_part(m: &[Vec<f64>], dim: Dim) -> (f64, f64, f64) {
    match dim {
        Dim::Three => {
            let a = m[0][0] + m[1][1] + m[2][2];
            let b = m[0][1] + m[0][2] + m[1][2];
            let c = m[3][3] + m[4][4] + m[5][5];
            let k = (a + 2.0 * b) / 9.0;
            let g = (a - b + 3.0 * c) / 15.0;
            (k, g, (3.0 * k - 2.0 * g) / (2.0 * (3.0 * k + g)))
        }
        Dim::Two => {
            let k = (m[0][0] + m[1][1] + 2.0 * m[0][1]) / 4.0;
            let g = (m[0][0] + m[1][1] - 2.0 * m[0][1] + 4.0 * m[2][2]) / 8.0;
            (k, g, (k - g) / (k + g))
        }
    }
}
