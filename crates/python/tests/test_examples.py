"""The Python examples run and reach what they claim."""

import csv
import re
import subprocess
import sys

from conftest import ROOT

EXAMPLES = ROOT / "examples" / "python"


def test_fit_material_recovers_the_three_parameters_within_2_percent():
    out = subprocess.run(
        [sys.executable, EXAMPLES / "fit_material.py"], check=True, capture_output=True, text=True
    ).stdout
    # The table's rows: name (unit), truth, estimate, error %.
    errors = [float(e) for e in re.findall(r"^\w+ \(.*\)\s+\S+\s+\S+\s+(-?\d+\.\d+)%$", out, re.M)]
    assert len(errors) == 3, out
    assert all(abs(e) < 2.0 for e in errors), out


def test_the_dask_sweep_gathers_sixteen_runs(tmp_path):
    subprocess.run(
        [sys.executable, EXAMPLES / "sweep_dask.py", "--out", tmp_path],
        check=True,
        capture_output=True,
        text=True,
    )
    rows = list(csv.DictReader(open(tmp_path / "sweep.csv")))
    assert len(rows) == 16
    assert (tmp_path / "sweep.png").stat().st_size > 1000
    # A stiffer tissue pushes back harder at every spacing.
    by_h = {}
    for r in rows:
        by_h.setdefault(r["spacing_m"], []).append((float(r["young_pa"]), float(r["peak_force_n"])))
    for pts in by_h.values():
        forces = [f for _, f in sorted(pts)]
        assert forces == sorted(forces) and forces[0] > 0


def test_tick_cost_runs():
    out = subprocess.run(
        [sys.executable, EXAMPLES / "tick_cost.py"], check=True, capture_output=True, text=True
    ).stdout
    assert out.count("overhead") == 2
