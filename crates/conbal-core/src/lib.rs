//! conbal-core: the physics of conbal — discrete element simulation of spheres in a deforming
//! periodic cell, laid out as the step pipeline. No file or terminal I/O.
//!
//! - [`state`]: the persistent state, [`state::World`] (particles, cell, contacts, clock, energy);
//! - [`contact`]: pair keys, the Verlet list, the pure neighbour search, history carry-over;
//! - [`law`]: the contact laws, one module per law, and [`law::ContactLaw`], a law with its
//!   histories;
//! - [`step`]: [`step::Pipeline::step`], one explicit step as the list of its stages;
//! - [`control`]: stress and strain targets turned into the cell's velocity gradient;
//! - [`program`]: loading programs (stages, each kind with its control and end rule), the
//!   resumable [`program::Run`] and yield-locus probing;
//! - [`measures`], [`lab`] (the single-contact laboratory), [`packing`] (generation, CSV);
//! - [`material`], [`math`]; [`simd`] holds every processor intrinsic behind a safe API.
#![warn(missing_docs)]
#![deny(unsafe_code)]

pub mod cell;
pub mod comm;
pub mod contact;
pub mod control;
pub mod dist;
pub mod domain;
pub mod lab;
pub mod law;
pub mod material;
pub mod math;
pub mod measures;
pub mod packing;
pub mod particles;
pub mod program;
pub mod ranks;
pub mod reduce;
pub mod simd;
pub mod state;
pub mod step;

pub use glam;

/// Fixed chunk length of the work split over processes: a rank owns whole chunks of particles,
/// and the servo stiffness is summed per chunk, then over chunks along a fixed tree ([`reduce`]).
pub const CHUNK: usize = 512;

/// Fixed leaf length of the parallel loops of every step (forces, integration): their sums are
/// taken per leaf of particles, then over leaves along the fixed tree of [`reduce`], which makes
/// them independent of the thread and process count. Eight leaves make a [`CHUNK`], so a rank's
/// chunks are whole subtrees; 64 particles keep a few hundred particles on every thread.
pub const LEAF: usize = 64;
