"""The registry: names, parameter checking, and a user-registered pure-NumPy method end to end."""

from dataclasses import dataclass, field

import numpy as np
import pytest

import parallax
from parallax import HeightField, ParameterError, UnknownMethodError
from parallax.registry import _REGISTRY
from raster import Counters, Fragments


def test_builtins_are_listed():
    names = parallax.methods()
    assert names == sorted(names)
    assert {"offset", "layered", "exact"} <= set(names)


def test_unknown_name_lists_the_known_ones_and_suggests():
    with pytest.raises(UnknownMethodError) as info:
        parallax.get("layerd")
    msg = str(info.value)
    assert "did you mean 'layered'" in msg
    for name in ("offset", "layered", "exact"):
        assert name in msg
    assert isinstance(info.value, KeyError) and isinstance(info.value, ValueError)


def test_unknown_parameter_lists_the_valid_ones():
    with pytest.raises(ParameterError) as info:
        parallax.get("layered", max_layer=16)
    msg = str(info.value)
    assert "'max_layer'" in msg and "did you mean 'max_layers'" in msg
    for name in ("min_layers", "max_layers", "refine", "binary_steps"):
        assert name in msg


@pytest.mark.parametrize(
    "name, params, message",
    [
        ("layered", {"max_layers": "32"}, "must be an integer"),
        ("layered", {"max_layers": True}, "must be an integer"),
        ("layered", {"refine": "cubic"}, "choose one of"),
        ("layered", {"binary_steps": -1}, "must be >= 0"),
        ("layered", {"min_layers": 9, "max_layers": 8}, "must not exceed"),
        ("offset", {"limit": 1}, "must be true or false"),
        ("offset", {"scale_bias": "yes"}, "must be true or false"),
        ("exact", {"max_cells": 0}, "must be >= 1"),
        ("exact", {"max_cells": 1.5}, "must be an integer"),
    ],
)
def test_bad_values_are_rejected(name, params, message):
    with pytest.raises(ParameterError, match=message):
        parallax.get(name, **params)


def test_good_values_are_kept():
    m = parallax.get("layered", min_layers=np.int64(4), max_layers=12, refine="binary", binary_steps=3)
    assert (m.params.min_layers, m.params.max_layers, m.params.refine, m.params.binary_steps) == (4, 12, "binary", 3)
    assert parallax.get("offset", limit=np.bool_(False)).params.limit is False
    assert parallax.get("exact", max_cells=10).params.max_cells == 10


def test_taken_names_are_protected():
    with pytest.raises(ValueError, match="already registered"):

        @parallax.register("offset")
        class Impostor(parallax.ParallaxMethod):
            pass

    with pytest.raises(TypeError):
        parallax.register("not_a_method")(int)


@pytest.fixture
def numpy_method():
    """A user method written with NumPy only: the offset-limited formula with a gain."""

    @parallax.register("numpy_offset")
    class NumpyOffset(parallax.ParallaxMethod):
        @dataclass(frozen=True)
        class Params:
            gain: float = field(default=1.0, metadata={"gt": 0.0})

        def record_capacity(self, heightfield):
            return 1

        def run(self, prepared, heightfield, rays, num_threads):
            view = rays.view.astype(np.float64)
            view = view / np.linalg.norm(view, axis=1, keepdims=True)
            h = heightfield.sample(rays.uv0)
            t = self.params.gain * (1.0 - h) * heightfield.depth
            rays.uv[...] = rays.uv0 + t[:, None] * view[:, :2]
            rays.w[...] = h
            rays.t[...] = t
            rays.hit[...] = 1
            rays.iterations[...] = 1
            rays.height_fetches[...] = 1
            if rays.path is not None:
                rays.path[:, 0, :2] = rays.uv
                rays.path[:, 0, 2] = h
                rays.path_len[...] = 1

    yield NumpyOffset
    del _REGISTRY["numpy_offset"]


def test_user_method_through_trace_and_resolve(numpy_method):
    assert "numpy_offset" in parallax.methods()
    with pytest.raises(ParameterError, match="must be > 0"):
        parallax.get("numpy_offset", gain=0.0)
    m = parallax.get("numpy_offset", gain=2.0)
    assert repr(m) == "NumpyOffset('numpy_offset', gain=2.0)"
    hf = HeightField(np.full((4, 4), 0.5), 0.1)
    view = np.array([[0.6, 0.0, -0.8], [0.0, 0.6, -0.8], [0.0, 0.0, -1.0]])
    uv0 = np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]])
    r = m.trace(hf, uv0, view, record=True)
    np.testing.assert_allclose(r.uv, uv0 + 0.1 * view[:, :2], atol=1e-15)
    assert r.path[0].shape == (1, 3)
    # The same rays as fragments of a 2x2 frame (pixels 0, 1 and 3), float32, with counters.
    frags = Fragments(
        width=2,
        height=2,
        pixel=np.array([0, 1, 3], dtype=np.int32),
        depth=np.full(3, 0.5, dtype=np.float32),
        uv=uv0.astype(np.float32),
        view=view.astype(np.float32),
    )
    counters = Counters(2, 2)
    w, hit = m.resolve(frags, hf, counters=counters)
    np.testing.assert_allclose(frags.uv, uv0 + 0.1 * view[:, :2], atol=1e-6)
    assert frags.uv.dtype == np.float32 and hit.all()
    np.testing.assert_array_equal(counters["parallax/iterations"], [[1, 1], [0, 1]])
    np.testing.assert_array_equal(counters["parallax/height_fetches"], [[1, 1], [0, 1]])
    # A subset (one object's fragments) leaves the others alone.
    before = frags.uv.copy()
    m.resolve(frags, hf.with_depth(0.2), select=np.array([0]))
    np.testing.assert_array_equal(frags.uv[1:], before[1:])
    np.testing.assert_allclose(frags.uv[0], before[0] + 2.0 * 0.5 * 0.2 * view[0, :2], atol=1e-6)


def test_builtins_resolve_fragments_with_counters():
    hf = HeightField(np.full((8, 8), 0.5), 0.1)
    for name in ("offset", "layered", "exact"):
        frags = Fragments(
            width=3,
            height=1,
            pixel=np.array([0, 1, 2], dtype=np.int32),
            depth=np.zeros(3, dtype=np.float32),
            uv=np.array([[0.1, 0.1], [0.5, 0.5], [0.9, 0.2]], dtype=np.float32),
            view=np.array([[0.6, 0, -0.8], [0, 0, -1], [0.5, 0.5, 0.7]], dtype=np.float32),
        )
        counters = Counters(3, 1)
        w, hit = parallax.get(name).resolve(frags, hf, counters=counters)
        assert list(hit) == [True, True, False], name
        assert counters["parallax/misses"].tolist() == [[0, 0, 1]], name
        assert counters["parallax/iterations"][0, :2].min() >= 1, name
