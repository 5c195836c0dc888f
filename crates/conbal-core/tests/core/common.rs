//! Set-up shared by the integration tests: the dynamics of the glass-bead runs and the loose
//! packing they start from.

use conbal_core::math::Dim;
use conbal_core::packing::PackingSpec;
use conbal_core::state::{Dynamics, TimeStep};

/// Rotation on, local damping 0.7, half the stiffness time step, a 0.05 mm skin.
pub fn dynamics() -> Dynamics {
    Dynamics {
        rotation: true,
        local_damping: 0.7,
        density_scaling: 1.0,
        time_step: TimeStep::Stiffness(0.5),
        skin: 0.05e-3,
        retune_every: 100,
    }
}

/// `count` spheres of radii 0.5 and 0.75 mm in equal numbers at porosity 0.7 (3D) or 0.55 (2D),
/// placed with `seed`.
pub fn loose(dim: Dim, count: usize, seed: u64) -> PackingSpec {
    PackingSpec {
        dim,
        count,
        radii: vec![0.5e-3, 0.75e-3],
        fractions: vec![0.5, 0.5],
        grading: None,
        initial_porosity: if dim == Dim::Two { 0.55 } else { 0.7 },
        seed,
        thickness: None,
    }
}
