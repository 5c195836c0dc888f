//! The persistent state of a simulation: [`World`] (what a checkpoint holds), its particles and
//! its periodic cell. Nothing here advances the state; the step pipeline is in [`crate::step`].
//!
//! Particle velocities are *fluctuations* about the affine field v = L x; a particle moves by
//! (v + L x) dt and the cell by dH = L H dt, so a particle with zero fluctuation follows the cell
//! exactly.

pub mod check;
pub mod tile;

pub use crate::cell::Cell;
pub use crate::particles::Particles;
pub use crate::ranks::Whole;
pub use check::InvalidState;
pub use tile::{tile_packing, tile_range, TileError};

use crate::contact::Neighbours;
use crate::control::{ControlSpec, ServoMemory};
use crate::law::{ContactLaw, LawSpec};
use crate::material::Material;
use crate::math::Dim;
use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// Rule for the time step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum TimeStep {
    /// A fixed step (s).
    Fixed(f64),
    /// A fraction of the Rayleigh step of the smallest sphere.
    Rayleigh(f64),
    /// `safety` × min over particles of √(m/K) (and √(I/K_rot) with rotation), K the sum of the
    /// current contact stiffnesses on the particle; re-estimated at every neighbour rebuild and
    /// every [`Dynamics::retune_every`] steps, never above the Rayleigh step of the smallest sphere.
    /// √(m/K) is itself 1/√2 of the Gershgorin bound √(2m/K) of the central-difference limit.
    Stiffness(f64),
}

/// Integration settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Dynamics {
    /// Particles rotate (false: spins stay zero, as in CONBAL-P's full-law runs).
    pub rotation: bool,
    /// Cundall's local non-viscous damping coefficient α in [0, 1).
    pub local_damping: f64,
    /// Mass scaling factor (≥ 1 scales inertia up for larger steps; 1 = true density).
    pub density_scaling: f64,
    /// Time-step rule.
    pub time_step: TimeStep,
    /// Verlet skin (m): pairs closer than r_i + r_j + skin are listed.
    pub skin: f64,
    /// Steps between time-step and servo-stiffness re-estimates.
    pub retune_every: u64,
}

/// Energy bookkeeping (J), accumulated since the start of the run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Energy {
    /// Work done on the sample by the cell: ∫ V σ : dε.
    pub boundary_work: f64,
    /// Dissipated by contact friction.
    pub friction: f64,
    /// Dissipated by local non-viscous damping.
    pub local_damping: f64,
    /// Dissipated by viscous contact damping (the rolling dashpot included).
    pub viscous: f64,
    /// Dissipated by rolling and twisting slip.
    pub rolling: f64,
    /// Kinetic energy of the fluctuations (translation + rotation), at the last step.
    pub kinetic: f64,
}

/// What the scenario fixes for a run, apart from the state that stepping changes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Params {
    /// Grain material.
    pub material: Material,
    /// Integration settings.
    pub dynamics: Dynamics,
    /// The limiting void ratios of the packing's grains, when known: the reference of its
    /// relative density.
    pub void_ratio_limits: Option<crate::packing::VoidRatioLimits>,
}

/// The persistent state of a simulation with its parameters; a checkpoint is a serialized
/// `World` (plus the program). The masses and inertias are a cache derived from the radii and
/// the parameters, made again when a world is read; the measures are the last step's; the ranks
/// are the run's context. Neither the cache nor the ranks are saved.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(from = "Saved")]
pub struct World {
    /// What the scenario fixed for the run: the grains' material, the integration settings,
    /// the packing's void-ratio limits. The rest is the state, which stepping changes.
    pub params: Params,
    /// Periodic cell.
    pub cell: Cell,
    /// The spheres.
    pub particles: Particles,
    /// Masses (kg), density-scaled: derived from the radii and the parameters
    /// ([`World::derive_bodies`]), never saved.
    #[serde(skip)]
    pub mass: Vec<f64>,
    /// Moments of inertia (kg m²), density-scaled: derived likewise, never saved.
    #[serde(skip)]
    pub inertia: Vec<f64>,
    /// Contact law with the histories of the listed pairs (parallel to `nb.pairs`).
    pub law: ContactLaw,
    /// Neighbour list.
    pub nb: Neighbours,
    /// Control of the cell.
    pub control: ControlSpec,
    /// The servo's accumulated errors in the current stage (reset when a stage begins).
    pub servo: ServoMemory,
    /// Steps done.
    pub step: u64,
    /// Simulated time (s).
    pub time: f64,
    /// Current time step (s).
    pub dt: f64,
    /// Time step of the previous step (s), 0 before the first: the velocity kick at t spans
    /// ½(dt_prev + dt), which keeps central differences second-order and symplectic when the
    /// time step is re-estimated during a run.
    pub dt_prev: f64,
    /// Accumulated strain −∫ sym(L) dt, compression positive.
    pub strain: DMat3,
    /// Energy bookkeeping.
    pub energy: Energy,
    /// Last step's measurements.
    pub measures: Measures,
    /// The ranks the world is stepped on: one, or several of which this holds a part and knows
    /// the whole through (docs/parallel.md). Never saved: checkpoints hold whole worlds.
    #[serde(skip)]
    pub ranks: crate::ranks::Ranks,
}

/// The mass (kg) and moment of inertia (kg m²) of a sphere of radius `r` (m) at density `rho`
/// (kg/m³): m = ρ 4/3 π r³, I = 2/5 m r².
pub fn body_of(r: f64, rho: f64) -> (f64, f64) {
    let m = rho * 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    (m, 0.4 * m * r * r)
}

/// [`body_of`] for every radius: the masses and the inertias.
pub fn bodies_of(radius: &[f64], rho: f64) -> (Vec<f64>, Vec<f64>) {
    radius.iter().map(|&r| body_of(r, rho)).unzip()
}

/// What a checkpoint holds of a [`World`]: every field but the cache and the ranks, in the
/// world's order.
#[derive(Deserialize)]
struct Saved {
    params: Params,
    cell: Cell,
    particles: Particles,
    law: ContactLaw,
    nb: Neighbours,
    control: ControlSpec,
    servo: ServoMemory,
    step: u64,
    time: f64,
    dt: f64,
    dt_prev: f64,
    strain: DMat3,
    energy: Energy,
    measures: Measures,
}

impl From<Saved> for World {
    fn from(s: Saved) -> World {
        let mut w = World {
            params: s.params,
            cell: s.cell,
            particles: s.particles,
            mass: Vec::new(),
            inertia: Vec::new(),
            law: s.law,
            nb: s.nb,
            control: s.control,
            servo: s.servo,
            step: s.step,
            time: s.time,
            dt: s.dt,
            dt_prev: s.dt_prev,
            strain: s.strain,
            energy: s.energy,
            measures: s.measures,
            ranks: Default::default(),
        };
        w.derive_bodies();
        w
    }
}

/// Measurements of the last step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Measures {
    /// Love–Weber stress (Pa), compression positive, symmetric part.
    pub stress: DMat3,
    /// Unbalanced-force ratio: mean |ΣF| per particle / mean contact force.
    pub unbalanced: f64,
    /// Contacts (pairs with overlap).
    pub contacts: usize,
    /// Sliding contacts.
    pub sliding: usize,
    /// Servo stiffness per Voigt component (Pa per unit strain), Σ k_n l_a l_b ... / V.
    pub stiffness: [f64; 6],
}

impl Default for Measures {
    fn default() -> Measures {
        Measures {
            stress: DMat3::ZERO,
            unbalanced: 1.0,
            contacts: 0,
            sliding: 0,
            stiffness: [0.0; 6],
        }
    }
}

impl World {
    /// Builds a world; masses from the material density times `dynamics.density_scaling`.
    pub fn new(
        cell: Cell,
        particles: Particles,
        material: Material,
        law: LawSpec,
        dynamics: Dynamics,
    ) -> World {
        let dim = cell.dim;
        let n = particles.len();
        let mut particles = particles;
        if dim == Dim::Two {
            for p in particles.pos.iter_mut() {
                p.z = 0.0;
            }
        }
        let mut w = World {
            nb: Neighbours {
                disp: vec![DVec3::ZERO; n],
                h_ref: cell.h,
                pending: true,
                ..Default::default()
            },
            cell,
            particles,
            mass: Vec::new(),
            inertia: Vec::new(),
            params: Params {
                material,
                dynamics,
                void_ratio_limits: None,
            },
            law: ContactLaw::new(law),
            control: ControlSpec::fixed(),
            servo: ServoMemory::default(),
            step: 0,
            time: 0.0,
            dt: 0.0,
            dt_prev: 0.0,
            strain: DMat3::ZERO,
            energy: Energy::default(),
            measures: Measures::default(),
            ranks: Default::default(),
        };
        w.derive_bodies();
        w.dt = w.rayleigh_cap();
        w
    }

    /// Makes the masses and inertias from the radii and the parameters: m = ρ s 4/3 π r³ (ρ the
    /// material's density, s the density scaling, a sphere's mass in 2D too) and I = 2/5 m r².
    pub fn derive_bodies(&mut self) {
        let rho = self.params.material.density * self.params.dynamics.density_scaling;
        let (mass, inertia) = bodies_of(&self.particles.radius, rho);
        self.mass = mass;
        self.inertia = inertia;
    }

    /// Dimension of the world.
    pub fn dim(&self) -> Dim {
        self.cell.dim
    }

    /// Sums and extremes over every particle (of the whole world, for a part of one). The
    /// sums run in label order, so that they do not change when particles are renumbered.
    pub fn whole(&self) -> Whole {
        self.ranks.whole(&self.particles)
    }

    /// Smallest radius (m).
    pub fn r_min(&self) -> f64 {
        self.ranks.r_min(&self.particles.radius)
    }

    /// Largest radius (m).
    pub fn r_max(&self) -> f64 {
        self.ranks.r_max(&self.particles.radius)
    }

    /// The Rayleigh step of the smallest sphere (s) under the time-step rule: the cap of every
    /// estimate, and the rule's value when it is fixed or a fraction of the Rayleigh step.
    pub fn rayleigh_cap(&self) -> f64 {
        let r = self.r_min();
        let mut m = self.params.material;
        m.density *= self.params.dynamics.density_scaling;
        match self.params.dynamics.time_step {
            TimeStep::Fixed(dt) => dt,
            TimeStep::Rayleigh(f) => f * m.rayleigh_time_step(r),
            TimeStep::Stiffness(_) => m.rayleigh_time_step(r),
        }
    }

    /// Porosity: 1 − V_solid / V_cell in 3D; area porosity on the plane x3 = 0 in 2D.
    pub fn porosity(&self) -> f64 {
        let w = self.whole();
        match self.dim() {
            Dim::Three => 1.0 - w.volume / self.cell.volume(),
            Dim::Two => 1.0 - w.area / self.cell.area(),
        }
    }

    /// Void ratio e = n / (1 − n), n the porosity (area porosity in 2D).
    pub fn void_ratio(&self) -> f64 {
        let n = self.porosity();
        n / (1.0 - n)
    }

    /// Relative density Dr = (e_max − e) / (e_max − e_min) (a fraction), if the limits are known.
    pub fn relative_density(&self) -> Option<f64> {
        self.params
            .void_ratio_limits
            .map(|l| l.relative_density(self.void_ratio()))
    }

    /// Kinetic energy of the fluctuating motion at mid-step velocities (J).
    pub fn kinetic_energy(&self) -> f64 {
        let p = &self.particles;
        let mut e = 0.0;
        for i in 0..p.len() {
            e += 0.5 * self.mass[i] * p.vel[i].length_squared();
            if self.params.dynamics.rotation {
                e += 0.5 * self.inertia[i] * p.spin[i].length_squared();
            }
        }
        e
    }
}
