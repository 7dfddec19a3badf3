#!/usr/bin/env python3
"""The two-loop force against the single-rate reference, from `simulate`.

Runs `hapticell simulate` on a scenario as it is (single-rate: every tick
steps the whole network) and with `[haptics] physics_period` set to each
period given (the two-loop algorithm in simulated time), and prints, for
each period, the rms and the largest difference of the rendered force
(tool.csv) and the
largest tick-to-tick change, in % of the reference's peak force, and the
tool's net work on the tissue over the run (J and % of peak force x the
tool's vertical travel). tool.csv is written every tick in all runs.
The reference is the converged single-rate solve: its [solve] is set to
multigrid CG (`method = "mgcg"`) with a budget of 200 iterations a step,
to the scenario's tolerance, and the steps that still stopped short are
printed (a scenario's own budget, such as the liver's 25 CG iterations,
leaves some steps of the reference unconverged).

With `--reference-error` it also runs the single-rate reference at half
its `dt` (tool.csv still every `dt`) and prints the reference against it:
the reference's own time-step error, the floor under which no two-rate
error can be judged.

    python3 validation/two_rate_compare.py scenarios/bench/soft-block-1khz.toml 0.005 0.01
    python3 validation/two_rate_compare.py --reference-error scenarios/bench/soft-block-1khz.toml 0.005
"""

import csv
import json
import math
import os
import re
import subprocess
import sys
import tempfile

BIN = os.environ.get("HAPTICELL", "target/release/hapticell")


def forces(out_dir):
    rows = []
    with open(os.path.join(out_dir, "tool.csv")) as f:
        for r in csv.DictReader(f):
            rows.append(
                (float(r["t"]), float(r["z"]), (float(r["fx"]), float(r["fy"]), float(r["fz"])), [float(r["x"]), float(r["y"]), float(r["z"])])
            )
    return rows


def simulate(scenario, out_dir):
    subprocess.run([BIN, "simulate", scenario, "--out", out_dir, "--force", "--no-plots", "--no-vtk"], check=True, stdout=subprocess.DEVNULL)
    return forces(out_dir)


def with_period(scenario, period, tmp, half_dt=False):
    """A copy of the scenario with tool.csv rows every tick and, unless
    `period` is None, `[haptics] physics_period = period`, else solved to
    convergence (multigrid CG, 200 iterations a step); with `half_dt`,
    stepped at half the scenario's `dt` (rows still every `dt`)."""
    text = open(scenario).read()
    if period is None:
        text = re.sub(r"^(method|max_iterations)\s*=.*\n", "", text, flags=re.M)
        text = re.sub(r"^(dt\s*=\s*[0-9.eE+-]+)", lambda m: m.group(1) + '\nmethod = "mgcg"\nmax_iterations = 200', text, count=1, flags=re.M)
    if re.search(r"^\[haptics\]", text, re.M):
        sys.exit(f"{scenario} already has a [haptics] section")
    dt = re.search(r"^dt\s*=\s*([0-9.eE+-]+)", text, re.M)
    if not dt:
        sys.exit(f"{scenario} has no [solve] dt")
    if re.search(r"^output_every\s*=", text, re.M):
        text = re.sub(r"^output_every\s*=\s*[0-9.eE+-]+", f"output_every = {dt.group(1)}", text, flags=re.M)
    else:
        text = re.sub(r"^(dt\s*=\s*[0-9.eE+-]+)", lambda m: m.group(1) + f"\noutput_every = {dt.group(1)}", text, count=1, flags=re.M)
    if half_dt:
        text = re.sub(r"^dt\s*=\s*[0-9.eE+-]+", f"dt = {float(dt.group(1)) / 2!r}", text, count=1, flags=re.M)
    # Paths in the scenario are relative to its folder: write beside it.
    base = os.path.dirname(os.path.abspath(scenario))
    text = re.sub(
        r'((?:mesh|path_file)\s*=\s*")([^"/][^"]*)"',
        lambda m: m.group(1) + os.path.join(base, m.group(2)) + '"',
        text,
    )
    p = os.path.join(tmp, f"period-{period}{'-half-dt' if half_dt else ''}.toml")
    with open(p, "w") as f:
        f.write(text)
        if period is not None:
            f.write(f"\n[haptics]\nphysics_period = {period}\n")
    return p


def norm(v):
    return math.sqrt(sum(x * x for x in v))


def main():
    args = sys.argv[1:]
    reference_error = "--reference-error" in args
    args = [a for a in args if a != "--reference-error"]
    if len(args) < 2:
        sys.exit(__doc__)
    scenario, periods = args[0], [float(p) for p in args[1:]]
    with tempfile.TemporaryDirectory() as tmp:
        ref = simulate(with_period(scenario, None, tmp), os.path.join(tmp, "single"))
        with open(os.path.join(tmp, "single", "summary.json")) as f:
            solve = json.load(f)["solve"]
        half = []
        if reference_error:
            half = [("single-rate at dt/2", simulate(with_period(scenario, None, tmp, True), os.path.join(tmp, "half")), ref)]
        peak = max(norm(r[2]) for r in ref)
        zs = [r[1] for r in ref]
        print(
            f"{scenario}: {len(ref)} ticks, reference peak {peak:.4f} N, "
            f"{solve['unconverged_steps']} of its steps short of the tolerance {solve['tolerance']:g}"
        )
        print("| physics period | rms error | largest error | largest tick change | net work on the tissue |")
        print("|---|---|---|---|---|")
        for name, rows, against in [("single-rate", ref, ref)] + half + [
            (f"{p * 1e3:g} ms", simulate(with_period(scenario, p, tmp), os.path.join(tmp, f"p{p}")), ref) for p in periods
        ]:
            assert len(rows) == len(against), "tool.csv must have a row per tick (output_every = dt)"
            err = [norm([a - b for a, b in zip(r[2], q[2])]) for r, q in zip(rows, against)]
            step = max(norm([a - b for a, b in zip(rows[k][2], rows[k - 1][2])]) for k in range(1, len(rows)))
            work = -sum(
                sum(f * (x1 - x0) for f, x1, x0 in zip(rows[k][2], rows[k][3], rows[k - 1][3])) for k in range(1, len(rows))
            )
            depth = max(zs) - min(zs)
            rms = math.sqrt(sum(e * e for e in err) / len(err))
            print(
                f"| {name} | {100 * rms / peak:.3f}% | {100 * max(err) / peak:.3f}% | {100 * step / peak:.3f}% | {work:.3e} J ({100 * work / (peak * depth):.2f}% of peak x travel) |"
            )


if __name__ == "__main__":
    main()
