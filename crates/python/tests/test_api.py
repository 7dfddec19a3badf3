"""The package's surface: every public name documented and typed."""

import ast
import pathlib

import hapticell as hc

STUB = pathlib.Path(hc.__file__).with_name("_native.pyi")


def stub_names():
    tree = ast.parse(STUB.read_text())
    names = {}
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            names[node.name] = {
                n.name for n in node.body if isinstance(n, ast.FunctionDef) and not n.name.startswith("_")
            }
        elif isinstance(node, ast.FunctionDef):
            names[node.name] = set()
    return names


def test_every_public_name_is_in_the_stub_and_documented():
    stubs = stub_names()
    public = [n for n in hc.__all__ if not n.startswith("__")]
    assert set(public) == set(stubs), "the stub and the package list different names"
    for name in public:
        obj = getattr(hc, name)
        assert obj.__doc__ and obj.__doc__.strip(), f"{name} has no docstring"
        if isinstance(obj, type) and not issubclass(obj, Exception):
            members = {m for m in dir(obj) if not m.startswith("_")}
            assert members == stubs[name], f"{name}: stub {sorted(stubs[name])} vs {sorted(members)}"
            for m in members:
                assert getattr(obj, m).__doc__, f"{name}.{m} has no docstring"


def test_errors_form_one_hierarchy():
    for e in (hc.ScenarioError, hc.MeshError, hc.SceneError, hc.RunError):
        assert issubclass(e, hc.HapticellError) and issubclass(e, Exception)
    assert hc.__version__.count(".") == 2
