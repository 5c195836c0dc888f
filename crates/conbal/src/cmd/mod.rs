//! The subcommands of `conbal`, one module each.

pub mod bench;
pub mod calibrate;
pub mod contact;
pub mod picture;
pub mod plot;
pub mod report;
pub mod stats;
pub mod study;
pub mod vtk;
