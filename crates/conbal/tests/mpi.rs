//! The MPI build under `mpirun` (`cargo test --release --features mpi --test mpi`; needs Open
//! MPI or MPICH): `conbal run` on 1, 2 and 4 ranks writes the `history.csv` and checkpoint of one
//! process byte for byte (3D `hertz-mindlin`, 2D `mindlin-deresiewicz`), a 4-rank checkpoint
//! resumes on 1 and on 2 ranks to the bytes of the run that never stopped, `bench` runs on 2
//! ranks, and the subcommands that do not run the engine refuse to run on several ranks. Every
//! message under mpirun goes in pieces of 997 bytes, as transfers past 2 GiB go in 64 MiB ones.
#![cfg(feature = "mpi")]

use std::path::{Path, PathBuf};
use std::process::Command;

fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_conbal")
}

/// `conbal ARGS` in one process (no mpirun) or on `np` ranks under mpirun.
fn conbal(np: Option<usize>, args: &[&str]) -> std::process::Output {
    let mut c = match np {
        None => Command::new(exe()),
        Some(n) => {
            // Every message in pieces of 997 bytes: the path that carries transfers past
            // MPI's 32-bit counts (pieces of 64 MiB by default) is the one every run takes.
            let mut c = Command::new("mpirun");
            c.env("CONBAL_MPI_PIECE", "997").args([
                "--allow-run-as-root",
                "--oversubscribe",
                "-x",
                "CONBAL_MPI_PIECE",
                "-np",
                &n.to_string(),
                exe(),
            ]);
            c
        }
    };
    c.args(args).env("CONBAL_QUIET", "1");
    c.output().expect("mpirun and the conbal binary start")
}

fn ok(out: std::process::Output, what: &str) {
    assert!(
        out.status.success(),
        "{what}: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn bytes(p: PathBuf) -> Vec<u8> {
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// A scenario of this test folder, `law` and `dimension` replaced.
fn scenario(dir: &Path, dim: u32, law: &str) -> PathBuf {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ranks-3d.toml");
    let text = std::fs::read_to_string(file)
        .unwrap()
        .replace("dimension = 3", &format!("dimension = {dim}"))
        .replace("law = \"hertz-mindlin\"", &format!("law = \"{law}\""));
    let p = dir.join(format!("s{dim}-{law}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn mpirun_gives_the_bytes_of_one_process_and_resumes_on_any_rank_count() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    for (dim, law) in [(3, "hertz-mindlin"), (2, "mindlin-deresiewicz")] {
        let sc = scenario(t, dim, law);
        let sc = sc.to_str().unwrap();
        let tag = format!("{dim}d-{law}");
        let dir = |name: &str| t.join(format!("{tag}-{name}"));
        let run = |np, name: &str, stop: &str| {
            let d = dir(name);
            let out = conbal(
                np,
                &[
                    "run",
                    sc,
                    "--out",
                    d.to_str().unwrap(),
                    "--stop-at",
                    stop,
                    "--threads",
                    "1",
                ],
            );
            ok(out, &format!("{tag} {name}"));
        };
        run(None, "one", "2000");
        run(None, "straight", "4000");
        let history = bytes(dir("one").join("history.csv"));
        let ckpt = bytes(dir("one").join("step-2000.ckpt"));
        for np in [1, 2, 4] {
            let name = format!("np{np}");
            run(Some(np), &name, "2000");
            let d = dir(&name);
            assert!(
                bytes(d.join("history.csv")) == history,
                "{tag}, {np} ranks: history.csv"
            );
            assert!(
                bytes(d.join("step-2000.ckpt")) == ckpt,
                "{tag}, {np} ranks: checkpoint"
            );
        }
        let straight = bytes(dir("straight").join("history.csv"));
        let end = bytes(dir("straight").join("step-4000.ckpt"));
        for np in [1, 2] {
            let d = dir(&format!("resumed{np}"));
            std::fs::create_dir_all(&d).unwrap();
            for f in ["step-2000.ckpt", "history.csv", "scenario.toml"] {
                std::fs::copy(dir("np4").join(f), d.join(f)).unwrap();
            }
            let ck = d.join("step-2000.ckpt");
            let args = [
                "resume",
                ck.to_str().unwrap(),
                "--stop-at",
                "4000",
                "--threads",
                "1",
            ];
            ok(conbal(Some(np), &args), &format!("{tag}: resume on {np}"));
            assert!(
                bytes(d.join("history.csv")) == straight,
                "{tag}: resumed on {np}: history"
            );
            assert!(
                bytes(d.join("step-4000.ckpt")) == end,
                "{tag}: resumed on {np}: checkpoint"
            );
        }
    }
    // The benchmark on 2 ranks: rank 0 compacts (or reads the cache), both time, rank 0 reports.
    let out = conbal(
        Some(2),
        &[
            "bench",
            "--particles",
            "600",
            "--steps",
            "50",
            "--repeat",
            "1",
            "--threads",
            "1",
            "--no-2d",
        ],
    );
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    ok(out, "bench on 2 ranks");
    assert_eq!(text.matches("µs/contact-step").count(), 1, "{text}");
    // Subcommands that do not run the engine refuse several ranks, naming what does.
    let ck = t.join("3d-hertz-mindlin-one/step-2000.ckpt");
    let out = conbal(Some(2), &["stats", ck.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("under mpirun (2 ranks)") && err.contains("`run`, `resume` and `bench`"),
        "{err}"
    );
}

/// A failure on one rank alone (a panic after step 100 on rank 1, `CONBAL_TEST_FAIL_RANK`) ends
/// every rank promptly with a non-zero exit and the failed rank's message, where the others would
/// otherwise wait for it in their next exchange.
#[test]
fn a_failure_on_one_rank_ends_every_rank() {
    let t = tempfile::tempdir().unwrap();
    let sc = scenario(t.path(), 3, "hertz-mindlin");
    let mut child = Command::new("mpirun")
        .args([
            "--allow-run-as-root",
            "--oversubscribe",
            "-x",
            "CONBAL_TEST_FAIL_RANK",
            "-np",
            "2",
            exe(),
            "run",
            "--quiet",
            "--threads",
            "1",
            "--out",
        ])
        .arg(t.path().join("failed"))
        .arg(&sc)
        .env("CONBAL_TEST_FAIL_RANK", "1")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("mpirun starts");
    let t0 = std::time::Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed().as_secs() > 120 {
            child.kill().ok();
            panic!("the other rank still waits 120 s after rank 1 failed");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(
        !status.success(),
        "mpirun exited 0 after a rank failed\n{err}"
    );
    assert!(
        err.contains("a failure on rank 1 alone") && err.contains("rank 1 failed"),
        "{err}"
    );
}
