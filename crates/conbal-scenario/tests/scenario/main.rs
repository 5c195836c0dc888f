//! The integration tests of conbal-scenario, in one binary.

mod cyclic_measures;
mod fuzz;
