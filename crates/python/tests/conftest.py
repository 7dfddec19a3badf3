"""Shared fixtures: the repository's root, the CLI binary, the shared data."""

from __future__ import annotations

import os
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[3]


def shared_data(name: str) -> pathlib.Path:
    """A file of ../shared/data; with HAPTICELL_REQUIRE_DATA=1 (CI) a
    missing file fails the test instead of skipping it."""
    p = ROOT.parent / "shared" / "data" / name
    if not p.is_file():
        if os.environ.get("HAPTICELL_REQUIRE_DATA") == "1":
            pytest.fail(f"{p} is missing and HAPTICELL_REQUIRE_DATA=1")
        pytest.skip(f"{p} is missing")
    return p


@pytest.fixture
def cli() -> pathlib.Path:
    """The `hapticell` binary the README's test command builds
    (target/release/hapticell, or $HAPTICELL_BIN)."""
    p = pathlib.Path(os.environ.get("HAPTICELL_BIN", ROOT / "target" / "release" / "hapticell"))
    if not p.is_file():
        pytest.fail(f"{p} is missing: build it with `cargo build --release -p hapticell`")
    return p


def block(duration_s: float = 0.05, **extra) -> dict:
    """A 4 x 4 x 2 cm Kelvin-Voigt block, bottom fixed, top pressed 1 mm
    at 0.02 m/s, a probe on the top face's centre: a scenario dict."""
    d = {
        "material": {"lambda": 5586.0, "mu": 620.0, "density": 1000.0, "viscosity": 100.0},
        "domain": {"box": {"min": [0.0, 0.0, 0.0], "max": [0.04, 0.04, 0.02]}, "spacing": 0.005},
        "fixed": [{"box": {"min": [-1.0, -1.0, -0.001], "max": [1.0, 1.0, 0.001]}}],
        "displacement": [
            {
                "box": {"min": [-1.0, -1.0, 0.0199], "max": [1.0, 1.0, 0.0201]},
                "value": [0.0, 0.0, -0.001],
                "velocity": 0.02,
            }
        ],
        "solve": {"kind": "dynamic", "dt": 0.001, "duration": duration_s, "tolerance": 1e-8},
        "probe": [{"name": "side", "at": [0.0, 0.02, 0.01]}],
        "output": {"vtk_frames": False},
    }
    d.update(extra)
    return d
