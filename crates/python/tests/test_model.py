"""Material and Model: constants, shapes, units, errors."""

import numpy as np
import pytest

import hapticell as hc
from conftest import shared_data


def test_material_from_lame_and_from_young_poisson_agree():
    a = hc.Material(young_pa=1800.0, poisson=0.45, density_kg_m3=1000.0, viscosity_pa_s=100.0)
    b = hc.Material(a.lambda_pa, a.mu_pa, density_kg_m3=1000.0, viscosity_pa_s=100.0)
    assert b.young_pa == pytest.approx(1800.0)
    assert b.poisson == pytest.approx(0.45)
    assert a.density_kg_m3 == 1000.0 and a.viscosity_pa_s == 100.0
    liver = hc.Material.liver()
    assert liver.young_pa == pytest.approx(1800.0) and liver.viscosity_pa_s == 100.0
    assert "lambda_pa" in repr(liver)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"young_pa": 1800.0, "poisson": 0.5},
        {"young_pa": -1.0, "poisson": 0.3},
        {"lambda_pa": 1.0},
        {"lambda_pa": 1.0, "mu_pa": 1.0, "young_pa": 1.0, "poisson": 0.3},
        {"lambda_pa": 1.0, "mu_pa": 1.0, "viscosity_pa_s": -1.0},
        {"lambda_pa": float("nan"), "mu_pa": 1.0},
    ],
)
def test_an_unstable_or_incomplete_material_is_a_value_error(kwargs):
    with pytest.raises(ValueError):
        hc.Material(**kwargs)


def test_a_box_model_has_its_nodes_cubes_and_surface():
    m = hc.Model.box([0.0, 0.0, 0.0], [0.04, 0.02, 0.01], spacing_m=0.005)
    assert (m.node_count, m.cell_count) == (9 * 5 * 3, 8 * 4 * 2)
    assert m.spacing_m == 0.005
    assert m.volume_m3 == pytest.approx(0.04 * 0.02 * 0.01)
    x = m.node_positions_m
    assert x.shape == (m.node_count, 3) and x.dtype == np.float64
    lo, hi = m.bounds_m
    np.testing.assert_allclose(lo, [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(hi, [0.04, 0.02, 0.01], atol=1e-12)
    cells = m.cells
    assert cells.shape == (m.cell_count, 8)
    # Each cube's corners are one spacing apart along each axis.
    span = x[cells].max(axis=1) - x[cells].min(axis=1)
    np.testing.assert_allclose(span, 0.005, atol=1e-12)
    verts, tris = m.surface
    # 2 triangles per boundary face: 2 (8x4 + 8x2 + 4x2) faces.
    assert tris.shape == (2 * 2 * (32 + 16 + 8), 3)
    assert verts.shape[1] == 3 and tris.max() < len(verts)
    # Outward normals: the enclosed volume (divergence theorem) is positive.
    a, b, c = (verts[tris[:, i]] for i in range(3))
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    assert vol == pytest.approx(m.volume_m3, rel=1e-9)
    assert "Model(" in repr(m)


def test_a_box_that_is_not_whole_spacings_or_a_bad_spacing_is_refused():
    with pytest.raises(ValueError, match="whole number of spacings"):
        hc.Model.box([0, 0, 0], [0.043, 0.04, 0.02], spacing_m=0.005)
    with pytest.raises(ValueError, match="spacing_m"):
        hc.Model.box([0, 0, 0], [0.04, 0.04, 0.02], spacing_m=0.0)
    with pytest.raises(ValueError, match="three numbers"):
        hc.Model.box([0, 0], [0.04, 0.04, 0.02], spacing_m=0.005)
    with pytest.raises(hc.MeshError, match="memory|GB|spacing"):
        hc.Model.box([0, 0, 0], [10.0, 10.0, 10.0], spacing_m=1e-4)


def test_the_phantom_is_a_liver_sized_model_with_an_embedded_surface():
    m = hc.Model.phantom(spacing_m=0.01)
    lo, hi = m.bounds_m
    extent = np.subtract(hi, lo)
    assert np.all(extent > [0.15, 0.10, 0.05]) and np.all(extent < [0.25, 0.20, 0.12])
    verts, tris = m.surface
    assert len(verts) > 100 and tris.shape[1] == 3
    # The embedded surface lies within a spacing or two of the cubes.
    assert np.all(verts.min(axis=0) > np.subtract(lo, 0.02))


def test_a_mesh_file_is_voxelized_in_its_units():
    path = shared_data("liver.msh")
    m = hc.Model.from_mesh(str(path), spacing_m=0.004, units="cm")
    lo, hi = m.bounds_m
    # The liver is about 6.5 cm across in cm units: metres after --units cm.
    assert 0.04 < max(np.subtract(hi, lo)) < 0.12
    assert m.node_count > 500
    with pytest.raises(ValueError, match="units"):
        hc.Model.from_mesh(str(path), spacing_m=0.004, units="inch")


def test_a_missing_or_bad_mesh_is_a_mesh_error(tmp_path):
    with pytest.raises(hc.MeshError, match="nope.msh"):
        hc.Model.from_mesh(str(tmp_path / "nope.msh"), spacing_m=0.01)
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nf 1 2 3\n")
    with pytest.raises(hc.MeshError):
        hc.Model.from_mesh(str(bad), spacing_m=0.01)
    assert issubclass(hc.MeshError, hc.HapticellError)
