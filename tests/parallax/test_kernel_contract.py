"""The one entry contract of the Cython kernels (``parallax/methods/_ray_common.pxd``).

Every kernel takes ``(rays, heightfield, *, options..., num_threads)``: the call's ``RayBuffers``
and height field, checked by one shared function (``kernel_rays``), and its own options by keyword
only.  A buffer of the wrong length, dtype, layout or writability is refused before any loop runs,
with a ``ValueError`` that names the kernel and the array; the same rays give the same answers
through a duck-typed height field and through a ``HeightField``.
"""

import re
from types import SimpleNamespace

import numpy as np
import pytest

import parallax
from parallax import HeightField, RayBuffers
from parallax.methods._distance_trace import distance_trace
from parallax.methods._exact import exact_kernel
from parallax.methods._layered import layered_kernel
from parallax.methods._offset import offset_kernel

#: method -> the kernel its run() calls, as the errors name it.
KERNELS = {"offset": "offset_kernel", "layered": "layered_kernel", "exact": "exact_kernel",
           "donnelly": "distance_trace", "refined": "distance_trace"}
PARAMS = {"donnelly": {"map_size": [16, 16, 4]}, "refined": {"map_size": [16, 16, 4]}}
N = 40


@pytest.fixture(scope="module")
def field():
    rng = np.random.default_rng(5)
    return HeightField(rng.uniform(0.0, 1.0, (16, 16)), 0.06, name="contract")


def make_rays(dtype=np.float64, n=N, record=0):
    rng = np.random.default_rng(7)
    uv0 = rng.uniform(0.0, 1.0, (n, 2)).astype(dtype)
    view = np.column_stack([rng.normal(size=(n, 2)), -rng.uniform(0.2, 1.0, n)]).astype(dtype)
    return RayBuffers.allocate(uv0, view, record)


def run(name, field, rays):
    m = parallax.get(name, **PARAMS.get(name, {}))
    m.run(m.prepared(field), field, rays, 2)


def refused(name, field, rays, *words, error=ValueError):
    with pytest.raises(error) as info:
        run(name, field, rays)
    message = str(info.value)
    assert message.startswith(KERNELS[name] + ":"), message
    for word in words:
        assert word in message, message
    return message


@pytest.mark.parametrize("name", list(KERNELS))
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_the_contract_accepts_both_float_types_and_recording(name, field, dtype):
    rays = make_rays(dtype, record=8)
    run(name, field, rays)
    assert rays.hit.any() and (rays.iterations > 0).all()
    assert (rays.path_len > 0).all()


@pytest.mark.parametrize("name", list(KERNELS))
def test_mismatched_lengths_are_refused_naming_the_array(name, field):
    rays = make_rays()
    rays.w = np.empty(N - 1)
    refused(name, field, rays, "w must have shape", f"({N},)")
    rays = make_rays()
    rays.view = np.empty((N + 1, 3))
    refused(name, field, rays, "view must have shape", f"({N}, 3)")
    rays = make_rays()
    rays.uv = np.empty((N, 3))
    refused(name, field, rays, "uv must have shape", f"({N}, 2)")
    rays = make_rays()
    rays.map_fetches = np.zeros(N - 2, dtype=np.int32)
    refused(name, field, rays, "map_fetches")


@pytest.mark.parametrize("name", list(KERNELS))
def test_wrong_dtypes_are_refused_naming_the_array(name, field):
    rays = make_rays(np.float32)
    rays.t = np.empty(N, dtype=np.float64)  # float64 among float32 arrays
    refused(name, field, rays, "t must be float32")
    rays = make_rays()
    rays.hit = np.empty(N, dtype=bool)
    refused(name, field, rays, "hit must be uint8", "bool")
    rays = make_rays()
    rays.iterations = np.zeros(N, dtype=np.int64)
    refused(name, field, rays, "iterations must be int32")
    rays = make_rays()
    rays.uv0 = rays.uv0.astype(np.float16)
    refused(name, field, rays, "uv0 must be float32 or float64")
    rays = make_rays()
    rays.view = rays.view.astype(">f8")  # float64, but not in native byte order
    refused(name, field, rays, "view must be float64", "native byte order")


@pytest.mark.parametrize("name", list(KERNELS))
def test_layout_and_writability_are_checked(name, field):
    rays = make_rays()
    rays.view = np.asfortranarray(rays.view)
    refused(name, field, rays, "view must be C-contiguous")
    rays = make_rays()
    rays.uv.flags.writeable = False
    refused(name, field, rays, "uv is an output and must be writable")
    rays = make_rays()
    rays.uv0.flags.writeable = False  # an input may be read-only
    run(name, field, rays)
    rays = make_rays()
    rays.w = [0.0] * N
    refused(name, field, rays, "w must be a NumPy array", error=TypeError)


@pytest.mark.parametrize("name", list(KERNELS))
def test_recording_buffers_come_together_and_match_the_rays(name, field):
    rays = make_rays(record=4)
    rays.path_len = None
    refused(name, field, rays, "path and path_len go together")
    rays = make_rays(record=4)
    rays.path = np.zeros((N, 4, 2))
    refused(name, field, rays, "path must have shape", f"({N}, K, 3)")
    rays = make_rays(record=4)
    rays.path_len = np.zeros(N + 1, dtype=np.int32)
    refused(name, field, rays, "path_len must have shape")


def test_the_height_field_is_checked_too(field):
    rays = make_rays()
    options = dict(limit=True, scale_bias=False, num_threads=1)
    for hf, words in (
        (SimpleNamespace(heights=field.heights.astype(np.float64), addressing="repeat", depth=0.06),
         "heightfield.heights must be float32"),
        (SimpleNamespace(heights=field.heights, addressing="mirror", depth=0.06), "addressing must be"),
        (SimpleNamespace(heights=field.heights, addressing="repeat", depth=0.0), "depth must be positive"),
        (SimpleNamespace(heights=np.zeros((0, 4), np.float32), addressing="repeat", depth=0.06), "the height map must have 1 to 2^31 - 1 texels"),
    ):
        with pytest.raises(ValueError, match=re.escape("offset_kernel: " + words)):
            offset_kernel(rays, hf, **options)
    with pytest.raises(ValueError, match="offset_kernel: num_threads must be >= 1"):
        offset_kernel(rays, field, limit=True, scale_bias=False, num_threads=0)
    with pytest.raises(TypeError, match="offset_kernel: rays must be a RayBuffers"):
        offset_kernel(SimpleNamespace(uv0=rays.uv0), field, **options)


def test_a_duck_typed_height_field_gives_the_same_answers(field):
    duck = SimpleNamespace(heights=field.heights, addressing=field.addressing, depth=field.depth)
    a, b = make_rays(), make_rays()
    offset_kernel(a, field, limit=False, scale_bias=True, num_threads=2)
    offset_kernel(b, duck, limit=False, scale_bias=True, num_threads=2)
    for f in ("uv", "w", "t", "hit", "iterations", "height_fetches"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def test_options_are_keyword_only_and_required(field):
    rays = make_rays()
    with pytest.raises(TypeError):
        offset_kernel(rays, field, True, False, 1)  # two bools by position: refused
    with pytest.raises(TypeError):
        offset_kernel(rays, field, limit=True, num_threads=1)  # scale_bias missing
    with pytest.raises(TypeError):
        layered_kernel(rays, field, 8, 32, 1, 5, 1)
    with pytest.raises(TypeError):
        exact_kernel(rays, field, hmin=0.0, hmax=1.0, num_threads=1)
    with pytest.raises(TypeError):
        distance_trace(rays, field, num_threads=1)


def test_an_empty_batch_runs_nothing(field):
    for dtype in (np.float32, np.float64):
        rays = make_rays(dtype, n=0, record=3)
        for name in KERNELS:
            run(name, field, rays)
