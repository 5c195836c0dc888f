"""conbal from Python: scenarios, runs, simulations stepped from scripts, the contact laboratory.

Everything is done by the conbal library itself (the same parser, writer and engine as the
command line); this package adds the pandas and numpy views. See docs/python.md.
"""

from __future__ import annotations

import io as _io
import json as _json
import os as _os
from importlib import metadata as _metadata
from pathlib import Path as _Path
from typing import Any as _Any, Dict as _Dict, Optional as _Optional, Union as _Union

import pandas as _pd

from ._conbal import RunError, Scenario, ScenarioError, Simulation
from ._conbal import contact_lab_csv as _contact_lab_csv
from ._conbal import critical_state_figure as _critical_state_figure
from ._conbal import resume_folder as _resume_folder
from ._conbal import run_folder as _run_folder
from ._conbal import study_run as _study_run
from ._conbal import calibrate_run as _calibrate_run

try:
    __version__ = _metadata.version("conbal")
except _metadata.PackageNotFoundError:  # run from a source tree without installing
    __version__ = "0.1.0"

__all__ = [
    "Run",
    "RunError",
    "calibrate",
    "Scenario",
    "ScenarioError",
    "Simulation",
    "__version__",
    "contact_lab",
    "critical_states",
    "plot_critical_states",
    "read_run",
    "resume",
    "run",
    "study",
]

_PathLike = _Union[str, "_os.PathLike[str]"]


class Run:
    """A run folder: its history (a DataFrame with exactly history.csv's columns), its summary
    (the dict of summary.json) and the folder itself."""

    def __init__(self, out: _PathLike):
        self.out = _Path(out)
        if not (self.out / "history.csv").exists():
            raise FileNotFoundError(f"{self.out}: not a run folder (no history.csv)")
        self._history: _Optional[_pd.DataFrame] = None
        self._summary: _Optional[_Dict[str, _Any]] = None

    @property
    def history(self) -> _pd.DataFrame:
        """history.csv as a DataFrame (read once): its columns, then `stage_name`, the name of
        each row's stage (from summary.json; "" when the run has none)."""
        if self._history is None:
            h = _pd.read_csv(self.out / "history.csv")
            names = {
                st.get("number", k): st.get("name", "")
                for k, st in enumerate(self.summary.get("stages", []))
            }
            h["stage_name"] = h["stage"].map(lambda n: names.get(int(n), ""))
            self._history = h
        return self._history

    def stage(self, number: int) -> _pd.DataFrame:
        """The rows of stage `number` (as in the scenario file; 0 the preparation); its
        `stage_*`, `cycles` and `ru` columns are measured from the stage's start."""
        h = self.history
        rows = h[h["stage"] == number]
        if len(rows) == 0:
            raise KeyError(f"{self.out}: no rows of stage {number}")
        return rows

    @property
    def summary(self) -> _Dict[str, _Any]:
        """summary.json as a dict (read once; empty when the run has none)."""
        if self._summary is None:
            p = self.out / "summary.json"
            self._summary = _json.loads(p.read_text()) if p.exists() else {}
        return self._summary

    def shearing(self) -> _pd.DataFrame:
        """The peak and critical state of each triaxial stage (from summary.json), one row per
        stage: `number`, `name`, `peak_*` and `cs_*` columns (the `cs_*` ones NaN for a stage
        shorter than 10 % axial strain)."""
        rows = []
        for st in self.summary.get("stages", []):
            if "peak" not in st:
                continue
            row = {"run": str(self.out), "number": st.get("number"), "name": st.get("name")}
            row.update({f"peak_{k}": v for k, v in st["peak"].items()})
            cs = st.get("critical_state") or {}
            for k in ("stress_ratio", "friction_angle", "void_ratio", "p", "q",
                      "stress_ratio_change", "dilatancy", "stationary"):
                row[f"cs_{k}"] = cs.get(k, float("nan"))
            rows.append(row)
        return _pd.DataFrame(rows)

    @property
    def checkpoints(self) -> list:
        """The run's checkpoint files, sorted by name."""
        return sorted(self.out.glob("*.ckpt"))

    def simulation(self, checkpoint: _Optional[_PathLike] = None) -> Simulation:
        """A Simulation from one of the run's checkpoints (default: the last stage's)."""
        if checkpoint is None:
            stages = sorted(self.out.glob("stage-*.ckpt"), key=lambda p: int(p.name.split("-")[1]))
            if not stages:
                raise FileNotFoundError(f"{self.out}: no stage checkpoint")
            checkpoint = stages[-1]
        return Simulation.from_checkpoint(str(checkpoint))

    def __repr__(self) -> str:
        return f"Run({str(self.out)!r})"


def _scenario(scenario_or_path: _Union[Scenario, _PathLike]) -> Scenario:
    if isinstance(scenario_or_path, Scenario):
        return scenario_or_path
    return Scenario.from_file(_os.fspath(scenario_or_path))


def run(
    scenario_or_path: _Union[Scenario, _PathLike],
    out: _Optional[_PathLike] = None,
    threads: _Optional[int] = None,
    progress: bool = False,
    force: bool = False,
) -> Run:
    """Runs a scenario exactly as `conbal run` does, into `out` (default: a folder named after
    the scenario); `force` replaces an earlier run there. Returns the Run of that folder."""
    sc = _scenario(scenario_or_path)
    folder = _run_folder(
        sc, None if out is None else _os.fspath(out), threads=threads, progress=progress, force=force
    )
    return Run(folder)


def resume(
    checkpoint: _PathLike,
    out: _Optional[_PathLike] = None,
    threads: _Optional[int] = None,
    progress: bool = False,
) -> Run:
    """Continues a run from one of its checkpoints exactly as `conbal resume` does, into `out`
    (default: the checkpoint's folder, whose history is kept up to the checkpoint). The
    checkpoint of a finished run has nothing to resume: its folder is returned unchanged."""
    folder = _resume_folder(
        _os.fspath(checkpoint),
        None if out is None else _os.fspath(out),
        threads=threads,
        progress=progress,
    )
    return Run(folder)


def read_run(folder: _PathLike) -> Run:
    """The Run of a finished (or interrupted) run folder."""
    return Run(folder)


def contact_lab(path_or_toml_text: _Union[str, "_os.PathLike[str]"]) -> _pd.DataFrame:
    """The single-contact laboratory: a laboratory file (a path, or its TOML text) driven along
    its path; a DataFrame with exactly contact.csv's columns."""
    if isinstance(path_or_toml_text, _os.PathLike) or (
        isinstance(path_or_toml_text, str)
        and "\n" not in path_or_toml_text
        and _Path(path_or_toml_text).exists()
    ):
        p = _Path(path_or_toml_text)
        try:
            text = p.read_text()
        except OSError as e:
            raise ScenarioError(f"{p}: cannot read the file ({e})") from None
        name = str(p)
    else:
        text, name = str(path_or_toml_text), "contact.toml"
    return _pd.read_csv(_io.StringIO(_contact_lab_csv(text, name)))


def critical_states(runs: "list[_Union[Run, _PathLike]]") -> _pd.DataFrame:
    """The peaks and critical states of the triaxial stages of several runs (Run objects or
    folders), one row per stage ([Run.shearing]): the points of a critical-state line."""
    frames = [(r if isinstance(r, Run) else Run(r)).shearing() for r in runs]
    return _pd.concat(frames, ignore_index=True) if frames else _pd.DataFrame()


def plot_critical_states(runs: "list[_Union[Run, _PathLike]]", out: _PathLike) -> "list[str]":
    """The e–log p′ figure of several runs' triaxial stages with their critical states, as
    `conbal plot RUNS --out OUT` draws it: writes OUT/critical_state.png and .svg, returns them."""
    dirs = [_os.fspath(r.out if isinstance(r, Run) else r) for r in runs]
    return _critical_state_figure(dirs, _os.fspath(out))


def _table(path: _Path) -> _pd.DataFrame:
    """A study's or calibration's CSV, its `error` column as strings ("" for none)."""
    t = _pd.read_csv(path)
    if "error" in t.columns:
        t["error"] = ["" if _pd.isna(v) else str(v) for v in t["error"]]
    return t


def study(
    path: _Optional[_PathLike] = None,
    *,
    scenario: _Optional[_Union[Scenario, _PathLike]] = None,
    vary: _Optional[_Dict[str, list]] = None,
    combine: str = "grid",
    out: _Optional[_PathLike] = None,
    jobs: _Optional[int] = None,
    progress: bool = False,
) -> _pd.DataFrame:
    """A parameter study exactly as `conbal study` runs it: a study file (`path`), or a base
    `scenario` with `vary` = {dotted key: [values]} (every combination; `combine="zip"` pairs
    the k-th values). Points already finished in `out` are reused, interrupted ones resumed,
    failed ones run again; `jobs` points run at once. Returns study.csv as a DataFrame (one row
    per point: `status`, `error`, `folder`, the varied keys, then what each stage measured),
    with `attrs["out"]` the output folder. A KeyboardInterrupt stops the running points with a
    checkpoint each (the next call resumes them) and is raised after study.csv is written."""
    if path is not None:
        if scenario is not None or vary is not None:
            raise TypeError("conbal.study: give a study file, or scenario= and vary=, not both")
        folder, stopped = _study_run(
            path=_os.fspath(path), out=None if out is None else _os.fspath(out), jobs=jobs,
            progress=progress,
        )
    else:
        if scenario is None or not vary:
            raise TypeError("conbal.study: give a study file, or scenario= and vary={key: [values]}")
        spec = {"vary": dict(vary), "combine": combine}
        folder, stopped = _study_run(
            scenario=_scenario(scenario), spec=spec,
            out=_os.fspath(out) if out is not None else "study", jobs=jobs, progress=progress,
        )
    table = _table(_Path(folder) / "study.csv")
    table.attrs["out"] = str(folder)
    if stopped:
        raise KeyboardInterrupt(f"study interrupted; {folder}/study.csv holds what finished")
    return table


def calibrate(
    path: _Optional[_PathLike] = None,
    *,
    scenario: _Optional[_Union[Scenario, _PathLike]] = None,
    parameters: _Optional[_Dict[str, _Dict[str, _Any]]] = None,
    target: _Optional[_Dict[str, _Any]] = None,
    search: _Optional[_Dict[str, _Any]] = None,
    out: _Optional[_PathLike] = None,
    jobs: _Optional[int] = None,
    progress: bool = False,
) -> _pd.DataFrame:
    """A calibration exactly as `conbal calibrate` runs it: a calibration file (`path`), or a
    base `scenario` with `parameters` = {dotted key: {"min": .., "max": .., "scale": "log"}},
    `target` = {"curve": "lab.csv", "values": {measure: value}, ...} and `search` =
    {"evaluations": .., "seed": .., "batch": ..} (a curve path relative to the working folder).
    Finished evaluations in `out` are reused (the search replays over them). Returns
    calibration.csv as a DataFrame (one row per evaluation: `misfit`, `modelled_misfit`,
    `best`, the parameters, each misfit term), with `attrs["out"]`, `attrs["best"]` (the best
    parameters as a dict) and `attrs["best_scenario"]` (the path of best.toml)."""
    if path is not None:
        if scenario is not None or parameters is not None or target is not None:
            raise TypeError("conbal.calibrate: give a calibration file, or scenario=, parameters= "
                            "and target=, not both")
        folder, stopped, best = _calibrate_run(
            path=_os.fspath(path), out=None if out is None else _os.fspath(out), jobs=jobs,
            progress=progress,
        )
    else:
        if scenario is None or not parameters or not target:
            raise TypeError("conbal.calibrate: give a calibration file, or scenario=, "
                            "parameters={key: {min, max}} and target={curve or values}")
        spec = {"parameters": dict(parameters), "target": dict(target)}
        if search:
            spec["search"] = dict(search)
        folder, stopped, best = _calibrate_run(
            scenario=_scenario(scenario), spec=spec,
            out=_os.fspath(out) if out is not None else "calibration", jobs=jobs,
            progress=progress,
        )
    table = _table(_Path(folder) / "calibration.csv")
    table.attrs["out"] = str(folder)
    if best is not None:
        row = table[table["evaluation"] == best].iloc[0]
        names = [c for c in table.columns[9:] if not c.startswith("term:")]
        table.attrs["best"] = {k: float(row[k]) for k in names}
        table.attrs["best_scenario"] = str(_Path(folder) / "best.toml")
    if stopped:
        raise KeyboardInterrupt(f"calibration interrupted; {folder}/calibration.csv holds what finished")
    return table
