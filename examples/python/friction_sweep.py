"""A friction sweep of the quick start, one run per process, collected into one DataFrame and
plotted: the mobilized stress ratio τ/p against γ for each interparticle friction μ.

    python examples/python/friction_sweep.py      # writes friction_sweep.csv and .png here

CONBAL_EXAMPLE_SMALL=1 runs a reduced version (120 spheres, two values of μ) for the tests.
"""

import os
from concurrent.futures import ProcessPoolExecutor

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd

import conbal

SMALL = os.environ.get("CONBAL_EXAMPLE_SMALL") == "1"
FRICTIONS = [0.1, 0.32] if SMALL else [0.1, 0.2, 0.32, 0.5]


def one(mu: float) -> pd.DataFrame:
    sc = conbal.Scenario.quickstart()
    sc.set("material.friction", mu)
    if SMALL:
        sc.set("packing.count", 120)
        sc.set("stage.2.strain", "0.3 %")
    run = conbal.run(sc, out=f"sweep-mu-{mu}", threads=1, force=True)
    h = run.history
    shear = h[h["stage"] == h["stage"].max()].copy()
    start = h[h["stage"] == h["stage"].max() - 1].iloc[-1]
    shear["gamma"] = (shear["e11"] - shear["e22"]) - (start["e11"] - start["e22"])
    shear["ratio"] = shear["tau_oct"] / shear["p"]
    shear["mu"] = mu
    return shear


if __name__ == "__main__":
    with ProcessPoolExecutor(max_workers=min(len(FRICTIONS), os.cpu_count() or 1)) as pool:
        table = pd.concat(pool.map(one, FRICTIONS), ignore_index=True)
    table.to_csv("friction_sweep.csv", index=False)
    fig, ax = plt.subplots(figsize=(6, 4))
    for mu, g in table.groupby("mu"):
        ax.plot(100 * g["gamma"], g["ratio"], label=f"μ = {mu}")
    ax.set_xlabel("γ (%)")
    ax.set_ylabel("τ / p")
    ax.set_title("Quick start: shear at constant p, by interparticle friction")
    ax.legend()
    fig.tight_layout()
    fig.savefig("friction_sweep.png", dpi=120)
    peak = table.groupby("mu")["ratio"].max()
    print(peak.to_string())
