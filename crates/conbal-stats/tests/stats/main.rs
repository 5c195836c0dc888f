//! The integration tests of conbal-stats, in one binary.

mod common;
mod picture;
mod plot;
mod states;
mod vtk;
