"""Scenario, simulate() and write(): the command line's outputs from Python."""

import json
import os
import signal
import subprocess
import threading

import numpy as np
import pytest

import hapticell as hc
from conftest import ROOT, block


def drop_volatile(summary):
    """summary.json without what differs between two runs of the same
    scenario: the wall time and the scenario's path as given."""
    s = json.loads(json.dumps(summary))
    s.pop("scenario", None)
    s["solve"].pop("wall_time_s", None)
    for r in s.get("runs", []):
        r.pop("scenario", None)
        r["solve"].pop("wall_time_s", None)
    return s


@pytest.mark.parametrize(
    "scenario",
    ["scenarios/example.toml", "scenarios/bench/soft-block-1khz.toml"],
)
def test_simulate_writes_what_the_cli_writes(cli, tmp_path, scenario):
    path = ROOT / scenario
    text = path.read_text()
    if "soft-block" in scenario:
        # A shorter run of the same press (the first 0.6 s: contact from about 0.2 s).
        text = text.replace("duration = 3.5", "duration = 0.6")
        path = tmp_path / "soft-block.toml"
        path.write_text(text)
        (tmp_path / "soft-block-path.csv").write_text((ROOT / "scenarios/bench/soft-block-path.csv").read_text())
    subprocess.run([cli, "simulate", path, "--out", tmp_path / "cli", "--quiet"], check=True)
    result = hc.Scenario.load(str(path)).simulate()
    files = result.write(str(tmp_path / "py"))
    cli_files = sorted(
        str(p.relative_to(tmp_path / "cli")) for p in (tmp_path / "cli").rglob("*") if p.is_file()
    )
    assert sorted(files) == cli_files
    for name in files:
        a = (tmp_path / "cli" / name).read_bytes()
        b = (tmp_path / "py" / name).read_bytes()
        if name == "summary.json":
            assert drop_volatile(json.loads(a)) == drop_volatile(json.loads(b))
        else:
            assert a == b, name
    # The arrays are the CSV files' numbers.
    summary = result.summary
    assert summary["nodes"] == json.loads((tmp_path / "cli/summary.json").read_text())["nodes"]
    if result.tool_force_n is not None:
        rows = np.loadtxt(tmp_path / "cli/tool.csv", delimiter=",", skiprows=1)
        np.testing.assert_array_equal(result.tool_times_s, rows[:, 0])
        np.testing.assert_array_equal(result.tool_position_m, rows[:, 1:4])
        np.testing.assert_array_equal(result.tool_force_n, rows[:, 4:7])
        np.testing.assert_array_equal(result.tool_contact, rows[:, 7] == 1)
        assert result.tool_contact.any() and result.tool_force_n[:, 2].max() > 0.01


def test_a_scenario_from_a_dict_runs_and_gives_arrays_in_si(tmp_path):
    sc = hc.Scenario.from_dict(block(0.05), name="block")
    assert "[material]" in sc.toml and "block" in repr(sc)
    r = sc.simulate(vtk=False, plots=False)
    t = r.times_s
    assert t.shape == (51,) and t[0] == 0.0 and t[-1] == pytest.approx(0.05)
    assert r.probe_names == ["side"]
    u = r.probe_displacements_m
    assert u.shape == (1, 51, 3)
    # Pressing the top down 1 mm bulges the side outward (-x at x = 0).
    assert u[0, -1, 0] < 0.0
    f = r.reaction_n
    assert f.shape == (51, 3) and f[-1, 2] < 0.0
    assert r.tool_force_n is None and r.tool_times_s is None and r.runs == []
    files = r.write(str(tmp_path / "out"))
    assert set(files) == {"summary.json", "probes.csv", "reaction.csv"}
    # The same scenario from its TOML text gives the same numbers.
    again = hc.Scenario.from_toml(sc.toml, name="block").simulate(vtk=False, plots=False)
    np.testing.assert_array_equal(again.reaction_n, f)


def test_a_tool_path_can_be_a_numpy_array():
    path = np.array([[0.0, 0.02, 0.02, 0.03], [0.2, 0.02, 0.02, 0.017]])
    d = block(0.2, tool={"radius": 0.005, "path": path})
    del d["displacement"]
    r = hc.Scenario.from_dict(d).simulate(vtk=False, plots=False)
    assert r.tool_force_n.shape == (201, 3)
    assert r.tool_contact[-1] and r.tool_force_n[-1, 2] > 0.0
    np.testing.assert_allclose(r.tool_position_m[-1], [0.02, 0.02, 0.017])


def test_a_sweep_gives_one_result_per_velocity(tmp_path):
    r = hc.Scenario.from_dict(block(0.05, sweep={"velocity": [0.02, 0.1]})).simulate(plots=False)
    runs = r.runs
    assert [v for v, _ in runs] == [0.02, 0.1]
    slow, fast = runs[0][1].reaction_n, runs[1][1].reaction_n
    # The faster press reaches the full displacement first: more force early.
    assert abs(fast[10, 2]) > abs(slow[10, 2])
    files = r.write(str(tmp_path / "sweep"))
    assert "sweep.csv" in files and "v0.1/reaction.csv" in files
    sub = runs[1][1].write(str(tmp_path / "one"))
    assert "reaction.csv" in sub


@pytest.mark.parametrize(
    "data, match",
    [
        ({"material": {"lambda": 1.0, "mu": 1.0}}, "domain"),
        (block(0.05, solve={"kind": "dynamic", "dt": -1.0, "duration": 1.0}), "dt"),
        (block(0.05, material={"lambda": 1.0}), "material"),
        ({"material": None}, "material"),
        ({"material": {"lambda": object()}}, "not a scenario value"),
        ([1, 2], "dict of sections"),
    ],
)
def test_a_bad_scenario_is_a_scenario_error_with_the_key(data, match):
    with pytest.raises(hc.ScenarioError, match=match):
        hc.Scenario.from_dict(data)


def test_bad_files_and_folders_are_errors(tmp_path):
    with pytest.raises(hc.ScenarioError, match="cannot read"):
        hc.Scenario.load(str(tmp_path / "nope.toml"))
    (tmp_path / "bad.toml").write_text("[material\n")
    with pytest.raises(hc.ScenarioError, match="bad.toml:1"):
        hc.Scenario.load(str(tmp_path / "bad.toml"))
    r = hc.Scenario.from_dict(block(0.01)).simulate(vtk=False, plots=False)
    out = tmp_path / "out"
    r.write(str(out))
    with pytest.raises(hc.HapticellError, match="not empty"):
        r.write(str(out))
    assert "probes.csv" in r.write(str(out), force=True)


def test_ctrl_c_stops_a_long_simulation():
    sc = hc.Scenario.from_dict(block(60.0))
    timer = threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        sc.simulate(vtk=False, plots=False)
    timer.join()


def test_run_is_the_real_time_loop_and_returns_its_stats(tmp_path):
    path = ROOT / "scenarios/bench/soft-block-1khz.toml"
    stats = hc.run(str(path), str(tmp_path / "run"), duration_s=0.3)
    assert stats["ticks"] > 100 and stats["loops"] == "two"
    assert (tmp_path / "run/force.csv").is_file() and (tmp_path / "run/stats.json").is_file()
    assert json.loads((tmp_path / "run/stats.json").read_text())["ticks"] == stats["ticks"]
    with pytest.raises(hc.HapticellError, match="not empty"):
        hc.run(str(path), str(tmp_path / "run"), duration_s=0.1)
    single = hc.run(str(path), str(tmp_path / "run"), duration_s=0.1, single_rate=True, force=True)
    assert single["loops"] == "single-rate"
    with pytest.raises(hc.RunError, match="unknown device"):
        hc.run(str(path), str(tmp_path / "x"), device="falcon9")
    with pytest.raises(ValueError, match="--bogus"):
        hc.run(str(path), str(tmp_path / "x"), args=["--bogus"])


def test_ctrl_c_ends_a_real_time_run_cleanly(tmp_path):
    # A UDP device with no bridge and no duration runs until stopped.
    path = ROOT / "scenarios/bench/soft-block-1khz.toml"
    timer = threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        hc.run(str(path), str(tmp_path / "udp"), device="udp:127.0.0.1:0")
    timer.join()
    stats = json.loads((tmp_path / "udp/stats.json").read_text())
    assert stats["ticks"] > 100
