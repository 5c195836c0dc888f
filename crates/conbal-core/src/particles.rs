//! Spheres as a structure of arrays (SI units).

use glam::DVec3;
use serde::{Deserialize, Serialize};

/// Spheres, structure of arrays (SI units).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Particles {
    /// Centres (m); in 2D x3 = 0.
    pub pos: Vec<DVec3>,
    /// Fluctuating velocities (m/s) about the affine field L x.
    pub vel: Vec<DVec3>,
    /// Angular velocities (rad/s).
    pub spin: Vec<DVec3>,
    /// Radii (m).
    pub radius: Vec<f64>,
    /// Label of each particle in the input (0-based). The engine reorders particles in space at
    /// neighbour rebuilds for memory locality; exports list particles by this label.
    pub id: Vec<u32>,
}

impl Particles {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.pos.len()
    }
    /// Whether there are no particles.
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }
    /// Particles at rest with the given centres and radii.
    pub fn at_rest(pos: Vec<DVec3>, radius: Vec<f64>) -> Particles {
        let n = pos.len();
        Particles {
            pos,
            vel: vec![DVec3::ZERO; n],
            spin: vec![DVec3::ZERO; n],
            radius,
            id: (0..n as u32).collect(),
        }
    }

    /// Indices of the particles in label order: `order()[k]` holds the particle labelled k.
    pub fn order(&self) -> Vec<usize> {
        let mut o: Vec<usize> = (0..self.len()).collect();
        o.sort_unstable_by_key(|&i| self.id[i]);
        o
    }
}
