"""``ParallaxMethod.resolve``'s buffers: hits written over the fragments' uv (``uv_in_place``) and
unzeroed counts without counters (``counts_assigned``) give the answers of separate, zeroed
buffers, for every thread count and for selections."""

import numpy as np
import pytest

import parallax
from parallax import HeightField
from parallax.method import RayBuffers
from raster import Counters, Fragments

ALL = ("offset", "layered", "exact", "donnelly", "refined", "cone", "relaxed_cone")
IN_PLACE = [name for name in ALL if parallax.get(name).uv_in_place]


def rough_field():
    rng = np.random.default_rng(3)
    from scipy.ndimage import gaussian_filter

    h = gaussian_filter(rng.random((32, 32)), 2.0, mode="wrap")
    return HeightField((h - h.min()) / (h.max() - h.min()), 0.08)


def fragments(n=3000, seed=2):
    rng = np.random.default_rng(seed)
    tilt, phi = rng.uniform(0, 1.4, n), rng.uniform(0, 2 * np.pi, n)
    view = np.column_stack([np.sin(tilt) * np.cos(phi), np.sin(tilt) * np.sin(phi), -np.cos(tilt)])
    view[:10, 2] = 0.3  # rays that do not descend: the convention's answer
    uv = rng.uniform(-1, 2, (n, 2))
    uv[10:20] = -0.0
    return Fragments(width=64, height=(n + 63) // 64, pixel=np.arange(n, dtype=np.int32),
                     uv=uv.astype(np.float32), view=view.astype(np.float32))


def test_every_built_in_kernel_resolves_in_place():
    assert set(IN_PLACE) == set(ALL)


@pytest.mark.parametrize("name", IN_PLACE)
@pytest.mark.parametrize("threads", [1, 2])
def test_resolving_in_place_matches_separate_buffers(name, threads):
    method, hf, fr = parallax.get(name), rough_field(), fragments()
    uv0 = fr.uv.copy()
    # The reference: the kernel on separate, zeroed output buffers.
    ref = RayBuffers.allocate(uv0.copy(), fr.view.copy())
    method.run(method.prepared(hf), hf, ref, threads)
    assert not np.array_equal(ref.uv, uv0)  # the rays did move

    buffer = fr.uv
    counters = Counters(fr.width, fr.height)
    w, hit = method.resolve(fr, hf, counters=counters, num_threads=threads)
    assert fr.uv is buffer  # written over, not replaced
    assert fr.uv.tobytes() == ref.uv.tobytes()  # bit for bit (the -0.0 entries too)
    assert w.tobytes() == ref.w.tobytes() and np.array_equal(hit, ref.hit.astype(bool))
    assert np.array_equal(counters["parallax/iterations"].reshape(-1)[: len(uv0)], ref.iterations)
    assert np.array_equal(counters["parallax/height_fetches"].reshape(-1)[: len(uv0)], ref.height_fetches)

    fr.uv[...] = uv0  # again, counting nothing: the counts are not zeroed and not read
    w2, hit2 = method.resolve(fr, hf, counters=None, num_threads=threads)
    assert fr.uv.tobytes() == ref.uv.tobytes() and w2.tobytes() == ref.w.tobytes()
    assert np.array_equal(hit2, hit)


# refined chooses its direction bins from the rays it is given (the most populous, at most
# max_bins): a third of these rays, spread over the whole hemisphere, keep other bins than all of
# them, so their answers may differ (both correct); the selection's copy is tested on the others.
@pytest.mark.parametrize("name", [n for n in IN_PLACE if n != "refined"])
def test_a_selection_is_resolved_through_a_copy(name):
    method, hf, fr = parallax.get(name), rough_field(), fragments()
    uv0 = fr.uv.copy()
    whole = fragments()
    method.resolve(whole, hf, num_threads=2)
    select = np.arange(0, fr.count, 3)
    w, hit = method.resolve(fr, hf, num_threads=2, select=select)
    assert len(w) == len(select)
    assert fr.uv[select].tobytes() == whole.uv[select].tobytes()
    rest = np.setdiff1d(np.arange(fr.count), select)
    assert fr.uv[rest].tobytes() == uv0[rest].tobytes()  # untouched


def test_non_contiguous_uv_is_resolved_through_a_copy():
    method, hf, fr = parallax.get("offset"), rough_field(), fragments()
    whole = fragments()
    method.resolve(whole, hf)
    wide = np.zeros((fr.count, 4), dtype=np.float32)
    wide[:, :2] = fr.uv
    fr.uv = wide[:, :2]  # a strided view: the kernel gets a contiguous copy, the hits come back
    method.resolve(fr, hf)
    assert np.array_equal(wide[:, :2], whole.uv)


def test_a_non_finite_uv_is_refused_before_any_write():
    method, hf, fr = parallax.get("offset"), rough_field(), fragments()
    fr.uv[1234, 1] = np.nan
    before = fr.uv.copy()
    with pytest.raises(ValueError, match="fragment 1234"):
        method.resolve(fr, hf, num_threads=2)
    assert fr.uv.tobytes() == before.tobytes()


def test_offset_leaves_the_unread_outputs_alone_and_writes_the_rest_as_always():
    method, hf, fr = parallax.get("offset"), rough_field(), fragments()
    ref = RayBuffers.allocate(fr.uv.copy(), fr.view.copy())
    method.run(None, hf, ref, 2)
    assert (ref.iterations == 1).all() and (ref.height_fetches == 1).all() and ref.t.any()
    rays = RayBuffers.allocate(fr.uv.copy(), fr.view.copy())
    rays.t[...] = -7.0
    rays.iterations[...] = -7
    rays.height_fetches[...] = -7
    rays.unread = frozenset({"t", "iterations", "height_fetches", "map_fetches"})
    method.run(None, hf, rays, 2)
    assert (rays.t == -7.0).all() and (rays.iterations == -7).all() and (rays.height_fetches == -7).all()
    for name in ("uv", "w", "hit"):
        assert getattr(rays, name).tobytes() == getattr(ref, name).tobytes(), name


def test_offset_leaves_unread_answers_alone_and_resolve_returns_none_for_them():
    """``w`` and ``hit`` unread (a frame whose stages read no answers): offset leaves them as they
    were and writes ``uv`` as always; ``resolve(answers=False)`` returns ``(None, None)`` with the
    same hits, with counters too (then ``hit`` is written: the misses counter reads it)."""
    method, hf, fr = parallax.get("offset"), rough_field(), fragments()
    ref = RayBuffers.allocate(fr.uv.copy(), fr.view.copy())
    method.run(None, hf, ref, 2)
    rays = RayBuffers.allocate(fr.uv.copy(), fr.view.copy())
    rays.w[...] = -7.0
    rays.hit[...] = 7
    rays.unread = frozenset({"t", "iterations", "height_fetches", "map_fetches", "w", "hit"})
    method.run(None, hf, rays, 2)
    assert (rays.w == -7.0).all() and (rays.hit == 7).all()
    assert rays.uv.tobytes() == ref.uv.tobytes()
    for counters in (None, Counters(fr.width, fr.height)):
        part = fragments()
        assert method.resolve(part, hf, counters=counters, num_threads=2, answers=False) == (None, None)
        assert part.uv.tobytes() == ref.uv.tobytes()


@pytest.mark.parametrize("name, params", [("relaxed_cone", {"map_scale": 4}), ("cone", {"map_scale": 4}),
                                          ("donnelly", {"map_size": [32, 32, 8]}),
                                          ("refined", {"map_size": [32, 32, 8]})])
def test_the_map_kernels_leave_the_unread_outputs_alone_and_write_the_rest_as_always(name, params, tmp_path,
                                                                                      monkeypatch):
    """As offset's: with every count, ``t``, ``w`` and ``hit`` unread, the kernel leaves them as they
    were (-7 and 7 here) and writes ``uv`` byte for byte as a call that writes everything; with
    ``t`` alone unread (a run with counters), the counts, ``w`` and ``hit`` are written too."""
    monkeypatch.setenv("RASTER_CACHE_DIR", str(tmp_path))
    method = parallax.get(name, **params)
    hf, fr = rough_field(), fragments()
    prepared = method.prepared(hf)  # refined picks its bins from the rays in run
    ref = RayBuffers.allocate(fr.uv.copy(), fr.view.copy())
    method.run(prepared, hf, ref, 2)
    assert (ref.iterations >= 1).all() and (ref.map_fetches >= 1).any() and ref.t.any()
    for unread in ({"t", "iterations", "height_fetches", "map_fetches", "w", "hit"}, {"t"}):
        rays = RayBuffers.allocate(fr.uv.copy(), fr.view.copy())
        for out in (rays.t, rays.iterations, rays.height_fetches, rays.map_fetches, rays.w):
            out[...] = -7
        rays.hit[...] = 7
        rays.unread = frozenset(unread)
        method.run(prepared, hf, rays, 2)
        assert (rays.t == -7.0).all()
        for counts in ("iterations", "height_fetches", "map_fetches"):
            if counts in unread:
                assert (getattr(rays, counts) == -7).all(), counts
            else:
                assert getattr(rays, counts).tobytes() == getattr(ref, counts).tobytes(), counts
        if "w" in unread:
            assert (rays.w == -7.0).all() and (rays.hit == 7).all()
        else:
            for out in ("w", "hit"):
                assert getattr(rays, out).tobytes() == getattr(ref, out).tobytes(), out
        assert rays.uv.tobytes() == ref.uv.tobytes()
