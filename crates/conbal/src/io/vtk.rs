//! The VTK files of a run: a particles–contacts pair per checkpoint in `vtk/`, and `vtk/run.pvd`
//! listing every pair so far with its time, for ParaView.

use super::write_atomic;
use anyhow::{Context, Result};
use conbal_core::program::Run;
use std::path::Path;

/// The pairs written so far: (time in s, particles file, contacts file), in order.
#[derive(Debug, Default)]
pub struct VtkSeries {
    entries: Vec<(f64, String, String)>,
}

impl VtkSeries {
    /// The series of the folder `dir`: the pairs an earlier run listed in its `vtk/run.pvd`
    /// (a resumed run goes on with them), none for a new folder.
    pub fn of(dir: &Path) -> VtkSeries {
        let text = std::fs::read_to_string(dir.join("vtk").join("run.pvd")).unwrap_or_default();
        VtkSeries {
            entries: conbal_stats::vtk::read_pvd(&text),
        }
    }

    /// Writes the pair of the current state as `vtk/STEM-*.vtp` and lists it in `vtk/run.pvd`;
    /// the pairs of later times (of a run resumed from an earlier state) and an earlier pair of
    /// the same name are dropped. For a part, collective: `root` writes.
    pub fn write(&mut self, dir: &Path, run: &Run, stem: &str, root: bool) -> Result<()> {
        let dir = dir.join("vtk");
        if root {
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let [pp, pc] = conbal_stats::vtk::write_state(&run.world, &dir, stem, root)?;
        if !root {
            return Ok(());
        }
        let t = run.world.time;
        let name = |p: &Path| {
            p.file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned()
        };
        let (particles, contacts) = (name(&pp), name(&pc));
        self.entries
            .retain(|(time, p, _)| *time <= t && *p != particles);
        self.entries.push((t, particles, contacts));
        write_atomic(
            &dir.join("run.pvd"),
            conbal_stats::vtk::pvd(&self.entries).as_bytes(),
        )
    }
}
