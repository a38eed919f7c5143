"""A generated corpus of hostile command lines, and the runner that checks how ``raster`` meets them.

Every case is one ``raster`` command line over files made for it: mutated bundled scenes (text-level
damage, and ``--set`` overrides of every key with hostile values), hostile images in every image
slot, damaged and malicious ``.npz`` distance maps for ``inspect``, hostile ``bake`` options, and bad
output targets.  The contract each case is held to:

* exit 0 (valid input: the output is a real PNG, nothing on stderr) or exit 2 (bad input: exactly
  one line on stderr, no traceback); never a crash, a traceback, a hang or a NumPy warning;
* on exit 2, every output path the command names still holds what it held before (the corpus puts
  a sentinel there first), and no temporary file is left in the case's folder;
* the runner's peak memory stays under ``raster.limits.MEMORY_BUDGET_BYTES``.

The runner executes the cases in one subprocess (a crash kills only it, and the results written so
far name the case that was running), each under a wall-clock alarm.  ``test_hostile_corpus.py``
runs a few hundred cases in CI; run a fresh, larger corpus by hand with::

    python tests/renderer/hostile_corpus.py --count 1500 --seed 7
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "scenes"
TEXTURES = SCENES / "textures"
SENTINEL = b"sentinel: this file must survive a failed command\n"
CASE_SECONDS = 60  # a case that runs longer counts as a hang
TINY = ["--set", "output.width=40", "--set", "output.height=24"]

METHODS = ["offset", "layered", "exact", "donnelly", "refined"]
HOSTILE_VALUES = [
    "1e308", "-1e308", "1e-320", "5e-324", "0", "-0.0", "-1", "nan", "inf", "-inf", "1" * 320, "-" + "9" * 330,
    "true", "false", "[]", "{}", "[1e308, 0, 0]", "[0, 0, 0]", "[nan, 1, 1]", '"x"', '""', '"' + "\u00e9" * 60 + '"',
    "[" * 40 + "]" * 40, "1e6", "65536", "4097", "2147483648", "-2147483649", "0.5", "1", "2", "3", "16384", "1e-9",
    '"exact"', '"clamp"', '"auto"', '"match"', '"uint8"', '"float32"', '"cone"', '"hemisphere"', "{a = 1}",
    "[[1, 2], [3]]", "[0.3, 0.2]", "[1, 2, 3, 4]", "1e4", "1e5", "0.999", "85", "90", "-90", "360",
]
PATH_VALUES = ["huge.png", "anim.png", "multi.tif", "grey.png", "grey_alpha.png", "grey16.png", "single.gif",
               "text.png", "empty.png", "truncated.png", "fifo", "dir.png", "one.png", "strip.png", "/dev/zero",
               "missing.png", "bad.obj", "huge.obj", "tiny.obj"]
KEYS = [
    "output.width", "output.height", "output.supersampling", "output.background", "output.cull_backfaces",
    "camera.eye", "camera.target", "camera.up", "camera.fov_y", "camera.near", "camera.far",
    "objects[0].shape", "objects[0].size", "objects[0].tiles", "objects[0].subdivisions", "objects[0].translate",
    "objects[0].rotate", "objects[0].scale", "objects[0].material", "objects[0].radius", "objects[0].segments",
    "objects[0].rings", "objects[0].height", "objects[0].obj", "objects[0].name", "lights", "effects",
    "effects.lighting", "effects.lighting.ambient", "effects.self_shadow", "effects.self_shadow.penumbra",
    "effects.self_shadow.bias", "effects.mipmap", "effects.silhouette", "effects.depth_offset",
    "effects.supersample", "format", "description", "unknown_key",
]
MATERIAL_KEYS = ["depth", "uv_scale", "addressing", "method", "invert", "specular", "shininess", "albedo",
                 "height", "normal_map"]
PARAM_KEYS = ["iterations", "finish", "tolerance", "map_size", "storage", "stop", "safe", "min_layers",
              "max_layers", "refine", "directions", "max_angle", "bin_angle", "axis", "omega", "max_bins",
              "steps", "limit", "bogus", "name", "cls", "self", "params"]


# -- the files the cases use ------------------------------------------------------------------------
def _png_chunk(kind: bytes, data: bytes) -> bytes:
    import struct
    import zlib

    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def make_files(folder: Path) -> dict:
    """Write the hostile (and a few valid) input files into ``folder``; return the tiny-texture map
    that replaces each bundled texture by a 64-texel copy (so that every valid case renders fast)."""
    import struct
    import zlib

    import imageio.v3 as iio
    from PIL import Image

    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    tiny = {}
    for src in sorted(TEXTURES.rglob("*")):
        if src.suffix.lower() not in (".png", ".jpg"):
            continue
        with Image.open(src) as im:
            small = im.resize((64, 64))
            dst = folder / "tiny" / src.relative_to(TEXTURES).with_suffix(".png")
            dst.parent.mkdir(parents=True, exist_ok=True)
            if small.mode == "I;16" or small.mode.startswith("I"):
                iio.imwrite(dst, np.asarray(small).astype(np.uint16))
            else:
                small.save(dst)
        tiny[str(src.relative_to(SCENES))] = str(dst)
    # A PNG that declares 12000 x 12000 grey pixels in 140 kB.
    rows = zlib.compress(b"".join(b"\0" + b"\0" * 12000 for _ in range(12000)), 9)
    (folder / "huge.png").write_bytes(b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", struct.pack(">IIBBBBB", 12000, 12000, 8, 0, 0, 0, 0))
                                      + _png_chunk(b"IDAT", rows) + _png_chunk(b"IEND", b""))
    frames = [Image.fromarray((rng.random((16, 16, 3)) * 255).astype(np.uint8)) for _ in range(3)]
    frames[0].save(folder / "anim.png", save_all=True, append_images=frames[1:])
    frames[0].save(folder / "multi.tif", save_all=True, append_images=frames[1:])
    frames[0].save(folder / "single.gif")
    iio.imwrite(folder / "grey.png", (rng.random((32, 32)) * 255).astype(np.uint8))
    iio.imwrite(folder / "grey_alpha.png", (rng.random((32, 32, 2)) * 255).astype(np.uint8))
    iio.imwrite(folder / "grey16.png", (rng.random((32, 32)) * 65535).astype(np.uint16))
    iio.imwrite(folder / "one.png", np.array([[128]], dtype=np.uint8))
    iio.imwrite(folder / "strip.png", (rng.random((1, 4096)) * 255).astype(np.uint8))
    good = (folder / "grey.png").read_bytes()
    (folder / "truncated.png").write_bytes(good[: len(good) // 2])
    (folder / "text.png").write_text("this is not an image\n")
    (folder / "empty.png").write_bytes(b"")
    (folder / "dir.png").mkdir(exist_ok=True)
    if not (folder / "fifo").exists():
        os.mkfifo(folder / "fifo")
    (folder / "bad.obj").write_text("v 0 0 0\nv 1 0 0\nf 1 2 9\n")
    (folder / "tiny.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n")
    (folder / "huge.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1e308 1e308 1e308\nf 1 2 3\nf 1 2 4\n")
    _make_npz_files(folder, rng)
    return tiny


def _npz(path: Path, members: dict) -> None:
    """A zip of raw ``.npy`` members (``np.save`` format) written as given: names -> arrays or bytes."""
    import io

    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, value in members.items():
            if isinstance(value, bytes):
                z.writestr(name, value)
            else:
                buf = io.BytesIO()
                np.save(buf, value, allow_pickle=True)
                z.writestr(name, buf.getvalue())


def _make_npz_files(folder: Path, rng) -> None:
    def meta(obj) -> np.ndarray:
        return np.frombuffer(json.dumps(obj).encode(), dtype=np.uint8)

    values = (rng.random((4, 8, 8)) * 255).astype(np.uint8)
    good_meta = {"kind": "euclidean", "scale": 0.001, "params": {}, "extra": {}}
    cases = {
        "meta_list.npz": {"values.npy": values, "meta.npy": meta([1, 2, 3])},
        "meta_string.npz": {"values.npy": values, "meta.npy": meta("hello")},
        "meta_null.npz": {"values.npy": values, "meta.npy": meta(None)},
        "meta_number.npz": {"values.npy": values, "meta.npy": meta(3.5)},
        "params_list.npz": {"values.npy": values, "meta.npy": meta({**good_meta, "params": [1, 2]})},
        "params_null.npz": {"values.npy": values, "meta.npy": meta({**good_meta, "params": None})},
        "extra_string.npz": {"values.npy": values, "meta.npy": meta({**good_meta, "extra": "x"})},
        "meta_not_json.npz": {"values.npy": values, "meta.npy": np.frombuffer(b"{not json", dtype=np.uint8)},
        "meta_missing.npz": {"values.npy": values},
        "values_missing.npz": {"meta.npy": meta(good_meta)},
        "values_nan.npz": {"values.npy": np.full((4, 8, 8), np.nan, np.float32), "meta.npy": meta(good_meta)},
        "values_negative.npz": {"values.npy": -np.ones((4, 8, 8), np.float32), "meta.npy": meta(good_meta)},
        "values_2d.npz": {"values.npy": np.ones((8, 8), np.float32), "meta.npy": meta(good_meta)},
        "values_object.npz": {"values.npy": np.array([{"a": 1}], dtype=object), "meta.npy": meta(good_meta)},
        "values_complex.npz": {"values.npy": np.ones((4, 8, 8), np.complex64), "meta.npy": meta(good_meta)},
        "values_empty.npz": {"values.npy": np.ones((0, 8, 8), np.uint8), "meta.npy": meta(good_meta)},
        "bad_npy.npz": {"values.npy": b"\x93NUMPY garbage", "meta.npy": meta(good_meta)},
    }
    for name, members in cases.items():
        _npz(folder / name, members)
    # A zip bomb: a 2 MB file whose values member inflates to 2 GiB of zeros (streamed, never in memory).
    header = b"\x93NUMPY\x01\x00"
    descr = "{'descr': '|u1', 'fortran_order': False, 'shape': (128, 4096, 4096), }"
    descr = descr + " " * (118 - len(descr)) + "\n"
    with zipfile.ZipFile(folder / "bomb.npz", "w", compression=zipfile.ZIP_DEFLATED) as z:
        with z.open("values.npy", "w", force_zip64=True) as f:
            f.write(header + len(descr).to_bytes(2, "little") + descr.encode())
            block = bytes(1 << 24)
            for _ in range(128):
                f.write(block)
        z.writestr("meta.npy", b"")
    (folder / "not_a_zip.npz").write_bytes(b"PK\x03\x04 this is not a zip")
    (folder / "random.npz").write_bytes(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes())
    good = (folder / "meta_list.npz").read_bytes()
    (folder / "truncated.npz").write_bytes(good[: len(good) // 2])


# -- the cases --------------------------------------------------------------------------------------
def _bundled_scene_texts(tiny: dict) -> dict:
    out = {}
    for path in sorted(SCENES.glob("*.toml")):
        text = path.read_text()
        for rel, small in tiny.items():
            text = text.replace(f'"{rel}"', json.dumps(small))
        out[path.stem] = text
    return out


def _mutate_text(text: str, rng: random.Random) -> str:
    lines = text.splitlines(keepends=True)
    kind = rng.randrange(11)
    if kind == 0:
        return text[: rng.randrange(len(text))]
    if kind == 1 and lines:
        del lines[rng.randrange(len(lines))]
    elif kind == 2 and lines:
        i = rng.randrange(len(lines))
        lines.insert(i, lines[i])
    elif kind == 3 and len(lines) > 1:
        i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
        lines[i], lines[j] = lines[j], lines[i]
    elif kind == 4:
        pos = rng.randrange(len(text))
        junk = "".join(chr(rng.choice([0, 7, 0xFFFD, 0x202E, 0x1F600, rng.randrange(32, 127)])) for _ in range(rng.randrange(1, 8)))
        return text[:pos] + junk + text[pos:]
    elif kind == 5:
        return "\ufeff" + text
    elif kind == 6:
        return text.replace("\n", "\r\n")
    elif kind == 7:
        return text + "\nx = " + "[" * rng.choice([40, 200, 2000]) + "]" * 0
    elif kind == 8:
        import re

        numbers = list(re.finditer(r"(?<![\w.\"])-?\d+(\.\d+)?(e-?\d+)?(?![\w\"])", text))
        if numbers:
            m = rng.choice(numbers)
            return text[: m.start()] + rng.choice(HOSTILE_VALUES) + text[m.end():]
    elif kind == 9:
        import re

        strings = list(re.finditer(r'"[^"\n]*"', text))
        if strings:
            m = rng.choice(strings)
            return text[: m.start()] + json.dumps(rng.choice(PATH_VALUES)) + text[m.end():]
    else:
        return text + f"\n[{rng.choice(['output', 'camera', 'effects', 'materials.extra'])}]\nkey = 1\n"
    return "".join(lines)


def _random_override(rng: random.Random, material: str, folder: Path) -> str:
    r = rng.random()
    if r < 0.35:
        key = f"materials.{material}." + rng.choice(MATERIAL_KEYS)
    elif r < 0.55:
        key = f"materials.{material}.params." + rng.choice(PARAM_KEYS)
    else:
        key = rng.choice(KEYS)
    if key.endswith(("albedo", "height", "normal_map", ".obj")) and rng.random() < 0.8:
        name = rng.choice(PATH_VALUES)
        value = json.dumps(name if name.startswith("/") else str(folder / name))
    else:
        value = rng.choice(HOSTILE_VALUES)
    return f"{key}={value}"


def generate(count: int, seed: int, folder: Path) -> list[dict]:
    """``count`` cases (dicts: ``id``, ``argv``, ``outputs``, ``expect``), reproducible from ``seed``."""
    tiny = make_files(folder / "files")
    files = folder / "files"
    scenes = _bundled_scene_texts(tiny)
    rng = random.Random(seed)
    cases = []

    def add(argv, outputs=(), expect=(0, 2), setup=None):
        cases.append({"id": len(cases), "argv": argv, "outputs": list(outputs), "expect": list(expect),
                      "setup": setup})

    # Valid inputs that once failed: hidden objects, 1-pixel and 2048x1 frames, a single-frame GIF.
    sunken = folder / "valid_sunken.toml"
    sunken.write_text(scenes["sunken"])
    for extra in ([*TINY, "--set", "objects[1].translate=[0,0,50]", "--set", "objects[2].translate=[0,0,50]"],
                  ["--set", "output.width=1", "--set", "output.height=1"],
                  ["--set", "output.width=2048", "--set", "output.height=1"]):
        add(["render", str(sunken), "-o", "{dir}/out.png"] + TINY[:0] + extra, ["{dir}/out.png"], expect=(0,))
    gif = folder / "valid_gif.toml"
    gif.write_text(scenes["bench"])
    add(["render", str(gif), "-o", "{dir}/out.png", *TINY, "--set", f"materials.bricks.albedo={json.dumps(str(files / 'single.gif'))}"],
        ["{dir}/out.png"], expect=(0,))

    names = sorted(scenes)
    while len(cases) < count:
        kind = rng.random()
        name = rng.choice(names)
        text = scenes[name]
        material = "bricks" if "[materials.bricks]" in text else rng.choice(["bricks", "m", "ground"])
        import re

        mats = re.findall(r"^\[materials\.(\w+)\]", text, flags=re.M)
        material = rng.choice(mats) if mats else material
        scene_path = folder / f"scene{len(cases)}.toml"
        if kind < 0.25:  # damaged scene text
            scene_path.write_text(_mutate_text(text, rng), encoding="utf-8", errors="surrogatepass")
            add(["render", str(scene_path), "-o", "{dir}/out.png", *TINY], ["{dir}/out.png"])
        elif kind < 0.7:  # hostile overrides
            scene_path.write_text(text)
            argv = ["render", str(scene_path), "-o", "{dir}/out.png", *TINY]
            if rng.random() < 0.5:
                argv += ["--method", rng.choice(METHODS + ["nope"])]
            for _ in range(rng.randrange(1, 4)):
                argv += ["--set", _random_override(rng, material, files)]
            if rng.random() < 0.2:
                argv += ["--set", "effects.lighting=true"]
            add(argv, ["{dir}/out.png"])
        elif kind < 0.8:  # damaged or malicious distance maps
            npz = rng.choice(sorted(p.name for p in files.glob("*.npz")))
            add(["inspect", str(files / npz)])
        elif kind < 0.9:  # hostile bake options
            height = rng.choice([str(files / "grey.png"), str(files / "one.png"), str(files / "strip.png"),
                                 str(files / rng.choice(PATH_VALUES))])
            argv = ["bake", height, "-o", "{dir}/map.npz", "--method", rng.choice(["donnelly", "refined", "cone", "x"])]
            for opt, values in (("--size", ["auto", "match", "8,8,4", "0,0,0", "4096,4096,16", "100000,1,1", "a,b,c", "-1,2,3"]),
                                ("--depth", ["0.05", "0", "-1", "1e308", "1e-320", "nan", "inf", "1" * 400, "4"]),
                                ("--storage", ["uint8", "float32", "uint16", "int64"]),
                                ("--directions", ["1", "64", "0", "1000000000", "-5"]),
                                ("--bin-angle", ["10", "0", "90", "nan", "-3"]),
                                ("--axis", ["0,0,1", "0,0,0", "nan,0,1", "1e308,0,1", "1,2"])):
                if rng.random() < 0.4:
                    argv += [opt, rng.choice(values)]
            add(argv, ["{dir}/map.npz"])
        else:  # bad output targets and options
            scene_path.write_text(text)
            target = rng.choice(["{dir}/out.png", "{dir}/fifo", "{dir}/dev", "{dir}", "{dir}/missing/out.png",
                                 "{dir}/out.jpg", "{dir}/out.txt", "{dir}/link.png", "{dir}/hard.png"])
            argv = ["render", str(scene_path), "-o", target, *TINY]
            extra = rng.choice([[], ["--counters", target], ["--counters", "{dir}/c.json"],
                                ["--heatmap", f"parallax/iterations:{target}"], ["--heatmap", "nope:{dir}/h.png"],
                                ["--threads", rng.choice(["0", "-1", "abc", "99999", "1"])],
                                ["--repeat", rng.choice(["0", "2", "x"])], ["--meth", "exact"], ["--bogus"]])
            add(argv + extra, ["{dir}/out.png", "{dir}/c.json", "{dir}/h.png", "{dir}/hard.png", "{dir}/real.png"],
                setup="targets")
    return cases[:count]


# -- the runner -------------------------------------------------------------------------------------
class CaseTimeout(BaseException):
    """Raised by the alarm in a case that ran too long (a BaseException, so no ``except`` hides it)."""


def _prepare(case: dict, folder: Path) -> tuple[list[str], list[Path]]:
    folder.mkdir(parents=True, exist_ok=True)
    outputs = [Path(o.replace("{dir}", str(folder))) for o in case["outputs"]]
    for o in outputs:
        o.write_bytes(SENTINEL)
    if case.get("setup") == "targets":
        os.mkfifo(folder / "fifo")
        try:
            os.mknod(folder / "dev", 0o600 | 0o020000, os.makedev(1, 3))  # a character device (root only)
        except (PermissionError, AttributeError):
            (folder / "dev").write_bytes(SENTINEL)
        (folder / "real.png").write_bytes(SENTINEL)
        os.symlink(folder / "real.png", folder / "link.png")
        if (folder / "hard.png").exists():
            (folder / "hard.png").unlink()
        os.link(folder / "real.png", folder / "hard.png")
    argv = [a.replace("{dir}", str(folder)) for a in case["argv"]]
    return argv, outputs


def run_cases(cases: list[dict], folder: Path, results_path: Path) -> None:
    """Run ``cases`` in this process, appending one JSON line per case to ``results_path``."""
    import contextlib
    import io
    import resource
    import warnings

    from renderer.cli import main

    def alarm(signum, frame):
        raise CaseTimeout()

    signal.signal(signal.SIGALRM, alarm)
    with open(results_path, "a") as results:
        for case in cases:
            here = folder / f"case{case['id']}"
            argv, outputs = _prepare(case, here)
            results.write(json.dumps({"id": case["id"], "started": True}) + "\n")
            results.flush()
            err, out = io.StringIO(), io.StringIO()
            problems = []
            t0 = time.perf_counter()
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                signal.alarm(CASE_SECONDS)
                try:
                    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
                        rc = main(argv)
                except CaseTimeout:
                    rc, problems = None, [f"hang: over {CASE_SECONDS} s"]
                except SystemExit as exc:
                    rc = exc.code
                except BaseException as exc:  # a traceback: exactly what the corpus hunts
                    import traceback

                    rc = "traceback"
                    problems.append("traceback: " + " | ".join("".join(traceback.format_exception(exc)).splitlines()[-4:]))
                finally:
                    signal.alarm(0)
            seconds = time.perf_counter() - t0
            lines = [line for line in err.getvalue().splitlines() if line.strip()]
            if rc not in case["expect"] and not problems:
                problems.append(f"exit {rc}, expected {case['expect']}")
            for w in caught:
                problems.append(f"warning: {w.category.__name__}: {w.message}")
            if rc == 2 and len(lines) != 1:
                problems.append(f"{len(lines)} lines on stderr, expected one")
            if "Traceback" in err.getvalue():
                problems.append("traceback on stderr")
            if rc == 2:
                for o in outputs:
                    if o.is_file() and o.read_bytes() != SENTINEL:
                        problems.append(f"{o.name} changed by a failed command")
                    elif not o.exists():
                        problems.append(f"{o.name} removed by a failed command")
            if rc == 0 and argv[0] == "render":
                target = Path(argv[argv.index("-o") + 1])
                if not target.is_file() or target.read_bytes()[:8] != b"\x89PNG\r\n\x1a\n":
                    problems.append(f"exit 0 but {target.name} is not a PNG")
            leftovers = [p.name for p in here.rglob("*") if p.name.endswith(".tmp")]
            if leftovers:
                problems.append(f"temporaries left: {leftovers}")
            results.write(json.dumps({"id": case["id"], "argv": argv, "rc": rc, "stderr": lines[:3],
                                      "problems": problems, "seconds": round(seconds, 3),
                                      "maxrss_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}) + "\n")
            results.flush()


def run_corpus(cases: list[dict], folder: Path, timeout: float) -> list[dict]:
    """Run ``cases`` in subprocesses (restarting after a crash, skipping the case that crashed);
    returns one result dict per case, a crash or hang recorded as a problem of its case."""
    cases_path = folder / "cases.json"
    results_path = folder / "results.jsonl"
    results_path.unlink(missing_ok=True)
    remaining = list(cases)
    done: dict[int, dict] = {}
    while remaining:
        cases_path.write_text(json.dumps(remaining))
        cmd = [sys.executable, __file__, "--run", str(cases_path), "--folder", str(folder), "--results", str(results_path)]
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        try:
            proc = subprocess.run(cmd, env=env, timeout=timeout, capture_output=True, text=True)
            status = proc.returncode
            tail = (proc.stderr or "")[-1500:]
        except subprocess.TimeoutExpired:
            status, tail = "timeout", ""
        started = None
        for line in results_path.read_text().splitlines():
            rec = json.loads(line)
            if rec.get("started"):
                started = rec["id"]
            else:
                done[rec["id"]] = rec
                started = None
        if started is not None and started not in done:
            case = next(c for c in cases if c["id"] == started)
            done[started] = {"id": started, "argv": case["argv"], "rc": status, "stderr": [tail],
                             "problems": [f"the runner died ({'hang' if status == 'timeout' else f'status {status}'})"],
                             "seconds": None, "maxrss_kib": None}
        elif status != 0:
            raise RuntimeError(f"hostile-corpus runner failed outside any case (status {status}): {tail}")
        remaining = [c for c in cases if c["id"] not in done]
        timeout = max(timeout, 60.0)
    return [done[c["id"]] for c in cases]


def summarise(results: list[dict]) -> str:
    bad = [r for r in results if r["problems"]]
    codes = {}
    for r in results:
        codes[str(r["rc"])] = codes.get(str(r["rc"]), 0) + 1
    peak = max((r["maxrss_kib"] or 0) for r in results) / 2**20
    lines = [f"{len(results)} cases: exit codes {codes}; {len(bad)} with problems; runner peak RSS {peak:.2f} GiB"]
    grew = sorted((r for r in results if r["maxrss_kib"]), key=lambda r: r["maxrss_kib"])
    if grew:
        r = next(r for r in grew if r["maxrss_kib"] == grew[-1]["maxrss_kib"])
        lines.append(f"  the peak was reached by case {r['id']}: {' '.join(map(str, r['argv']))[:300]}")
    for r in bad[:40]:
        lines.append(f"  case {r['id']}: {'; '.join(r['problems'])[:400]}  argv={' '.join(map(str, r['argv']))[:300]}"
                     f"  stderr={r['stderr'][:1]}")
    return "\n".join(lines)


def _main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=1200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--folder", type=Path, default=None)
    ap.add_argument("--run", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--results", type=Path, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.run is not None:
        run_cases(json.loads(args.run.read_text()), args.folder, args.results)
        return 0
    import tempfile

    folder = args.folder or Path(tempfile.mkdtemp(prefix="hostile-corpus-"))
    os.environ.setdefault("RASTER_CACHE_DIR", str(folder / "cache"))
    t0 = time.perf_counter()
    cases = generate(args.count, args.seed, folder)
    results = run_corpus(cases, folder, timeout=CASE_SECONDS * 4 + len(cases) * 5)
    print(summarise(results))
    print(f"{time.perf_counter() - t0:.0f} s, folder {folder}")
    return 0 if not any(r["problems"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(_main())
