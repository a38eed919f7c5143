"""``raster._scatter.count_nonfinite``: the finiteness test of fragment buffers."""

import numpy as np
import pytest

from raster._scatter import count_nonfinite


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("threads", [1, 2, 3])
def test_counts_every_nan_and_infinity_and_nothing_else(dtype, threads):
    rng = np.random.default_rng(1)
    values = rng.normal(size=300_001).astype(dtype) * 1e3
    info = np.finfo(dtype)
    # Finite extremes that share bits with the special values: the largest finite, the smallest
    # subnormal, negative zero.
    values[:4] = [info.max, -info.max, info.smallest_subnormal, -0.0]
    bad = [7, 65535, 65536, 131072, 300_000]  # across the chunk boundaries, and the last value
    values[bad] = [np.nan, np.inf, -np.inf, -np.nan, np.inf]
    assert count_nonfinite(values, threads) == 5
    values[bad] = 1.0
    assert count_nonfinite(values, threads) == 0
    assert count_nonfinite(values[:0], threads) == 0


def test_a_nan_payload_counts_too():
    bits = np.array([0x7F800001, 0xFFC00000, 0x7F7FFFFF, 0x00000001], dtype=np.uint32)  # NaN, NaN, max, tiny
    assert count_nonfinite(bits.view(np.float32), 1) == 2


# -- Fragments.finite: the rasterizer counts what it writes ----------------------------------------
def _plane_fragments(uv_factor):
    from raster import Camera, Mesh, rasterize

    mesh = Mesh.plane(size=1.0, subdivisions=3)
    mesh.uvs = mesh.uvs * uv_factor
    camera = Camera(eye=(0.0, -1.2, 1.0), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0), fov_y=45.0, aspect=1.5)
    return rasterize(mesh, camera, 96, 64, attributes=("uv", "view"), num_threads=2)


def test_rasterized_uv_and_view_are_marked_finite():
    fr = _plane_fragments(1.0)
    assert fr.count > 1000
    assert fr.finite == {"uv", "view"}
    assert np.isfinite(fr.uv).all() and np.isfinite(fr.view).all()
    assert fr.subset(np.arange(10)).finite == {"uv", "view"}


def test_a_uv_beyond_float32_is_not_marked_and_resolve_checks_it():
    import parallax

    fr = _plane_fragments(1e39)  # finite float64 vertex uvs, infinite once in float32
    assert not np.isfinite(fr.uv).all()  # found independently: some fragments' uv overflowed
    assert fr.finite == frozenset()
    hf = parallax.HeightField(np.linspace(0.0, 1.0, 64).reshape(8, 8), 0.05)
    with pytest.raises(ValueError, match="uv holds NaN or infinite values"):
        parallax.get("offset").resolve(fr, hf, finite=fr.finite)


def test_resolve_skips_only_the_checks_it_is_told_to_and_drops_uv_after_writing():
    import parallax

    fr = _plane_fragments(1.0)
    hf = parallax.HeightField(np.linspace(0.0, 1.0, 64).reshape(8, 8), 0.05)
    parallax.get("offset").resolve(fr, hf, finite=fr.finite)
    assert fr.finite == {"view"}  # the hits replaced the rasterizer's uv
    fr.view[3, 2] = np.nan  # a later edit the caller does not vouch for
    with pytest.raises(ValueError, match="view holds NaN"):
        parallax.get("offset").resolve(fr, hf)
