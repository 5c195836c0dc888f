"""The Python module against the command line and against itself."""

import json
import os
import signal
import sys
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import conbal


def test_run_gives_the_cli_history_bit_for_bit(tmp_path, cli, tiny):
    subprocess.run([str(cli), "run", "--quiet", "--out", str(tmp_path / "cli"), str(tiny)], check=True)
    r = conbal.run(str(tiny), out=tmp_path / "py")
    assert (tmp_path / "py" / "history.csv").read_bytes() == (tmp_path / "cli" / "history.csv").read_bytes()
    expected = pd.read_csv(tmp_path / "cli" / "history.csv")
    assert list(r.history.columns) == list(expected.columns) + ["stage_name"]
    assert r.summary["finished"] is True
    assert r.out == tmp_path / "py"
    again = conbal.read_run(tmp_path / "py")
    pd.testing.assert_frame_equal(again.history.drop(columns="stage_name"), expected)
    # Each row's stage by name, as summary.json numbers and names the stages.
    names = {st["number"]: st["name"] for st in r.summary["stages"]}
    assert set(r.history["stage"]) <= set(names)
    assert (r.history["stage_name"] == r.history["stage"].map(names)).all()
    assert r.history["stage_name"].iloc[0] == "preparation"
    last = r.history["stage"].max()
    part = r.stage(last)
    assert (part["stage"] == last).all() and len(part) == (r.history["stage"] == last).sum()


def test_an_earlier_run_is_kept_unless_forced(tmp_path, tiny):
    conbal.run(tiny, out=tmp_path / "a")
    with pytest.raises(conbal.ScenarioError, match="holds an earlier run") as e:
        conbal.run(tiny, out=tmp_path / "a")
    # Said in Python's terms, and true of a finished run.
    msg = str(e.value)
    assert "force=True" in msg and "out=" in msg and "--force" not in msg, msg
    assert "finished" in msg, msg
    conbal.run(tiny, out=tmp_path / "a", force=True)


def test_resume_continues_a_run_into_a_new_folder(tmp_path, cli, tiny):
    """conbal.resume from a mid-run checkpoint into a new folder gives the whole history of the
    run that never stopped; the checkpoint of a finished run changes nothing."""
    whole = conbal.run(tiny, out=tmp_path / "whole")
    subprocess.run([str(cli), "run", "--quiet", "--stop-at", "600", "--out", str(tmp_path / "a"),
                    str(tiny)], check=True)
    r = conbal.resume(tmp_path / "a" / "step-600.ckpt", out=tmp_path / "b")
    assert (tmp_path / "b" / "history.csv").read_bytes() == (whole.out / "history.csv").read_bytes()
    assert r.summary["finished"] is True
    last = sorted(whole.out.glob("stage-*.ckpt"))[-1]
    before = (whole.out / "history.csv").read_bytes()
    again = conbal.resume(last)
    assert again.out == whole.out and (whole.out / "history.csv").read_bytes() == before


def test_the_module_namespace_and_numpy_values(tiny):
    assert isinstance(conbal.__version__, str) and conbal.__version__[0].isdigit()
    public = {n for n in dir(conbal) if not n.startswith("_")}
    for leaked in ["Any", "json", "os", "pd", "Path", "io", "Optional"]:
        assert leaked not in public, leaked
    assert {"Scenario", "Simulation", "run", "resume", "read_run", "contact_lab"} <= public
    sc = conbal.Scenario.from_file(tiny)
    sc.set("packing.count", np.int64(100))
    sc.set("material.friction", np.float64(0.4))
    sc.set("packing.radii", ("0.5 mm", "0.75 mm"))
    assert sc.get("packing.count") == 100 and sc.get("material.friction") == 0.4
    sc.check()
    # A scenario made in memory is named as such in its errors, not after a file.
    q = conbal.Scenario.quickstart()
    q.set("stage.1.stress", "-5 kPa")
    with pytest.raises(conbal.ScenarioError, match=r"Scenario\.quickstart\(\)") as e:
        q.check()
    assert "quickstart.toml" not in str(e.value)


def test_stepping_in_chunks_equals_one_run(tiny):
    one = conbal.Simulation(str(tiny))
    one.run()
    chunks = conbal.Simulation(conbal.Scenario.from_file(tiny))
    while not chunks.finished:
        chunks.step(777)
    assert chunks.steps == one.steps
    for name in ["positions", "velocities", "spins", "stress", "strain", "cell"]:
        assert np.array_equal(getattr(chunks, name), getattr(one, name)), name
    stages = conbal.Simulation(str(tiny))
    while not stages.finished:
        stages.run_stage()
    assert np.array_equal(stages.positions, one.positions)


def test_the_final_state_is_the_cli_one(tmp_path, cli, tiny):
    subprocess.run([str(cli), "run", "--quiet", "--out", str(tmp_path / "cli"), str(tiny)], check=True)
    sim = conbal.Simulation(str(tiny))
    sim.run()
    last = pd.read_csv(tmp_path / "cli" / "history.csv").iloc[-1]
    s = sim.stress
    assert last["step"] == sim.steps
    assert last["s11"] == s[0, 0] and last["s22"] == s[1, 1] and last["s12"] == s[0, 1]
    assert last["e11"] == sim.strain[0, 0]


def test_arrays_and_contacts(tiny):
    sim = conbal.Simulation(str(tiny))
    sim.run_stage()
    n = 120
    assert sim.positions.shape == (n, 3) and sim.velocities.shape == (n, 3)
    assert sim.spins.shape == (n, 3) and sim.radii.shape == (n,)
    assert list(sim.labels) == list(range(n))
    assert set(np.round(sim.radii * 1e3, 6)) <= {0.5, 0.75}
    assert np.all(sim.positions[:, 2] == 0.0)  # a monolayer
    c = sim.contacts()
    m = len(c["fn"])
    assert m > n  # a packed monolayer
    assert c["normal"].shape == (m, 3) and c["ft"].shape == (m, 3) and c["branch"].shape == (m, 3)
    assert c["sliding"].dtype == bool and c["i"].shape == (m,)
    assert np.allclose(np.linalg.norm(c["normal"], axis=1), 1.0)
    # Love-Weber: σ = Σ f ⊗ l / V with f = fn n + ft (compression positive). sim.stress is of the
    # last step's forces and contacts() of the positions after it: they differ by one step's
    # motion (6e-5 of σ11 here); a wrong sign of ft would be off by 4e-3.
    f = c["fn"][:, None] * c["normal"] + c["ft"]
    vol = np.linalg.det(sim.cell[:2, :2]) * sim.cell[2, 2]
    sigma = np.einsum("ka,kb->ab", f, c["branch"]) / vol
    sigma = 0.5 * (sigma + sigma.T)
    assert np.abs(sigma[:2, :2] - sim.stress[:2, :2]).max() < 1e-3 * abs(sim.stress[0, 0])
    st = sim.stats()
    assert st["contacts"] == m and st["particles"] == n


def test_checkpoints_round_trip_and_resume_with_the_cli(tmp_path, cli, tiny):
    sim = conbal.Simulation(str(tiny))
    sim.step(5000)
    sim.save_checkpoint(str(tmp_path / "s.ckpt"))
    back = conbal.Simulation.from_checkpoint(str(tmp_path / "s.ckpt"))
    assert back.steps == sim.steps and np.array_equal(back.positions, sim.positions)
    sim.run()
    back.run()
    assert np.array_equal(back.positions, sim.positions)
    subprocess.run([str(cli), "resume", "--quiet", "--out", str(tmp_path / "r"), str(tmp_path / "s.ckpt")], check=True)
    last = pd.read_csv(tmp_path / "r" / "history.csv").iloc[-1]
    assert last["step"] == sim.steps and last["s11"] == sim.stress[0, 0]
    bad = tmp_path / "bad.ckpt"
    data = bytearray((tmp_path / "s.ckpt").read_bytes())
    data[len(data) // 2] ^= 0x5A
    bad.write_bytes(bytes(data))
    with pytest.raises(conbal.ScenarioError, match="not a usable checkpoint"):
        conbal.Simulation.from_checkpoint(str(bad))


def test_scenario_edits(tmp_path, tiny):
    sc = conbal.Scenario.from_file(tiny)
    assert sc.get("packing.count") == 120 and sc.get("stage.2.strain") == "0.3 %"
    sc.set("material.friction", 0.4)
    sc.set("stage.2.strain", "0.2 %")
    sc.set("dynamics.time_step", {"safety": 0.4})
    sc.set("output.every", 25)
    sc.check()
    text = sc.to_toml()
    again = conbal.Scenario.from_toml(text)
    assert again.get("material.friction") == 0.4 and again.get("stage.2.strain") == "0.2 %"
    assert again.get("dynamics.time_step.safety") == 0.4
    assert sc.name == "tiny"
    with pytest.raises(KeyError):
        sc.set("stage.7.strain", "1 %")
    with pytest.raises(KeyError):
        sc.get("packing.nothing")
    with pytest.raises(TypeError):
        sc.set("packing.count", object())


def test_bad_scenarios_raise_the_cli_message(tmp_path, cli, repo):
    for path in sorted((repo / "crates" / "conbal" / "tests" / "bad").glob("*.toml")):
        out = subprocess.run([str(cli), "check", str(path)], capture_output=True, text=True)
        assert out.returncode == 2
        message = out.stderr.strip().removeprefix("conbal: error: ")
        with pytest.raises(conbal.ScenarioError) as e:
            conbal.Scenario.from_file(str(path)).check()
        assert issubclass(conbal.ScenarioError, ValueError)
        assert str(e.value) == message, path.name
        with pytest.raises(conbal.ScenarioError):
            conbal.run(str(path), out=tmp_path / path.stem)
    with pytest.raises(conbal.ScenarioError, match="cannot read"):
        conbal.Scenario.from_file(str(tmp_path / "missing.toml"))
    with pytest.raises(conbal.ScenarioError):
        conbal.Scenario.from_toml("version = [")


def test_contact_lab_matches_the_cli(tmp_path, cli, repo):
    lab = repo / "scenarios" / "contact-cycle.toml"
    subprocess.run([str(cli), "contact", "--out", str(tmp_path / "lab"), str(lab)], check=True, capture_output=True)
    expected = pd.read_csv(tmp_path / "lab" / "contact.csv")
    pd.testing.assert_frame_equal(conbal.contact_lab(str(lab)), expected)
    pd.testing.assert_frame_equal(conbal.contact_lab(lab.read_text()), expected)
    with pytest.raises(conbal.ScenarioError):
        conbal.contact_lab("version = 1\n[law]\n")


def test_ctrl_c_interrupts_promptly_and_the_simulation_goes_on():
    sim = conbal.Simulation(conbal.Scenario.quickstart())  # some 5 s of work: the signal lands in it
    timer = threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT))
    t0 = time.monotonic()
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        sim.step(10**12)
    assert time.monotonic() - t0 < 5.0
    before = sim.steps
    assert before > 0
    sim.step(10)
    assert sim.steps == before + 10


def test_the_notebook_example_runs_and_plots(tmp_path, repo, monkeypatch):
    """examples/python/liquefaction.ipynb, executed as Jupyter would (reduced): it runs a K0 +
    undrained cyclic test, reads K0 and the cycles to liquefaction, and draws the figure."""
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("CONBAL_EXAMPLE_SMALL", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(repo / "examples" / "python" / "liquefaction.ipynb", as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    printed = "".join(o.get("text", "") for c in nb.cells for o in c.get("outputs", []))
    assert "K0 = " in printed and "cycles to liquefaction" in printed, printed
    assert (tmp_path / "csr-test.png").stat().st_size > 10_000


def test_examples_run_reduced(tmp_path, repo):
    env = dict(os.environ, CONBAL_EXAMPLE_SMALL="1", MPLBACKEND="Agg")
    for ex in sorted((repo / "examples" / "python").glob("*.py")):
        subprocess.run([sys.executable, str(ex)], cwd=tmp_path, env=env, check=True, timeout=600)


def test_ctrl_c_in_a_run_leaves_a_resumable_folder(tmp_path, cli):
    timer = threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        conbal.run(conbal.Scenario.quickstart(), out=tmp_path / "q")
    assert (tmp_path / "q" / "interrupted.ckpt").exists()
    summary = conbal.read_run(tmp_path / "q").summary
    assert summary["finished"] is False
    out = subprocess.run([str(cli), "resume", "--quiet", str(tmp_path / "q" / "interrupted.ckpt")], capture_output=True)
    assert out.returncode == 0, out.stderr
    assert conbal.read_run(tmp_path / "q").summary["finished"] is True


def test_experiment_stages_report_to_python(tmp_path, cli, repo):
    """A stiffness and a dynamic-properties stage stepped from Python give their results as dicts,
    equal to the CLI's dynamic_properties.csv and stiffness.json for the same scenario."""
    path = repo / "crates" / "conbal" / "tests" / "dynamic-small.toml"
    sim = conbal.Simulation(path, threads=1)
    sim.run()
    got = dict(sim.experiments())
    assert set(got) == {2, 3}, "numbered as the file's [[stage]]s"
    stiff = got[2]["Stiffness"]
    dyn = got[3]["Dynamic"]
    assert len(dyn["points"]) == 3
    subprocess.run([str(cli), "run", str(path), "--out", str(tmp_path / "a"), "--quiet",
                    "--threads", "1"], check=True)
    csv = pd.read_csv(tmp_path / "a" / "dynamic_properties.csv")
    for p, (_, row) in zip(dyn["points"], csv.iterrows()):
        assert p["secant_modulus"] == pytest.approx(row["secant_modulus"], rel=1e-12)
        assert p["damping_ratio"] == pytest.approx(row["damping_ratio"], rel=1e-12)
    import json
    cli_stiff = json.loads((tmp_path / "a" / "stiffness.json").read_text())
    assert stiff["shear"] == pytest.approx(cli_stiff["shear_modulus"], rel=1e-12)


def test_critical_states_of_several_runs(tmp_path, tiny):
    """Run.shearing, critical_states and plot_critical_states over two run folders whose
    triaxial stage settles at q/p = 1.2 and 1.3 (history rows written here, with the columns of
    a real run; summary.json's peak and critical_state as the writer puts them)."""
    header = list(conbal.run(tiny, out=tmp_path / "tiny").history.columns[:-1])
    runs = []
    for k, m in enumerate([1.2, 1.3]):
        out = tmp_path / f"tx{k}"
        out.mkdir()
        rows = []
        for i in range(200):
            ea = 0.3 * i / 199
            row = {c: 0.0 for c in header}
            p = 100e3 * (1 + k)
            row.update(stage=2, stage_e11=ea, p=p, q=m * p * min(1.0, ea / 0.02), void_ratio=0.8 - 0.05 * k)
            rows.append(row)
        pd.DataFrame(rows, columns=header).to_csv(out / "history.csv", index=False)
        cs = {"stress_ratio": m, "friction_angle": 30.0, "void_ratio": 0.8 - 0.05 * k, "p": 100e3 * (1 + k),
              "q": m * 100e3 * (1 + k), "stress_ratio_change": 0.0, "dilatancy": 0.0, "stationary": True}
        peak = {"stress_ratio": m, "friction_angle": 30.0, "axial_strain": 0.02, "p": 100e3, "void_ratio": 0.8,
                "dilatancy": 0.0, "dilatancy_axial": 0.0}
        summary = {"dimension": 3, "stages": [{"number": 2, "name": "tx", "type": "triaxial", "peak": peak,
                                                "critical_state": cs}]}
        (out / "summary.json").write_text(json.dumps(summary))
        runs.append(out)
    table = conbal.critical_states(runs)
    assert list(table["cs_stress_ratio"]) == [1.2, 1.3]
    assert list(table["number"]) == [2, 2]
    files = conbal.plot_critical_states(runs, tmp_path / "cmp")
    assert any(f.endswith("critical_state.png") for f in files)
    assert (tmp_path / "cmp" / "critical_state.png").stat().st_size > 1000


def test_a_study_returns_its_table_and_reuses_its_points(tmp_path, repo, cli):
    """conbal.study over a Scenario and a vary dict: one row per point, each point's history the
    command line's for its scenario.toml; a second call reuses every point."""
    base = conbal.Scenario.from_file(repo / "crates" / "conbal" / "tests" / "study" / "base.toml")
    t = conbal.study(scenario=base, vary={"material.friction": [0.2, 0.4]}, out=tmp_path / "s", jobs=2)
    assert list(t["status"]) == ["done", "done"]
    assert list(t["material.friction"]) == [0.2, 0.4]
    assert t["shear.end.p"].between(0.99e5, 1.01e5).all()
    point = tmp_path / "s" / t["folder"][0]
    subprocess.run([str(cli), "run", "--quiet", "--out", str(tmp_path / "alone"), str(point / "scenario.toml")], check=True)
    assert (point / "history.csv").read_bytes() == (tmp_path / "alone" / "history.csv").read_bytes()
    again = conbal.study(scenario=base, vary={"material.friction": [0.2, 0.4]}, out=tmp_path / "s")
    assert list(again["status"]) == ["reused", "reused"]
    assert again.attrs["out"] == str(tmp_path / "s")
    with pytest.raises(conbal.ScenarioError, match="a list of the values"):
        conbal.study(scenario=base, vary={"material.friction": 0.3}, out=tmp_path / "bad")


def test_a_calibration_recovers_a_hidden_stress(tmp_path, repo):
    """conbal.calibrate with dicts: the consolidation stress of a hidden run (130 kPa) found from
    its end mean stress within 1.5 %, the best parameters in attrs."""
    path = repo / "crates" / "conbal" / "tests" / "study" / "base.toml"
    hidden = conbal.Scenario.from_file(path)
    hidden.set("stage.1.stress", "130 kPa")
    p = conbal.run(hidden, out=tmp_path / "hidden", threads=2).history["p"].iloc[-1]
    t = conbal.calibrate(
        scenario=conbal.Scenario.from_file(path),
        parameters={"stage.1.stress": {"min": "50 kPa", "max": "300 kPa", "scale": "log"}},
        target={"values": {"shear.end.p": float(p)}},
        search={"evaluations": 12, "seed": 3},
        out=tmp_path / "c",
        jobs=2,
    )
    assert len(t) == 12
    got = t.attrs["best"]["stage.1.stress"]
    assert abs(got / 130 - 1) < 0.015, got
    assert (tmp_path / "c" / "best.toml").exists()
    assert t.loc[t["best"] == "yes", "stage.1.stress"].iloc[0] == got


def test_the_calibration_notebook_runs_and_plots(tmp_path, repo, monkeypatch):
    """examples/python/calibrate_rolling.ipynb, executed as Jupyter would (reduced): it
    calibrates μr to the shipped curve and draws the fit."""
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("CONBAL_EXAMPLE_SMALL", "1")
    monkeypatch.setenv("CONBAL_EXAMPLES", str(repo / "examples" / "python"))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(repo / "examples" / "python" / "calibrate_rolling.ipynb", as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    printed = "".join(o.get("text", "") for c in nb.cells for o in c.get("outputs", []))
    assert "calibrated rolling resistance" in printed, printed
    assert (tmp_path / "calibrate-rolling.png").stat().st_size > 10_000
