"""hapticell: real-time haptic simulation of soft tissue, from Python.

The tissue is a cellular neural network on a cubic grid (Navier-Cauchy
and Kelvin-Voigt templates). Everything is SI (m, s, N, Pa, kg/m^3,
Pa s), and a name carries its unit where the command line's does.

A tour (docs/python.md has more)::

    import numpy as np, hapticell as hc
    model = hc.Model.box([0, 0, 0], [0.04, 0.04, 0.02], spacing_m=0.004)
    scene = hc.HapticScene(model, hc.Material.liver(), tool_radius_m=0.005)
    for z in np.linspace(0.026, 0.02, 200):
        force_n = scene.tick([0.02, 0.02, z])
    u_m = scene.displacements()           # (nodes, 3)

    sc = hc.Scenario.load("scenarios/example.toml")
    result = sc.simulate()                # numpy arrays, summary dict
    result.write("out")                   # the files `hapticell simulate` writes

Errors are exceptions (``ScenarioError``, ``MeshError``, ``SceneError``,
``RunError``, all ``HapticellError``) with the command line's one-line
messages.
"""

from __future__ import annotations

from . import _native
from ._native import (
    HapticellError,
    HapticScene,
    Material,
    MeshError,
    Model,
    RunError,
    SceneError,
    Scenario,
    ScenarioError,
    SimulationResult,
    run,
    time_ticks,
)

__version__ = _native.__version__

__all__ = [
    "HapticellError",
    "HapticScene",
    "Material",
    "MeshError",
    "Model",
    "RunError",
    "SceneError",
    "Scenario",
    "ScenarioError",
    "SimulationResult",
    "run",
    "time_ticks",
    "__version__",
]
