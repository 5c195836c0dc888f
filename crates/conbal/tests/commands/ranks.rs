//! `conbal run` and `conbal resume` spread over ranks (threads of this process standing in for
//! MPI processes) write the run folder a single process writes: `history.csv` and the
//! checkpoints byte for byte, for 1, 2 and 3 ranks, and a checkpoint written on 3 ranks resumes
//! on 1 and on 2 to the same bytes as the run never stopped.

use conbal::run::{parse_scenario, resume, run_scenario};
use conbal_core::comm::Threads;
use std::path::{Path, PathBuf};

fn scenario() -> (conbal_scenario::Scenario, String) {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ranks-3d.toml");
    let text = std::fs::read_to_string(&file).unwrap();
    let sc = parse_scenario(&text, "ranks-3d.toml", file.parent().unwrap()).unwrap();
    (sc, text)
}

/// Runs `f` on `ranks` ranks (threads), each with its communicator set as the process's.
fn on_ranks(ranks: usize, f: impl Fn() -> anyhow::Result<()> + Sync) {
    if ranks == 1 {
        f().unwrap();
        return;
    }
    let out = Threads::run(ranks, |c| {
        conbal::ranks::set_comm(Some(c));
        let r = f().map_err(|e| format!("{e:#}"));
        conbal::ranks::set_comm(None);
        r
    });
    for r in out {
        r.unwrap();
    }
}

fn run_to(ranks: usize, dir: &Path, stop_at: u64) {
    let (sc, text) = scenario();
    on_ranks(ranks, || {
        run_scenario(
            &sc,
            &text,
            Some(dir.to_path_buf()),
            1,
            true,
            true,
            Some(stop_at),
            false,
        )
        .map(|_| ())
    });
}

fn bytes(p: PathBuf) -> Vec<u8> {
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn spread_runs_write_the_files_of_one_process_and_resume_on_any_rank_count() {
    let tmp = tempfile::tempdir().unwrap();
    let one = tmp.path().join("one");
    run_to(1, &one, 3000);
    let history = bytes(one.join("history.csv"));
    let ckpt = bytes(one.join("step-3000.ckpt"));
    assert!(String::from_utf8_lossy(&history).lines().count() > 20);
    for ranks in [2, 3] {
        let d = tmp.path().join(format!("r{ranks}"));
        run_to(ranks, &d, 3000);
        assert!(
            bytes(d.join("history.csv")) == history,
            "{ranks} ranks: history.csv"
        );
        assert!(
            bytes(d.join("step-3000.ckpt")) == ckpt,
            "{ranks} ranks: checkpoint"
        );
        assert!(bytes(d.join("packing-initial.csv")) == bytes(one.join("packing-initial.csv")));
        let summary = String::from_utf8(bytes(d.join("summary.json"))).unwrap();
        assert!(
            summary.contains(&format!("\"ranks\": {ranks}")),
            "{summary}"
        );
    }
    // Straight to 6000 in one process, and from the 3-rank checkpoint at 3000 on 1 and 2 ranks.
    let straight = tmp.path().join("straight");
    run_to(1, &straight, 6000);
    for ranks in [1, 2] {
        let d = tmp.path().join(format!("resumed{ranks}"));
        std::fs::create_dir_all(&d).unwrap();
        let ck = d.join("step-3000.ckpt");
        std::fs::copy(tmp.path().join("r3/step-3000.ckpt"), &ck).unwrap();
        std::fs::copy(tmp.path().join("r3/history.csv"), d.join("history.csv")).unwrap();
        std::fs::copy(tmp.path().join("r3/scenario.toml"), d.join("scenario.toml")).unwrap();
        on_ranks(ranks, || resume(&ck, None, Some(1), true, Some(6000)));
        let a = bytes(straight.join("history.csv"));
        assert!(String::from_utf8_lossy(&a).lines().count() > 40);
        assert!(
            bytes(d.join("history.csv")) == a,
            "resumed on {ranks} ranks: history.csv"
        );
        let c = bytes(straight.join("step-6000.ckpt"));
        assert!(
            bytes(d.join("step-6000.ckpt")) == c,
            "resumed on {ranks} ranks: checkpoint"
        );
    }
}

/// Every file under `dir` (relative paths, sorted), but `summary.json` (wall time, threads,
/// ranks).
fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                todo.push(p);
            } else if p.file_name().unwrap() != "summary.json" {
                out.push(p.strip_prefix(dir).unwrap().to_path_buf());
            }
        }
    }
    out.sort();
    out
}

/// Experiment stages (yield loci with their probes and branch files, stiffness probes, modulus
/// reduction and damping) on 2 and 3 ranks: the whole state is gathered on every rank, the probes
/// of the yield loci are spread over the ranks (each writes the branches of its own), the rest
/// runs alike on every rank, and the folder holds every file one process writes, byte for byte.
#[test]
fn experiment_stages_on_ranks_write_the_files_of_one_process() {
    let tmp = tempfile::tempdir().unwrap();
    for name in ["loci-small", "dynamic-small"] {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("tests/{name}.toml"));
        let text = std::fs::read_to_string(&file).unwrap();
        let sc = parse_scenario(&text, name, file.parent().unwrap()).unwrap();
        let dir = |r: usize| tmp.path().join(format!("{name}-{r}"));
        for ranks in [1, 2, 3] {
            on_ranks(ranks, || {
                run_scenario(&sc, &text, Some(dir(ranks)), 1, true, true, None, false).map(|_| ())
            });
        }
        let a = files(&dir(1));
        assert!(a.len() > 5, "{name}: {a:?}");
        for ranks in [2, 3] {
            assert_eq!(
                a,
                files(&dir(ranks)),
                "{name}, {ranks} ranks: the same files"
            );
            for f in &a {
                assert!(
                    bytes(dir(1).join(f)) == bytes(dir(ranks).join(f)),
                    "{name}, {ranks} ranks: {} differs",
                    f.display()
                );
            }
        }
    }
}
