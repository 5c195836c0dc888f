//! Checkpoints: the whole resumable run (world, stages, progress) with the scenario it came
//! from. Layout: the magic `CONBALCK`, the format (u32), the length of the contents (u64), their
//! CRC-32 (u32), then the contents (postcard). On load the length and the checksum are checked
//! before anything is decoded, and the decoded run is checked for structure
//! ([`Run::check`]): a damaged or inconsistent file is refused with a message, never run.

use super::write_atomic_with;
use anyhow::{bail, Context, Result};
use conbal_core::program::Run;
use conbal_scenario::OutputConfig;
use serde::{Deserialize, Serialize};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::Path;

const MAGIC: &[u8; 8] = b"CONBALCK";
/// Checkpoint format; bumped whenever the serialized state changes. The benchmark's cached states
/// carry it in their file names, so a changed state is never decoded from a stale cache.
pub const FORMAT: u32 = 18;

/// Bytes before the contents: magic, format, length, checksum.
const HEADER: usize = 8 + 4 + 8 + 4;

/// The header of contents of `len` bytes with CRC-32 `crc`: magic, format, length, checksum.
fn header(len: u64, crc: u32) -> Vec<u8> {
    let mut head = Vec::with_capacity(HEADER);
    head.extend_from_slice(MAGIC);
    head.extend_from_slice(&FORMAT.to_le_bytes());
    head.extend_from_slice(&len.to_le_bytes());
    head.extend_from_slice(&crc.to_le_bytes());
    head
}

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

/// A checkpoint to write, borrowing the run: it serializes exactly as [`Checkpoint`], without a
/// copy of the state.
#[derive(Serialize)]
pub struct CheckpointRef<'a> {
    /// Scenario name.
    pub name: &'a str,
    /// Output settings of the run.
    pub output: &'a OutputConfig,
    /// The scenario text the run came from.
    pub scenario: &'a str,
    /// The run.
    pub run: &'a Run,
}

/// A writer that counts and checksums what passes through it.
struct Summing<W> {
    inner: W,
    len: u64,
    crc: crc32fast::Hasher,
}

impl<W: Write> Write for Summing<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.len += n as u64;
        self.crc.update(&buf[..n]);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// Size of the buffers checkpoints are written and read through (bytes).
const BUFFER: usize = 1 << 20;

/// Longest string a checkpoint can hold (bytes): the scenario text is the longest.
const SCRATCH: usize = 256 << 20;

/// Writes a checkpoint to `path` atomically (a temporary file, fsync, rename), streaming the
/// contents: memory beyond the state is one buffer, whatever the size of the run.
pub fn write_ref(path: &Path, c: &CheckpointRef) -> Result<()> {
    write_atomic_with(path, |f| {
        f.write_all(&[0u8; HEADER])?;
        let (len, crc) = {
            let mut out = Summing {
                inner: std::io::BufWriter::with_capacity(BUFFER, &mut *f),
                len: 0,
                crc: crc32fast::Hasher::new(),
            };
            postcard::to_io(c, &mut out).context("cannot encode checkpoint")?;
            out.flush()?;
            (out.len, out.crc.clone().finalize())
        };
        f.seek(SeekFrom::Start(0))?;
        f.write_all(&header(len, crc))?;
        Ok(())
    })
}

/// Writes a checkpoint of `c.run` to `path` (atomically; on every rank of a run spread over
/// several, rank 0 writing, `root` on it): [`write_ref`] for a whole world, [`write_part`]
/// for a part. Collective.
pub fn write(path: &Path, c: &CheckpointRef, root: bool) -> Result<()> {
    if c.run.world.ranks.part().is_some() {
        write_part(path, c, root)
    } else {
        write_ref(path, c)
    }
}

/// Writes a checkpoint of `c.run`, whose world is a part of one spread over ranks, to `path`:
/// every rank streams its share through rank 0 ([`conbal_core::dist::stream`]), which writes
/// the file atomically (`root`: this is rank 0); the bytes are those of one process's
/// checkpoint. Rank 0 takes every piece even when it cannot write (then it returns the error),
/// so that no rank waits for it. Collective.
pub fn write_part(path: &Path, c: &CheckpointRef, root: bool) -> Result<()> {
    let world = &c.run.world;
    if !root {
        conbal_core::dist::stream::encode_world(world, None::<&mut std::fs::File>)?;
        return Ok(());
    }
    let tmp = path.with_extension("ckpt.tmp");
    let mut file = match std::fs::File::create(&tmp) {
        Ok(f) => f,
        Err(e) => {
            conbal_core::dist::stream::encode_world(world, None::<&mut std::fs::File>)?;
            return Err(e).with_context(|| format!("cannot write {}", tmp.display()));
        }
    };
    let done = (|| -> Result<()> {
        file.write_all(&[0u8; HEADER])?;
        let (len, crc) = {
            let mut out = Summing {
                inner: std::io::BufWriter::with_capacity(BUFFER, &mut file),
                len: 0,
                crc: crc32fast::Hasher::new(),
            };
            let head = (c.name, c.output, c.scenario);
            let written = postcard::to_io(&head, &mut out)
                .map(|_| ())
                .map_err(anyhow::Error::from);
            // The world's pieces are taken whatever happened above.
            let world_done = conbal_core::dist::stream::encode_world(world, Some(&mut out));
            written.context("cannot encode checkpoint")?;
            world_done?;
            postcard::to_io(&(&c.run.stages, &c.run.progress), &mut out)
                .context("cannot encode checkpoint")?;
            out.flush()?;
            (out.len, out.crc.clone().finalize())
        };
        file.seek(SeekFrom::Start(0))?;
        file.write_all(&header(len, crc))?;
        file.sync_all()?;
        Ok(())
    })();
    if let Err(e) = done {
        std::fs::remove_file(&tmp).ok();
        return Err(e).with_context(|| format!("cannot write {}", tmp.display()));
    }
    std::fs::rename(&tmp, path)
        .with_context(|| format!("cannot rename {} to {}", tmp.display(), path.display()))
}

/// Checks a checkpoint's header and the checksum of its contents without decoding them.
pub fn verify(path: &Path) -> Result<()> {
    let open = || {
        std::fs::File::open(path)
            .with_context(|| format!("cannot read checkpoint {}", path.display()))
    };
    check_sum(open()?).with_context(|| format!("{}: not a usable checkpoint", path.display()))
}

/// The checkpoint `path` read on the ranks of `comm`, each rank its part of the world
/// ([`conbal_core::dist::load`]; the header and checksum checked by [`verify`] first). The
/// run's structure is checked on every rank. Collective.
pub fn read_part(
    path: &Path,
    comm: std::sync::Arc<dyn conbal_core::comm::Comm>,
) -> Result<Checkpoint> {
    use conbal_core::dist::load::Stream;
    let at_world = || -> std::io::Result<(std::io::BufReader<std::fs::File>, Meta)> {
        let mut f = std::fs::File::open(path)?;
        f.seek(SeekFrom::Start(HEADER as u64))?;
        let mut s = Stream::with_scratch(std::io::BufReader::with_capacity(BUFFER, f), SCRATCH);
        let name: String = s.value("the name")?;
        let output: OutputConfig = s.value("the output settings")?;
        let scenario: String = s.value("the scenario")?;
        Ok((s.into_inner(), (name, output, scenario)))
    };
    let read = || -> std::io::Result<Checkpoint> {
        let (_, (name, output, scenario)) = at_world()?;
        let (world, mut rest) =
            conbal_core::dist::load::read_part(|| at_world().map(|(r, _)| r), comm.clone())?;
        let stages = rest.value("the stages")?;
        let progress = rest.value("the progress")?;
        Ok(Checkpoint {
            name,
            output,
            scenario,
            run: Run {
                world,
                stages,
                progress,
            },
        })
    };
    let c = read().with_context(|| format!("{}: not a usable checkpoint", path.display()))?;
    c.run
        .check()
        .context("the state is inconsistent")
        .with_context(|| format!("{}: not a usable checkpoint", path.display()))?;
    Ok(c)
}

/// The name, output settings and scenario at the head of a checkpoint's contents.
type Meta = (String, OutputConfig, String);

/// Reads a checkpoint file: the header, then the checksum of the contents in one pass, then the
/// contents decoded in a second, both streamed (memory beyond the state is one buffer).
pub fn read_checkpoint(path: &Path) -> Result<Checkpoint> {
    let open = || {
        std::fs::File::open(path)
            .with_context(|| format!("cannot read checkpoint {}", path.display()))
    };
    decode(open()?, open).with_context(|| format!("{}: not a usable checkpoint", path.display()))
}

/// Checks the header and checksum of the checkpoint read by `first`, then decodes the one
/// `again` opens at its start.
fn decode(first: std::fs::File, again: impl Fn() -> Result<std::fs::File>) -> Result<Checkpoint> {
    check_sum(first)?;
    let mut f = again()?;
    f.seek(SeekFrom::Start(HEADER as u64))?;
    // Room for the longest string the state holds (the scenario text): zeroed pages the system
    // maps only when they are written, so only what a string uses is ever resident.
    let mut scratch = vec![0u8; SCRATCH];
    let (c, _): (Checkpoint, _) =
        postcard::from_io((std::io::BufReader::with_capacity(BUFFER, f), &mut scratch))
            .context("the contents do not decode (damaged or foreign)")?;
    c.run.check().context("the state is inconsistent")?;
    Ok(c)
}

/// Checks the header of the checkpoint `first` reads and the checksum of its contents.
fn check_sum(mut first: std::fs::File) -> Result<()> {
    let size = first.metadata()?.len();
    let mut head = [0u8; HEADER];
    let got = read_up_to(&mut first, &mut head)?;
    let bytes = &head[..got];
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
        bail!("truncated: {size} bytes, shorter than the header");
    }
    let len = word(12, 20);
    let body = size - HEADER as u64;
    if body != len {
        bail!(
            "truncated or extended: the header announces {len} bytes of contents, the file holds {body}"
        );
    }
    let mut crc = crc32fast::Hasher::new();
    let mut buf = vec![0u8; BUFFER];
    loop {
        let n = first.read(&mut buf)?;
        if n == 0 {
            break;
        }
        crc.update(&buf[..n]);
    }
    let (want, got) = (word(20, 24) as u32, crc.finalize());
    if want != got {
        bail!("damaged: checksum {got:08x} of the contents, {want:08x} recorded");
    }
    Ok(())
}

/// Reads into `buf` until it is full or the file ends; the bytes read.
fn read_up_to(f: &mut std::fs::File, buf: &mut [u8]) -> Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        let n = f.read(&mut buf[got..])?;
        if n == 0 {
            break;
        }
        got += n;
    }
    Ok(got)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A checkpoint written and read back through the buffers is the same run, whatever the size
    /// of its scenario text (here 3 MB, longer than any buffer), and a damaged byte is refused.
    #[test]
    fn round_trip_through_the_buffers() {
        let text = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/tiny.toml"),
        )
        .unwrap();
        let sc = conbal_scenario::parse(&text, "tiny.toml", Path::new(".")).unwrap();
        let run = sc.build().unwrap();
        let long = format!("{text}\n# {}\n", "x".repeat(3 << 20));
        let c = CheckpointRef {
            name: "tiny",
            output: &sc.output,
            scenario: &long,
            run: &run,
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.ckpt");
        write_ref(&path, &c).unwrap();
        let back = read_checkpoint(&path).unwrap();
        assert_eq!(back.scenario, long);
        assert_eq!(
            postcard::to_stdvec(&back.run).unwrap(),
            postcard::to_stdvec(&run).unwrap()
        );
        let mut bytes = std::fs::read(&path).unwrap();
        let k = bytes.len() / 2;
        bytes[k] ^= 1;
        std::fs::write(&path, &bytes).unwrap();
        let err = format!("{:#}", read_checkpoint(&path).err().unwrap());
        assert!(err.contains("damaged: checksum"), "{err}");
    }
}
