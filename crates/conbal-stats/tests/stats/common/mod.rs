//! Hand-built states shared by the tests: equal glass-bead spheres, `hertz-mindlin`, neighbour
//! list built, no step taken.
#![allow(dead_code)]
// Each test file compiles this module on its own and uses part of it.

use conbal_core::glam::DVec3;
use conbal_core::law::hertz_mindlin;
use conbal_core::law::LawSpec;
use conbal_core::material::Material;
use conbal_core::math::Dim;
use conbal_core::state::Cell;
use conbal_core::state::{Dynamics, Particles, TimeStep, World};
use conbal_core::step::Pipeline;

/// Friction of the hand-built states.
pub const MU: f64 = 0.32;

/// Spheres of radius `r` at `pos` in an orthogonal cell `size` (2D thickness 2r).
pub fn world(dim: Dim, size: DVec3, pos: Vec<DVec3>, r: f64) -> World {
    let n = pos.len();
    let m = Material::GLASS_BEADS;
    let mut w = World::new(
        Cell::orthogonal(dim, size, 2.0 * r),
        Particles::at_rest(pos, vec![r; n]),
        m,
        LawSpec::Spring(hertz_mindlin(&m, MU, 0.0)),
        Dynamics {
            rotation: true,
            local_damping: 0.7,
            density_scaling: 1.0,
            time_step: TimeStep::Stiffness(0.5),
            skin: 0.05e-3,
            retune_every: 100,
        },
    );
    Pipeline::new().rebuild(&mut w);
    w
}

/// Hexagonal monolayer of spheres of radius `r`, spacing 0.999 × 2r: two in a 1 × √3 cell.
pub fn hexagonal(r: f64) -> World {
    let s = 2.0 * r * 0.999;
    let h = s * 3f64.sqrt();
    world(
        Dim::Two,
        DVec3::new(s, h, 0.0),
        vec![
            DVec3::new(0.25 * s, 0.25 * h, 0.0),
            DVec3::new(0.75 * s, 0.75 * h, 0.0),
        ],
        r,
    )
}
