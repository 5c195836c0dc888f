"""A loading programme decided from the response: shear in compression at constant p until the
stress ratio τ/p reaches a value, then reverse (extension) until it reaches minus that value.

    python examples/python/reversal.py            # writes reversal.csv and reversal.png here

The scenario's shear stages only give directions and generous strain limits; the script ends
each one (Simulation.end_stage) when the ratio is reached. CONBAL_EXAMPLE_SMALL=1: 120 spheres.
"""

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import conbal

SMALL = os.environ.get("CONBAL_EXAMPLE_SMALL") == "1"
RATIO = 0.15 if SMALL else 0.25

SCENARIO = f"""
version = 1
name = "reversal"
dimension = 2
seed = 4
[material]
preset = "glass-beads"
[contact]
law = "hertz-mindlin"
[packing]
count = {120 if SMALL else 500}
radii = ["0.5 mm", "0.75 mm"]
fractions = [0.5, 0.5]
compaction_friction = 0.1
[[stage]]
name = "isotropic"
type = "isotropic"
stress = "132 kPa"
[[stage]]
name = "loading"
type = "shear"
direction = "compression"
strain = "5 %"
[[stage]]
name = "reversal"
type = "shear"
direction = "extension"
strain = "10 %"
"""


def ratio(sim: conbal.Simulation) -> float:
    """Signed (σ11 − σ22) / (σ11 + σ22): positive in compression along x1."""
    s = sim.stress
    return (s[0, 0] - s[1, 1]) / (s[0, 0] + s[1, 1])


if __name__ == "__main__":
    sim = conbal.Simulation(conbal.Scenario.from_toml(SCENARIO))
    while sim.stage_name != "loading":
        sim.run_stage()
    e0 = sim.strain
    rows = []

    def record():
        e = sim.strain - e0
        rows.append({"stage": sim.stage_name, "step": sim.steps, "gamma": e[0, 0] - e[1, 1], "ratio": ratio(sim)})

    record()
    for target, sign in [(RATIO, 1.0), (-RATIO, -1.0)]:
        name = sim.stage_name
        while sim.stage_name == name and sign * (ratio(sim) - target) < 0:
            sim.step(100)
            record()
        if sim.stage_name == name:
            sim.end_stage()
            record()  # the reversal point starts the next stage's curve
    table = pd.DataFrame(rows)
    table.to_csv("reversal.csv", index=False)
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, g in table.groupby("stage", sort=False):
        ax.plot(100 * g["gamma"], g["ratio"], label=name)
    for r in (RATIO, -RATIO):
        ax.axhline(r, color="grey", lw=0.5)
    ax.set_xlabel("γ = ε11 − ε22 (%)")
    ax.set_ylabel("(σ11 − σ22) / (σ11 + σ22)")
    ax.set_title(f"Reversal at a stress ratio of ±{RATIO}")
    ax.legend()
    fig.tight_layout()
    fig.savefig("reversal.png", dpi=120)
    print(f"reversed at γ = {100 * table[table.stage == 'loading'].gamma.iloc[-1]:.3f} %, "
          f"ended at ratio {table.ratio.iloc[-1]:.3f} after {sim.steps} steps")
    assert abs(table.ratio.iloc[-1]) >= RATIO * 0.99 or sim.finished
