"""fabricfit.scenes: the one owner of scene validation, widths, force vector and dictionary form."""

import jax
import numpy as np
import pytest

import fabricfit as ff
from fabricfit.scenes import BASES, check_scene, normalise_scene, scene_from_dict

SCENES = [
    ff.HalfPlane(),
    ff.HalfPlane(force=2.0, angle=-0.4, load_width=0.5, sensor_width=0.1),
    ff.Layer(thickness=3.0, base="frictionless", force=0.5, angle=0.3, sensor_width=1.0),
    ff.Layer(),
]


@pytest.mark.parametrize("scene", SCENES, ids=lambda s: s.kind)
def test_dictionary_round_trip_and_pytree_round_trip(scene):
    d = scene.to_dict()
    assert d["type"] == scene.kind and all(v is None or isinstance(v, (float, str)) for k, v in d.items())
    back = scene_from_dict(d)
    assert back == normalise_scene(scene) and back.to_dict() == d
    leaves, tree = jax.tree_util.tree_flatten(scene)
    assert jax.tree_util.tree_unflatten(tree, leaves) == scene


def test_force_vector_widths_and_depth_limit():
    s = ff.HalfPlane(force=2.0, angle=np.pi / 6, sensor_width=0.2)
    fx, fy = s.force_vector()
    np.testing.assert_allclose([fx, fy], [1.0, np.sqrt(3.0)], rtol=1e-15)
    assert s.widths == (0.2,) and ff.HalfPlane(load_width=0.1, sensor_width=0.2).widths == (0.1, 0.2)
    assert np.isinf(s.depth_limit) and ff.Layer(thickness=2.5).depth_limit == 2.5
    assert list(BASES) == ["no-slip", "frictionless"] and ff.Layer().base == "no-slip"
    assert isinstance(ff.Layer(base="frictionless").base.named, ff.scenes.Frictionless)


def test_a_base_is_a_traced_value():
    """Layers (and boxes) on different bases have one tree structure, so one compiled program serves both; the
    base's index is the leaf, and the base still answers by name, equality and advice."""
    a, b = ff.Layer(thickness=3.0), ff.Layer(thickness=3.0, base="frictionless")
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    assert ff.Box(width=4.0, thickness=1.0).base == ff.scenes.NoSlip() == ff.Layer().base
    assert b.base == "frictionless" and b.base != "no-slip" and str(b.base) == "frictionless"
    assert b.undetermined_advice() == ff.scenes.Frictionless.advice and b.to_dict()["base"] == "frictionless"
    calls = []

    @jax.jit
    def traced(scene):
        calls.append(1)
        return scene.base.select([jax.numpy.asarray(1.0), jax.numpy.asarray(2.0)])

    assert float(traced(a)) == 1.0 and float(traced(b)) == 2.0 and len(calls) == 1


@pytest.mark.parametrize("width", [0.0, -1.0])
@pytest.mark.parametrize("name", ["load_width", "sensor_width"])
def test_one_width_rule_everywhere(name, width):
    """A width of 0 or below is refused alike by an eager response, a sidecar and Profiles (None is a point)."""
    scene = ff.HalfPlane(**{name: width})
    with pytest.raises(ValueError, match=rf"scene\.{name} must be > 0 \(use None for a point\)"):
        ff.sigma_yy(ff.Fabric.isotropic(), scene, np.zeros(3), np.ones(1))
    with pytest.raises(ValueError, match=rf"^sidecar: scene: {name} must be > 0"):
        scene_from_dict({"type": "halfplane", name: width}, "sidecar: scene")
    with pytest.raises(ValueError, match=rf"{name} must be > 0"):
        ff.Profiles.from_arrays(1.0, np.arange(3.0), np.ones(3), scene=scene)


@pytest.mark.parametrize(
    "d, match",
    [
        ({"type": "plane"}, "unknown type 'plane'"),
        ({"type": "halfplane", "thickness": 2.0}, "a halfplane has no thickness"),
        ({"type": "halfplane", "forse": 1.0}, "unknown key 'forse'"),
        ({"type": "layer", "base": "no-slip"}, "a layer needs 'thickness'"),
        ({"type": "layer", "thickness": 1.0}, "a layer needs 'base'"),
        ({"type": "layer", "thickness": 1.0, "base": "glue"}, "unknown base 'glue'"),
        ({"type": "layer", "thickness": 0.0, "base": "no-slip"}, "thickness must be > 0"),
        ({"type": "halfplane", "angle": 1.6}, r"angle must lie in \(-pi/2, pi/2\)"),
        ({"type": "halfplane", "force": "1"}, "force must be a number"),
        ({"type": "halfplane", "force": float("nan")}, "force must be finite"),
        ([1, 2], "must be an object"),
    ],
)
def test_scene_from_dict_errors(d, match):
    with pytest.raises(ValueError, match=match):
        scene_from_dict(d, "where")


def test_check_scene():
    with pytest.raises(TypeError, match="fabricfit.HalfPlane, fabricfit.Layer or fabricfit.Box"):
        check_scene("layer")
    with pytest.raises(ValueError, match=r"scene\.thickness must be > 0"):
        check_scene(ff.Layer(thickness=-1.0))
    with pytest.raises(ValueError, match=r"scene\.force must be finite"):
        check_scene(ff.HalfPlane(force=np.inf))
    assert check_scene(ff.Layer(thickness=2.0)) == ff.Layer(thickness=2.0)
    with pytest.raises(ValueError, match="unknown base"):
        ff.Layer(base="sticky")


def test_batched_scene_has_no_dictionary():
    with pytest.raises(ValueError, match="force must be a scalar"):
        ff.HalfPlane(force=np.ones(2)).to_dict()


def test_named_fields_take_their_registry_on_the_command_line():
    """A scene's ``choices`` (field -> registry) make the flag's choices: --base lists every registered base, and
    on the command line a named field defaults to the field's own value."""
    import argparse

    from fabricfit.cli import add_scene_arguments
    from fabricfit.cli.commands import scene_from_flags
    from fabricfit.scenes import BASES

    parser = argparse.ArgumentParser()
    add_scene_arguments(parser)
    base = next(a for a in parser._actions if a.dest == "base")
    assert list(base.choices) == list(BASES)
    thickness = next(a for a in parser._actions if a.dest == "thickness")
    assert thickness.type is float
    assert scene_from_flags("layer", {"thickness": 2.0}) == ff.Layer(thickness=2.0, base="no-slip")
    with pytest.raises(ValueError, match="--scene box needs --width"):
        scene_from_flags("box", {"thickness": 2.0})


def test_python_dash_m_fabricfit_runs_the_command_line():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "fabricfit", "--help"], capture_output=True, text=True, check=False)
    assert out.returncode == 0 and "fit" in out.stdout


def test_a_concrete_fabric_closed_over_by_a_jitted_function_is_checked_not_converted():
    """jit(lambda t: sigma_yy(f, Layer(thickness=t), ...)) with f concrete raised TracerArrayConversionError in
    the eager admissibility check; it is checked at trace time instead."""
    import jax

    f = ff.Fabric.with_ratio(0.3, kb1=0.15, kb3=-0.12)
    x, d = np.linspace(-1, 1, 5), np.array([0.5])
    got = jax.jit(lambda t: ff.sigma_yy(f, ff.Layer(thickness=t), x, d, n_k=64, tail=30.0))(1.5)
    np.testing.assert_allclose(got, ff.sigma_yy(f, ff.Layer(thickness=1.5), x, d, n_k=64, tail=30.0), rtol=1e-12)
    got = jax.jit(lambda a: ff.sigma_yy(f, ff.HalfPlane(angle=a), x, d))(0.1)
    np.testing.assert_allclose(got, ff.sigma_yy(f, ff.HalfPlane(angle=0.1), x, d), rtol=1e-12)


def test_a_leaf_that_is_not_a_number_is_one_line():
    """A string, a bool or None (where the field is not an optional width) is refused by name before any arithmetic
    (a string converted by numpy's float rule would pass the leaf rules and fail later in a ufunc)."""
    f = ff.Fabric.isotropic()
    for scene, name in ((ff.Layer(thickness=10.0, surface="0.3"), "surface"), (ff.Layer(thickness="10"), "thickness"),
                        (ff.Layer(thickness=10.0, surface=None), "surface"), (ff.HalfPlane(force=True), "force"),
                        (ff.Box(width=3.0, load_x=None), "load_x")):  # fmt: skip
        with pytest.raises(ValueError, match=f"scene.{name} must be a number, got") as exc:
            ff.sigma_yy(f, scene, np.array([0.0, 1.0]), np.array([1.0]))
        assert "\n" not in str(exc.value)
    assert np.all(np.isfinite(ff.sigma_yy(f, ff.Layer(thickness=10.0, sensor_width=None), np.array([0.5]), 1.0)))
