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
