//! The library behind the `conbal` command and the Python module: one module per subcommand in
//! [`cmd`]; everything written or read back in [`io`] (run folders, checkpoints, statistics).

pub mod calibrate;
pub mod cmd;
pub mod control;
pub mod interrupt;
pub mod io;
#[cfg(feature = "mpi")]
pub mod mpi_comm;
pub mod progress;
pub mod ranks;
pub mod run;
pub mod study;

/// Bad user input: exit code 2 on the command line, `ScenarioError` / `ValueError` in Python.
#[derive(Debug)]
pub struct InputError(pub String);
impl std::fmt::Display for InputError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for InputError {}
