//! Checkpoints: the whole resumable run (world, stages, progress) with the scenario it came
//! from. Layout: the magic `CONBALCK`, the format (u32), the length of the contents (u64), their
//! CRC-32 (u32), then the contents (postcard). On load the length and the checksum are checked
//! before anything is decoded, and the decoded run is checked for structure
//! ([`Run::check`]): a damaged or inconsistent file is refused with a message, never run.

use super::write_atomic;
use anyhow::{bail, Context, Result};
use conbal_core::program::Run;
use conbal_scenario::OutputConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;

const MAGIC: &[u8; 8] = b"CONBALCK";
/// Checkpoint format; bumped whenever the serialized state changes. The benchmark's cached states
/// carry it in their file names, so a changed state is never decoded from a stale cache.
pub const FORMAT: u32 = 13;

/// Bytes before the contents: magic, format, length, checksum.
const HEADER: usize = 8 + 4 + 8 + 4;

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
    let body = postcard::to_stdvec(c).context("cannot encode checkpoint")?;
    let mut out = Vec::with_capacity(HEADER + body.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT.to_le_bytes());
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(&body).to_le_bytes());
    out.extend(body);
    Ok(out)
}

/// Reads a checkpoint file.
pub fn read_checkpoint(path: &Path) -> Result<Checkpoint> {
    let bytes = std::fs::read(path)
        .with_context(|| format!("cannot read checkpoint {}", path.display()))?;
    decode(&bytes).with_context(|| format!("{}: not a usable checkpoint", path.display()))
}

/// Decodes and checks the bytes of a checkpoint.
fn decode(bytes: &[u8]) -> Result<Checkpoint> {
    if bytes.len() < 12 || &bytes[..8] != MAGIC {
        bail!("not a conbal checkpoint (no CONBALCK header)");
    }
    let word = |a: usize, b: usize| -> u64 {
        let mut v = [0u8; 8];
        v[..b - a].copy_from_slice(&bytes[a..b]);
        u64::from_le_bytes(v)
    };
    let v = word(8, 12);
    if v != u64::from(FORMAT) {
        bail!("checkpoint format {v}; this conbal reads format {FORMAT}");
    }
    if bytes.len() < HEADER {
        bail!("truncated: {} bytes, shorter than the header", bytes.len());
    }
    let len = word(12, 20);
    let body = &bytes[HEADER..];
    if body.len() as u64 != len {
        bail!(
            "truncated or extended: the header announces {len} bytes of contents, the file holds {}",
            body.len()
        );
    }
    let (want, got) = (word(20, 24) as u32, crc32fast::hash(body));
    if want != got {
        bail!("damaged: checksum {got:08x} of the contents, {want:08x} recorded");
    }
    let c: Checkpoint =
        postcard::from_bytes(body).context("the contents do not decode (damaged or foreign)")?;
    c.run.check().context("the state is inconsistent")?;
    Ok(c)
}

/// Writes a checkpoint to `path` atomically.
pub fn write(path: &Path, c: &Checkpoint) -> Result<()> {
    write_atomic(path, &encode_checkpoint(c)?)
}
