"""HapticScene: the tick from Python, its force, the displacements."""

import numpy as np
import pytest

import hapticell as hc

FALCON_MAX_N = 8.0


def press_path(n=400, z0=0.03, z1=0.016):
    z = np.linspace(z0, z1, n)
    return np.column_stack([np.full(n, 0.02), np.full(n, 0.02), z])


@pytest.fixture
def model():
    return hc.Model.box([0.0, 0.0, 0.0], [0.04, 0.04, 0.02], spacing_m=0.004)


def test_a_press_pushes_back_up_and_dents_the_top(model):
    scene = hc.HapticScene(model, hc.Material.liver(), tool_radius_m=0.005)
    forces = [scene.tick(p) for p in press_path()]
    f = np.array(forces)
    assert f.shape == (400, 3) and forces[0].shape == (3,)
    assert scene.contact and scene.fault is None
    # The tissue pushes the tool up, bounded by the device.
    assert f[-1, 2] > 0.05
    assert np.all(np.linalg.norm(f, axis=1) <= FALCON_MAX_N + 1e-9)
    u = scene.displacements()
    assert u.shape == (model.node_count, 3)
    x = model.node_positions_m
    top_centre = np.argmin(np.linalg.norm(x - [0.02, 0.02, 0.02], axis=1))
    assert u[top_centre, 2] < -1e-3
    # The fixed bottom layer does not move.
    assert np.all(u[x[:, 2] < 1e-9] == 0.0)
    assert scene.indentation_m > 1e-3
    assert scene.raw_force_n.shape == (3,)
    assert scene.ticks == 400 and scene.node_count == model.node_count


def test_tick_path_equals_ticks_one_by_one_and_reset_returns_to_rest(model):
    a = hc.HapticScene(model, hc.Material.liver(), 0.005)
    b = hc.HapticScene(model, hc.Material.liver(), 0.005)
    path = press_path(200)
    fa = np.array([a.tick(p) for p in path])
    fb = b.tick_path(path)
    np.testing.assert_array_equal(fa, fb)
    np.testing.assert_array_equal(a.displacements(), b.displacements())
    a.reset()
    assert a.ticks == 0 and not a.contact
    assert np.all(a.displacements() == 0.0)
    # After a reset the same path gives the same forces again.
    np.testing.assert_array_equal(a.tick_path(path), fb)


def test_the_two_rate_scene_follows_the_single_rate_force(model):
    single = hc.HapticScene(model, hc.Material.liver(), 0.005)
    two = hc.HapticScene(model, hc.Material.liver(), 0.005, physics_period_ticks=5)
    assert (single.physics_period_ticks, two.physics_period_ticks) == (1, 5)
    path = np.vstack([press_path(300), np.repeat(press_path(300)[-1:], 300, axis=0)])
    fs, ft = single.tick_path(path), two.tick_path(path)
    # Held at the end: the two-loop force settles on the single-rate one.
    assert ft[-1, 2] == pytest.approx(fs[-1, 2], rel=0.05)
    # Its physics relaxes by multigrid CG (as `hapticell run`'s), unless
    # told otherwise; both converge to the same force.
    cg = hc.HapticScene(model, hc.Material.liver(), 0.005, physics_period_ticks=5, method="cg")
    assert cg.tick_path(path)[-1, 2] == pytest.approx(ft[-1, 2], rel=0.02)
    with pytest.raises(ValueError, match="method"):
        hc.HapticScene(model, hc.Material.liver(), 0.005, method="gauss")


def test_supports_and_materials_change_the_answer(model):
    path = press_path(300)
    soft = hc.HapticScene(model, hc.Material(young_pa=900.0, poisson=0.45), 0.005)
    stiff = hc.HapticScene(model, hc.Material(young_pa=3600.0, poisson=0.45), 0.005)
    fs, fk = soft.tick_path(path)[-1, 2], stiff.tick_path(path)[-1, 2]
    assert fk > 1.5 * fs > 0
    boxed = hc.HapticScene(model, hc.Material.liver(), 0.005, support=((-1, -1, -0.001), (1, 1, 0.001)))
    bottom = hc.HapticScene(model, hc.Material.liver(), 0.005)
    np.testing.assert_array_equal(boxed.tick_path(path), bottom.tick_path(path))
    with pytest.raises(ValueError, match="support"):
        hc.HapticScene(model, hc.Material.liver(), 0.005, support="top")
    with pytest.raises(hc.SceneError, match="no node"):
        hc.HapticScene(model, hc.Material.liver(), 0.005, support=((5, 5, 5), (6, 6, 6)))


def test_bad_scene_settings_and_ticks_are_errors_not_crashes(model):
    with pytest.raises(hc.SceneError, match="device"):
        hc.HapticScene(model, hc.Material.liver(), 0.005, device="sigma7")
    with pytest.raises(hc.SceneError):
        hc.HapticScene(model, hc.Material.liver(), -0.005)
    with pytest.raises(hc.SceneError):
        hc.HapticScene(model, hc.Material.liver(), 0.005, physics_period_ticks=0)
    scene = hc.HapticScene(model, hc.Material.liver(), 0.005)
    with pytest.raises(ValueError, match="finite"):
        scene.tick([0.02, float("nan"), 0.02])
    with pytest.raises(ValueError, match="three"):
        scene.tick([0.02, 0.02])
    with pytest.raises(ValueError, match="dt_s"):
        scene.tick([0.02, 0.02, 0.03], dt_s=0.0)
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        scene.tick_path(np.zeros((4, 2)))
    # A numpy point and a tuple work as well as a list.
    assert scene.tick(np.array([0.02, 0.02, 0.03])).shape == (3,)
    assert scene.tick((0.02, 0.02, 0.03)).shape == (3,)


def test_the_phantom_surface_follows_the_press():
    model = hc.Model.phantom(spacing_m=0.012)
    scene = hc.HapticScene(model, hc.Material.liver(), tool_radius_m=0.01)
    rest, tris = model.surface
    np.testing.assert_allclose(scene.surface_positions(), rest, atol=1e-6)
    lo, hi = model.bounds_m
    top = model.node_positions_m[np.argmax(model.node_positions_m[:, 2])]
    path = np.column_stack(
        [np.full(300, top[0]), np.full(300, top[1]), np.linspace(top[2] + 0.02, top[2] + 0.002, 300)]
    )
    scene.tick_path(path)
    moved = np.linalg.norm(scene.surface_positions() - rest, axis=1)
    assert moved.max() > 1e-3
    box = hc.HapticScene(hc.Model.box([0, 0, 0], [0.04, 0.04, 0.02], 0.004), hc.Material.liver(), 0.005)
    assert box.surface_positions() is None


def test_time_ticks_times_every_tick_in_rust(model):
    scene = hc.HapticScene(model, hc.Material.liver(), 0.005)
    t = hc.time_ticks(scene, press_path(100))
    assert t.shape == (100,) and np.all(t > 0.0)
    assert scene.ticks == 100 and scene.contact
