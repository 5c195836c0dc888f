//! Grain material and the effective contact constants R*, E*, G* of docs/physics.md.

use serde::{Deserialize, Serialize};

/// Elastic, frictional grain material (SI units).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Material {
    /// Shear modulus G of the grain (Pa).
    pub shear_modulus: f64,
    /// Poisson's ratio ν, in (−1, 0.5).
    pub poisson_ratio: f64,
    /// Density of the grain (kg/m³).
    pub density: f64,
    /// Interparticle friction coefficient μ.
    pub friction: f64,
}

impl Material {
    /// Glass beads as simulated in the report: G = 30 GPa, ν = 0.15 (the beads' 0.21 replaced),
    /// μ = 0.32, 2500 kg/m³ (report §3.1, docs/physics.md).
    pub const GLASS_BEADS: Material = Material {
        shear_modulus: 30e9,
        poisson_ratio: 0.15,
        density: 2500.0,
        friction: 0.32,
    };

    /// Quartz: G = 29 GPa and ν = 0.15 as used for quartz spheres by the report's group
    /// (Ng & Dobry 1994, J. Geotech. Eng. 120(2)); μ = 0.5, a typical measured quartz-on-quartz
    /// interparticle friction (Procter & Barton 1974 give 0.45–0.55); density 2650 kg/m³.
    pub const QUARTZ: Material = Material {
        shear_modulus: 29e9,
        poisson_ratio: 0.15,
        density: 2650.0,
        friction: 0.5,
    };

    /// Young's modulus E = 2G(1 + ν) (Pa).
    pub fn youngs_modulus(&self) -> f64 {
        2.0 * self.shear_modulus * (1.0 + self.poisson_ratio)
    }

    /// Effective modulus E* for two spheres of this material: 1/E* = 2(1 − ν²)/E (Pa).
    pub fn e_star(&self) -> f64 {
        self.youngs_modulus() / (2.0 * (1.0 - self.poisson_ratio * self.poisson_ratio))
    }

    /// Effective shear modulus G* for two spheres of this material: 1/G* = 2(2 − ν)/G (Pa).
    pub fn g_star(&self) -> f64 {
        self.shear_modulus / (2.0 * (2.0 - self.poisson_ratio))
    }

    /// Rayleigh-wave time step of a sphere of radius `r` (s): π r √(ρ/G) / (0.1631 ν + 0.8766).
    pub fn rayleigh_time_step(&self, r: f64) -> f64 {
        std::f64::consts::PI * r * (self.density / self.shear_modulus).sqrt()
            / (0.1631 * self.poisson_ratio + 0.8766)
    }
}

/// Effective radius R* = R1 R2 / (R1 + R2) (m).
#[inline]
pub fn r_star(r1: f64, r2: f64) -> f64 {
    r1 * r2 / (r1 + r2)
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn effective_moduli_closed_form() {
        let m = Material::GLASS_BEADS;
        // E = 69 GPa; E* = 69e9 / (2 (1 − 0.0225)) = 35.294 GPa; G* = 30e9 / (2 · 1.85) = 8.108 GPa.
        assert!((m.youngs_modulus() - 69e9).abs() < 1.0);
        assert!((m.e_star() - 69e9 / 1.955).abs() < 1.0);
        assert!((m.g_star() - 30e9 / 3.7).abs() < 1.0);
    }
}
