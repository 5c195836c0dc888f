//! The integration tests of the `conbal` command and library, in one binary (one link instead
//! of one per file; `mpi` stays apart, built with the `mpi` feature and run under mpirun).

mod cli;
mod common;
mod fuzz_cli;
mod loci;
mod ranks;
mod sand;
#[cfg(unix)]
mod stops;
mod study;
