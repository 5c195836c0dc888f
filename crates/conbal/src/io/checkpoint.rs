//! Checkpoints: the whole resumable run (world, stages, progress) with the scenario it came
//! from, serialized with postcard behind a magic number and a format version.

use super::write_atomic;
use anyhow::{bail, Context, Result};
use conbal_core::program::Run;
use conbal_scenario::OutputConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;

const MAGIC: &[u8; 8] = b"CONBALCK";
/// Checkpoint format; bumped whenever the serialized state changes. The benchmark's cached states
/// carry it in their file names, so a changed state is never decoded from a stale cache.
pub const FORMAT: u32 = 7;

/// What a checkpoint file holds.
#[derive(Serialize, Deserialize)]
pub struct Checkpoint {
    /// Scenario name.
    pub name: String,
    /// Output settings of the run.
    pub output: OutputConfig,
    /// The scenario text the run came from.
    pub scenario: String,
    /// The run.
    pub run: Run,
}

/// Serializes a checkpoint.
pub fn encode_checkpoint(c: &Checkpoint) -> Result<Vec<u8>> {
    let mut out = MAGIC.to_vec();
    out.extend_from_slice(&FORMAT.to_le_bytes());
    out.extend(postcard::to_stdvec(c).context("cannot encode checkpoint")?);
    Ok(out)
}

/// Reads a checkpoint file.
pub fn read_checkpoint(path: &Path) -> Result<Checkpoint> {
    let bytes = std::fs::read(path)
        .with_context(|| format!("cannot read checkpoint {}", path.display()))?;
    if bytes.len() < 12 || &bytes[..8] != MAGIC {
        bail!("{} is not a conbal checkpoint", path.display());
    }
    let v = u32::from_le_bytes(bytes[8..12].try_into().unwrap_or([0; 4]));
    if v != FORMAT {
        bail!(
            "{}: checkpoint format {v}, this conbal reads format {FORMAT}",
            path.display()
        );
    }
    postcard::from_bytes(&bytes[12..])
        .with_context(|| format!("{}: corrupt checkpoint", path.display()))
}

/// Writes a checkpoint to `path` atomically.
pub fn write(path: &Path, c: &Checkpoint) -> Result<()> {
    write_atomic(path, &encode_checkpoint(c)?)
}
