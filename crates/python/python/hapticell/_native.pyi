"""Types of hapticell's extension module (re-exported by `hapticell`).
Units are SI: m, s, N, Pa, kg/m^3, Pa s."""

from os import PathLike
from typing import Any, Literal, Mapping, Sequence

import numpy as np
import numpy.typing as npt

__version__: str

_Vec3 = Sequence[float] | npt.NDArray[np.float64]
_Path = str | PathLike[str]

class HapticellError(Exception):
    """Base of every hapticell error; the message is the command line's one line."""

class ScenarioError(HapticellError):
    """A scenario that cannot be read, checked or built: FILE:LINE: `KEY`: reason."""

class MeshError(HapticellError):
    """A mesh that cannot be read or voxelized."""

class SceneError(HapticellError):
    """A haptic scene that cannot be set up (a tool or device out of range)."""

class RunError(HapticellError):
    """A simulation or real-time run that failed."""

class Material:
    """A linear Kelvin-Voigt tissue: Lame pair (Pa), density (kg/m^3), viscosity (Pa s)."""

    def __init__(
        self,
        lambda_pa: float | None = None,
        mu_pa: float | None = None,
        *,
        young_pa: float | None = None,
        poisson: float | None = None,
        density_kg_m3: float = 1000.0,
        viscosity_pa_s: float = 0.0,
    ) -> None: ...
    @staticmethod
    def liver() -> Material: ...
    @property
    def lambda_pa(self) -> float: ...
    @property
    def mu_pa(self) -> float: ...
    @property
    def young_pa(self) -> float: ...
    @property
    def poisson(self) -> float: ...
    @property
    def density_kg_m3(self) -> float: ...
    @property
    def viscosity_pa_s(self) -> float: ...

class Model:
    """A cubic-cell model of an organ (the active cubes of a regular grid)."""

    @staticmethod
    def from_mesh(path: _Path, spacing_m: float, units: Literal["m", "cm", "mm"] = "m", scale: float = 1.0) -> Model: ...
    @staticmethod
    def box(min_m: _Vec3, max_m: _Vec3, spacing_m: float) -> Model: ...
    @staticmethod
    def phantom(spacing_m: float = 0.006) -> Model: ...
    @property
    def spacing_m(self) -> float: ...
    @property
    def node_count(self) -> int: ...
    @property
    def cell_count(self) -> int: ...
    @property
    def volume_m3(self) -> float: ...
    @property
    def node_positions_m(self) -> npt.NDArray[np.float64]:
        """(node_count, 3), m."""
    @property
    def cells(self) -> npt.NDArray[np.int64]:
        """(cell_count, 8) node indices."""
    @property
    def surface(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
        """(vertices_m (V, 3), triangles (T, 3))."""
    @property
    def bounds_m(self) -> tuple[list[float], list[float]]: ...

class HapticScene:
    """A tissue, a spherical tool and a device's limits, ticked from Python."""

    def __init__(
        self,
        model: Model,
        material: Material,
        tool_radius_m: float,
        *,
        support: Literal["bottom"] | tuple[_Vec3, _Vec3] | None = "bottom",
        device: str = "falcon",
        physics_period_ticks: int = 1,
        iterations: int = 25,
        tolerance: float = 1e-6,
        method: Literal["cg", "mgcg", "jacobi"] | None = None,
    ) -> None: ...
    def tick(self, tool_position_m: _Vec3, dt_s: float = 0.001) -> npt.NDArray[np.float64]:
        """The force to render, (3,), N."""
    def tick_path(self, positions_m: npt.NDArray[np.float64], dt_s: float = 0.001) -> npt.NDArray[np.float64]:
        """Forces (n, 3), N, for positions (n, 3), m."""
    def displacements(self) -> npt.NDArray[np.float64]:
        """(node_count, 3), m (a copy)."""
    def surface_positions(self) -> npt.NDArray[np.float64] | None:
        """The deformed embedded surface's vertices (V, 3), m."""
    def reset(self) -> None: ...
    @property
    def contact(self) -> bool: ...
    @property
    def raw_force_n(self) -> npt.NDArray[np.float64]: ...
    @property
    def indentation_m(self) -> float: ...
    @property
    def fault(self) -> str | None: ...
    @property
    def ticks(self) -> int: ...
    @property
    def node_count(self) -> int: ...
    @property
    def physics_period_ticks(self) -> int: ...

class Scenario:
    """A checked scenario (docs/scenario-format.md)."""

    @staticmethod
    def load(path: _Path) -> Scenario: ...
    @staticmethod
    def from_toml(text: str, name: str = "scenario", base_dir: _Path = ".") -> Scenario: ...
    @staticmethod
    def from_dict(data: Mapping[str, Any], name: str = "scenario", base_dir: _Path = ".") -> Scenario: ...
    @property
    def toml(self) -> str: ...
    def simulate(self, *, vtk: bool = True, plots: bool = True) -> SimulationResult: ...

class SimulationResult:
    """What `Scenario.simulate()` gave: arrays, the summary, and `write()`."""

    @property
    def summary(self) -> dict[str, Any]: ...
    @property
    def times_s(self) -> npt.NDArray[np.float64]: ...
    @property
    def probe_names(self) -> list[str]: ...
    @property
    def probe_displacements_m(self) -> npt.NDArray[np.float64]:
        """(probes, times, 3), m."""
    @property
    def reaction_n(self) -> npt.NDArray[np.float64] | None:
        """(times, 3), N."""
    @property
    def tool_times_s(self) -> npt.NDArray[np.float64] | None: ...
    @property
    def tool_position_m(self) -> npt.NDArray[np.float64] | None: ...
    @property
    def tool_force_n(self) -> npt.NDArray[np.float64] | None: ...
    @property
    def tool_contact(self) -> npt.NDArray[np.bool_] | None: ...
    @property
    def runs(self) -> list[tuple[float, SimulationResult]]: ...
    def write(self, out_dir: _Path, *, force: bool = False) -> list[str]: ...

def run(
    scenario: _Path,
    out_dir: _Path,
    *,
    device: str | None = None,
    rate_hz: float = 1000.0,
    duration_s: float | None = None,
    single_rate: bool = False,
    force: bool = False,
    args: Sequence[str] = (),
) -> dict[str, Any]:
    """The real-time loop of `hapticell run`; stats.json as a dict."""

def time_ticks(scene: HapticScene, positions_m: npt.NDArray[np.float64], dt_s: float = 0.001) -> npt.NDArray[np.float64]:
    """Seconds of each tick, timed in Rust, (n,)."""
