"""The cost of one haptic tick from Python against the same tick from Rust.

A small scene (a 4 x 4 x 2 cm block at h = 4 mm, 726 nodes, a 5 mm tool)
is ticked 10,000 times along a press-and-hold path twice, single-rate
(every tick steps the tissue) and two-rate (a physics step every 10 ticks,
the ticks between rendered from the contact model), each: once from a
Python loop calling `scene.tick(p)` (timed around each call with
perf_counter_ns), once by `hapticell.time_ticks`, which runs the same ticks
in a Rust loop and times each one there. The difference of the medians is
what crossing into Python costs per tick.

    python examples/python/tick_cost.py
"""

from __future__ import annotations

import time

import numpy as np

import hapticell as hc

N = 10_000


def compare(period: int) -> None:
    model = hc.Model.box([0.0, 0.0, 0.0], [0.04, 0.04, 0.02], spacing_m=0.004)
    scene = hc.HapticScene(model, hc.Material.liver(), tool_radius_m=0.005, physics_period_ticks=period)
    z = np.concatenate([np.linspace(0.027, 0.022, N // 2), np.full(N - N // 2, 0.022)])
    path = np.column_stack([np.full(N, 0.02), np.full(N, 0.02), z])

    points = [list(p) for p in path]
    py_ns = np.empty(N)
    clock = time.perf_counter_ns
    for i, p in enumerate(points):
        t0 = clock()
        scene.tick(p)
        py_ns[i] = clock() - t0
    f_py = scene.tick(points[-1])

    scene.reset()
    rust_s = hc.time_ticks(scene, path)
    f_rust = scene.tick(points[-1])
    assert np.array_equal(f_py, f_rust), "the two loops must render the same force"

    py_us, rust_us = np.median(py_ns) / 1e3, np.median(rust_s) * 1e6
    kind = "single-rate" if period == 1 else f"two-rate, physics every {period} ticks"
    print(f"{model.node_count} nodes, {N} ticks of a press and hold, {kind}")
    print(f"  scene.tick() from Python: median {py_us:8.2f} us (p99 {np.percentile(py_ns, 99) / 1e3:8.2f} us)")
    print(f"  the same tick in Rust:    median {rust_us:8.2f} us (p99 {np.percentile(rust_s, 99) * 1e6:8.2f} us)")
    print(f"  Python's overhead: {py_us - rust_us:.2f} us per tick")


def main() -> None:
    compare(1)
    compare(10)


if __name__ == "__main__":
    main()
