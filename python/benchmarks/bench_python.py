"""The cost of driving conbal from Python (issue targets in brackets):

1. the quick start stepped in chunks of 1000 steps from Python against `conbal run` [≤ 2 %];
2. the overhead of one `sim.step(1)` call over the engine's own time per step [≤ 5 µs];
3. the array getters on 10⁶ particles [milliseconds].

    python python/benchmarks/bench_python.py [--rounds 3] [--cli target/release/conbal]

Medians of paired, alternating rounds; run it on a quiet machine.
"""

import argparse
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import conbal

REPO = Path(__file__).resolve().parents[2]


def cli_run(cli: Path, threads: int) -> float:
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        subprocess.run(
            [str(cli), "run", "--quiet", "--threads", str(threads), "--out", f"{d}/q"],
            check=True,
            capture_output=True,
        )
        return time.perf_counter() - t0


def chunked(threads: int) -> float:
    t0 = time.perf_counter()
    sim = conbal.Simulation(conbal.Scenario.quickstart(), threads=threads)
    while not sim.finished:
        sim.step(1000)
    return time.perf_counter() - t0


def step_overhead(threads: int, n: int = 20000) -> float:
    """(n calls of step(1) − one call of step(n)) / n on 30 spheres, whose step takes a few µs:
    the cost of a call, not drowned in the noise of a larger step."""
    sc = conbal.Scenario.quickstart()
    sc.set("packing.count", 30)
    a, b = conbal.Simulation(sc, threads=threads), conbal.Simulation(sc, threads=threads)
    t0 = time.perf_counter()
    a.step(n)
    engine = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(n):
        b.step(1)
    ones = time.perf_counter() - t0
    assert (a.positions == b.positions).all()
    return (ones - engine) / n


def getters(count: int = 1_000_000) -> dict:
    sc = conbal.Scenario.quickstart()
    sc.set("packing.count", count)
    sim = conbal.Simulation(sc)
    out = {}
    for name in ["positions", "velocities", "spins", "radii", "labels"]:
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            getattr(sim, name)
            times.append(time.perf_counter() - t0)
        out[name] = statistics.median(times)
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--cli", type=Path, default=REPO / "target" / "release" / "conbal")
    ap.add_argument("--particles", type=int, default=1_000_000)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    ratios, c_times, p_times = [], [], []
    for _ in range(args.rounds):
        c = cli_run(args.cli, args.threads)
        p = chunked(args.threads)
        c_times.append(c)
        p_times.append(p)
        ratios.append(p / c)
    print(f"quick start, {args.threads} thread(s): conbal run {statistics.median(c_times):.2f} s, Python in chunks of 1000 "
          f"{statistics.median(p_times):.2f} s; median paired ratio {statistics.median(ratios):.4f} [≤ 1.02]")
    over = [step_overhead(args.threads) for _ in range(max(args.rounds, 5))]
    print(f"sim.step(1) overhead: {1e6 * statistics.median(over):.2f} µs per call [≤ 5 µs]")
    g = getters(args.particles)
    print(f"getters on {args.particles} particles: " + ", ".join(f"{k} {1e3 * v:.1f} ms" for k, v in g.items()))
