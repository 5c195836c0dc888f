"""Reading a run folder into pandas: the history, the summary, the final state's contacts.

    python examples/python/read_run.py [RUN_FOLDER]   # default: runs the quick start first

CONBAL_EXAMPLE_SMALL=1 runs a reduced quick start (120 spheres) when no folder is given.
"""

import os
import sys

import numpy as np
import pandas as pd

import conbal

SMALL = os.environ.get("CONBAL_EXAMPLE_SMALL") == "1"

if __name__ == "__main__":
    if len(sys.argv) > 1:
        run = conbal.read_run(sys.argv[1])
    else:
        sc = conbal.Scenario.quickstart()
        if SMALL:
            sc.set("packing.count", 120)
            sc.set("stage.2.strain", "0.3 %")
        run = conbal.run(sc, out="quickstart-py", force=True)
    h = run.history
    print(f"{run.out}: {len(h)} rows, stages {sorted(h['stage'].unique())}, finished: {run.summary['finished']}")
    per_stage = h.groupby("stage").agg(steps=("step", "max"), p=("p", "last"), tau=("tau_oct", "last"), cn=("cn", "last"))
    print(per_stage.to_string())
    sim = run.simulation()  # the last stage's checkpoint
    c = sim.contacts()
    fn = pd.Series(c["fn"])
    print(f"final state: {len(fn)} contacts, mean normal force {fn.mean():.4g} N, "
          f"{100 * np.mean(c['sliding']):.1f} % sliding, largest/mean {fn.max() / fn.mean():.2f}")
    st = sim.stats()
    print(f"coordination {st['cn']:.3f}, rattlers {st['rattlers']}")
