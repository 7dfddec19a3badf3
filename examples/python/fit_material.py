"""Recover a tissue's lambda, mu and eta from measured force curves.

A "measured" experiment is made with hapticell itself: a Kelvin-Voigt block
(4 x 4 x 2 cm, bottom fixed) whose top face is driven 1 mm down with its
sides on rollers (confined compression) and, in a second test, 1 mm
sideways with free sides (shear), each at 2 cm/s and then held;
the reaction force on the top face is recorded every millisecond, and 2%
noise (of each curve's peak) is added. Then scipy.optimize.least_squares
finds the material that reproduces both curves, starting from a guess off by
a factor of two, and the script prints truth, estimate and error.

    python examples/python/fit_material.py            # the fit, about a minute
    python examples/python/fit_material.py --plot fit.png

One unconfined press does not tell lambda from mu well (a nearly
incompressible block's force and bulge change little with lambda): the
confined press measures lambda + 2 mu, the shear mu, and the ramps'
overshoot eta.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import least_squares

import hapticell as hc

TRUTH = {"lambda": 5586.0, "mu": 620.0, "viscosity": 100.0}  # Pa, Pa, Pa s
NOISE = 0.02  # of each curve's peak


ROLLERS = [  # the four sides, each held only along its normal
    {"box": {"min": [-1.0, -1.0, -1.0], "max": [0.0001, 1.0, 1.0]}, "components": ["x"]},
    {"box": {"min": [0.0399, -1.0, -1.0], "max": [1.0, 1.0, 1.0]}, "components": ["x"]},
    {"box": {"min": [-1.0, -1.0, -1.0], "max": [1.0, 0.0001, 1.0]}, "components": ["y"]},
    {"box": {"min": [-1.0, 0.0399, -1.0], "max": [1.0, 1.0, 1.0]}, "components": ["y"]},
]


def experiment(params: dict, direction: list[float], confined: bool) -> np.ndarray:
    """The reaction force on the driven top face along `direction` (N),
    every 1 ms for 0.2 s."""
    bottom = {"box": {"min": [-1.0, -1.0, -0.001], "max": [1.0, 1.0, 0.001]}}
    scenario = hc.Scenario.from_dict(
        {
            "material": {**params, "density": 1000.0},
            "domain": {"box": {"min": [0.0, 0.0, 0.0], "max": [0.04, 0.04, 0.02]}, "spacing": 0.005},
            "fixed": [bottom] + (ROLLERS if confined else []),
            "displacement": [
                {
                    "box": {"min": [-1.0, -1.0, 0.0199], "max": [1.0, 1.0, 0.0201]},
                    "value": [0.001 * d for d in direction],
                    "velocity": 0.02,
                }
            ],
            "solve": {"kind": "dynamic", "dt": 0.001, "duration": 0.2, "tolerance": 1e-9},
        },
        name="fit",
    )
    r = scenario.simulate(vtk=False, plots=False)
    return r.reaction_n @ np.asarray(direction)


TESTS = {"confined compression": ([0.0, 0.0, -1.0], True), "shear": ([1.0, 0.0, 0.0], False)}


def curves(params: dict) -> dict[str, np.ndarray]:
    return {name: experiment(params, d, c) for name, (d, c) in TESTS.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--plot", help="write the measured and fitted curves to this PNG")
    args = ap.parse_args()

    rng = np.random.default_rng(args.seed)
    clean = curves(TRUTH)
    measured = {k: v + NOISE * np.abs(v).max() * rng.standard_normal(v.shape) for k, v in clean.items()}
    sigma = {k: NOISE * np.abs(v).max() for k, v in clean.items()}
    names = list(TRUTH)
    evals = 0

    def residuals(log_x: np.ndarray) -> np.ndarray:
        nonlocal evals
        evals += 1
        params = dict(zip(names, np.exp(log_x)))
        try:
            model = curves(params)
        except (hc.HapticellError, ValueError):
            return np.full(sum(v.size for v in measured.values()), 1e3)
        return np.concatenate([(model[k] - measured[k]) / sigma[k] for k in measured])

    guess = np.log([2.0 * TRUTH["lambda"], 0.5 * TRUTH["mu"], 2.0 * TRUTH["viscosity"]])
    started = time.perf_counter()
    fit = least_squares(residuals, guess, x_scale=1.0, diff_step=1e-3, xtol=1e-10, ftol=1e-10)
    wall = time.perf_counter() - started
    estimate = dict(zip(names, np.exp(fit.x)))

    print(f"{'parameter':<18}{'truth':>12}{'estimate':>12}{'error':>9}")
    worst = 0.0
    for k in names:
        err = (estimate[k] - TRUTH[k]) / TRUTH[k]
        worst = max(worst, abs(err))
        unit = "Pa s" if k == "viscosity" else "Pa"
        print(f"{k + ' (' + unit + ')':<18}{TRUTH[k]:>12.1f}{estimate[k]:>12.1f}{100 * err:>8.2f}%")
    print(
        f"{evals} simulations in {wall:.1f} s; reduced chi-square "
        f"{2 * fit.cost / (fit.fun.size - len(names)):.3f}; worst error {100 * worst:.2f}%"
    )
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fitted = curves(estimate)
        t_ms = np.arange(next(iter(clean.values())).size)
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
        for ax, k in zip(axes, TESTS):
            ax.plot(t_ms, measured[k], ".", ms=3, color="0.6", label="measured (2% noise)")
            ax.plot(t_ms, fitted[k], "-", color="C0", label="fitted")
            ax.set(title=f"{k}: reaction on the top face", xlabel="time (ms)", ylabel="force (N)")
            ax.legend(loc="lower right")
        fig.savefig(args.plot, dpi=100)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
