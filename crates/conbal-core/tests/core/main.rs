//! The integration tests of conbal-core, in one binary (one link of the engine instead of one
//! per file; `no_alloc` stays apart, as it installs its own allocator).

mod common;
mod contact_lab;
mod engine;
mod grading;
mod lattices;
mod ranks;
mod threads;
