"""conbal from Python: scenarios, runs, simulations stepped from scripts, the contact laboratory.

Everything is done by the conbal library itself (the same parser, writer and engine as the
command line); this package adds the pandas and numpy views. See docs/python.md.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path
from typing import Any, Dict, Optional, Union

import pandas as pd

from ._conbal import RunError, Scenario, ScenarioError, Simulation
from ._conbal import contact_lab_csv as _contact_lab_csv
from ._conbal import run_folder as _run_folder

__all__ = [
    "Run",
    "RunError",
    "Scenario",
    "ScenarioError",
    "Simulation",
    "contact_lab",
    "read_run",
    "run",
]

PathLike = Union[str, "os.PathLike[str]"]


class Run:
    """A run folder: its history (a DataFrame with exactly history.csv's columns), its summary
    (the dict of summary.json) and the folder itself."""

    def __init__(self, out: PathLike):
        self.out = Path(out)
        if not (self.out / "history.csv").exists():
            raise FileNotFoundError(f"{self.out}: not a run folder (no history.csv)")
        self._history: Optional[pd.DataFrame] = None
        self._summary: Optional[Dict[str, Any]] = None

    @property
    def history(self) -> pd.DataFrame:
        """history.csv as a DataFrame (read once)."""
        if self._history is None:
            self._history = pd.read_csv(self.out / "history.csv")
        return self._history

    @property
    def summary(self) -> Dict[str, Any]:
        """summary.json as a dict (read once; empty when the run has none)."""
        if self._summary is None:
            p = self.out / "summary.json"
            self._summary = json.loads(p.read_text()) if p.exists() else {}
        return self._summary

    @property
    def checkpoints(self) -> list:
        """The run's checkpoint files, sorted by name."""
        return sorted(self.out.glob("*.ckpt"))

    def simulation(self, checkpoint: Optional[PathLike] = None) -> Simulation:
        """A Simulation from one of the run's checkpoints (default: the last stage's)."""
        if checkpoint is None:
            stages = sorted(self.out.glob("stage-*.ckpt"), key=lambda p: int(p.name.split("-")[1]))
            if not stages:
                raise FileNotFoundError(f"{self.out}: no stage checkpoint")
            checkpoint = stages[-1]
        return Simulation.from_checkpoint(str(checkpoint))

    def __repr__(self) -> str:
        return f"Run({str(self.out)!r})"


def _scenario(scenario_or_path: Union[Scenario, PathLike]) -> Scenario:
    if isinstance(scenario_or_path, Scenario):
        return scenario_or_path
    return Scenario.from_file(os.fspath(scenario_or_path))


def run(
    scenario_or_path: Union[Scenario, PathLike],
    out: Optional[PathLike] = None,
    threads: Optional[int] = None,
    progress: bool = False,
    force: bool = False,
) -> Run:
    """Runs a scenario exactly as `conbal run` does, into `out` (default: a folder named after
    the scenario); `force` replaces an earlier run there. Returns the Run of that folder."""
    sc = _scenario(scenario_or_path)
    folder = _run_folder(
        sc, None if out is None else os.fspath(out), threads=threads, progress=progress, force=force
    )
    return Run(folder)


def read_run(folder: PathLike) -> Run:
    """The Run of a finished (or interrupted) run folder."""
    return Run(folder)


def contact_lab(path_or_toml_text: Union[str, "os.PathLike[str]"]) -> pd.DataFrame:
    """The single-contact laboratory: a laboratory file (a path, or its TOML text) driven along
    its path; a DataFrame with exactly contact.csv's columns."""
    if isinstance(path_or_toml_text, os.PathLike) or (
        isinstance(path_or_toml_text, str)
        and "\n" not in path_or_toml_text
        and Path(path_or_toml_text).exists()
    ):
        p = Path(path_or_toml_text)
        try:
            text = p.read_text()
        except OSError as e:
            raise ScenarioError(f"{p}: cannot read the file ({e})") from None
        name = str(p)
    else:
        text, name = str(path_or_toml_text), "contact.toml"
    return pd.read_csv(io.StringIO(_contact_lab_csv(text, name)))
