"""A sweep of material and spacing through dask.distributed.

Sixteen runs (four Young's moduli x four cube spacings) of one experiment:
a 1 cm sphere pressed 3 mm into a 4 x 4 x 2 cm Kelvin-Voigt block (bottom
fixed) and held, each a `hapticell` scenario simulated headless. The peak
force on the tool and the largest displacement are gathered into one table
(sweep.csv) and one plot (sweep.png): how the felt force depends on the
tissue, and how much the answer still moves with the spacing.

    python examples/python/sweep_dask.py                     # a 2-worker LocalCluster
    python examples/python/sweep_dask.py --workers 4
    python examples/python/sweep_dask.py --scheduler tcp://host:8786   # a real cluster
    python examples/python/sweep_dask.py --compare           # also one after another, timed

On a cluster every worker needs the `hapticell` package installed
(`pip install ./crates/python`); the runs send only numbers, no files.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import pathlib
import time

import numpy as np

YOUNG_PA = [900.0, 1800.0, 3600.0, 7200.0]
SPACING_M = [0.005, 0.004, 0.0025, 0.002]


def press(young_pa: float, spacing_m: float) -> dict:
    """One run: the press at this modulus and spacing; its peak force (N)
    and largest displacement (m)."""
    import hapticell as hc  # imported on the worker

    # Contact starts with the tool centre a tool radius plus a node radius
    # (h / 2) above the top face: the press is 3 mm from there.
    touch_z = 0.02 + 0.005 + spacing_m / 2
    path = np.array(
        [[0.0, 0.02, 0.02, touch_z], [0.3, 0.02, 0.02, touch_z - 0.003], [0.4, 0.02, 0.02, touch_z - 0.003]]
    )
    scenario = hc.Scenario.from_dict(
        {
            "material": {"young": young_pa, "poisson": 0.45, "density": 1000.0, "viscosity": 100.0},
            "domain": {"box": {"min": [0.0, 0.0, 0.0], "max": [0.04, 0.04, 0.02]}, "spacing": spacing_m},
            "fixed": [{"box": {"min": [-1.0, -1.0, -0.001], "max": [1.0, 1.0, 0.001]}}],
            "solve": {"kind": "dynamic", "dt": 0.001, "duration": 0.4, "tolerance": 1e-6, "max_iterations": 400},
            "tool": {"radius": 0.005, "path": path},
            "output": {"vtk_frames": False},
        },
        name=f"E{young_pa:g}-h{spacing_m:g}",
    )
    started = time.perf_counter()
    r = scenario.simulate(vtk=False, plots=False)
    s = r.summary
    return {
        "young_pa": young_pa,
        "spacing_m": spacing_m,
        "nodes": s["nodes"],
        "peak_force_n": float(np.linalg.norm(r.tool_force_n, axis=1).max()),
        "max_displacement_m": s["tool"]["max_indentation_m"],
        "wall_s": time.perf_counter() - started,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scheduler", help="a dask scheduler's address; default: a LocalCluster")
    ap.add_argument("--workers", type=int, default=2, help="LocalCluster workers (default 2)")
    ap.add_argument("--compare", action="store_true", help="also run the sweep one run after another")
    ap.add_argument("--out", default="hapticell-out/sweep-dask", help="folder for sweep.csv and sweep.png")
    args = ap.parse_args()

    from dask.distributed import Client, LocalCluster

    runs = list(itertools.product(YOUNG_PA, SPACING_M))
    if args.scheduler:
        client = Client(args.scheduler)
    else:
        # One thread per worker process: a run is single-threaded Rust, and
        # the GIL is released while it runs.
        client = Client(LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True))
    print(f"dask: {client}")
    started = time.perf_counter()
    # Largest first, so the long runs do not end up last on one worker.
    order = sorted(runs, key=lambda r: r[1])
    futures = client.map(press, *zip(*order), pure=False)
    rows = sorted(client.gather(futures), key=lambda r: (r["young_pa"], -r["spacing_m"]))
    dask_s = time.perf_counter() - started
    client.close()
    print(f"{len(rows)} runs on dask in {dask_s:.1f} s")

    if args.compare:
        started = time.perf_counter()
        for e, h in runs:
            press(e, h)
        serial_s = time.perf_counter() - started
        print(f"{len(rows)} runs one after another in {serial_s:.1f} s: dask {serial_s / dask_s:.2f}x faster")

    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "sweep.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"{'E (Pa)':>8} {'h (mm)':>7} {'nodes':>6} {'peak |F| (N)':>13} {'max u (mm)':>11} {'run (s)':>8}")
    for r in rows:
        print(
            f"{r['young_pa']:>8.0f} {1e3 * r['spacing_m']:>7.2f} {r['nodes']:>6} "
            f"{r['peak_force_n']:>13.4f} {1e3 * r['max_displacement_m']:>11.3f} {r['wall_s']:>8.2f}"
        )

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    for e in YOUNG_PA:
        pts = [(1e3 * r["spacing_m"], r["peak_force_n"]) for r in rows if r["young_pa"] == e]
        ax.plot(*zip(*pts), "o-", label=f"E = {e:g} Pa")
    ax.set(
        title="3 mm press of a 1 cm sphere: peak force against cube spacing",
        xlabel="cube spacing h (mm)",
        ylabel="peak force on the tool (N)",
    )
    ax.invert_xaxis()
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.savefig(out / "sweep.png", dpi=100)
    print(f"wrote {out / 'sweep.csv'} and {out / 'sweep.png'}")


if __name__ == "__main__":
    main()
