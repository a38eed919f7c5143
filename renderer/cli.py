"""The ``raster`` command line (``raster --help``; ``python -m renderer``).

Commands: ``render`` a scene file, ``compare`` the methods on one, ``tradeoff`` (sweep every
method's quality knob against ``exact``: :mod:`renderer.tradeoff`), ``sweep`` (that trade-off over
many height maps and view angles, serially or on dask: :mod:`renderer.sweep`), list the bundled ``scenes``,
``bake`` and ``inspect`` distance maps, and the built-in ``example``.  Bad input (a bad scene, a
bad option, a missing file) gives one line on stderr and exit code 2, never a traceback; success
is exit code 0.

Output files (``-o``, ``--counters``, ``--heatmap``, the trade-off folder's files, ``bake``'s map)
all go through one writer, :mod:`raster.outputs`, with these rules.  Every output path is checked
before any rendering or baking starts, so a bad ``--counters`` path fails in a second.  Only
regular files are written: a directory, device, FIFO or socket at the path is refused and left
alone, as are a file with several hard links (a rename would break them) and a read-only file.  A
symbolic link to a regular file is written through (the file it points to is replaced, the link
stays); a dangling link is refused.  A replaced file keeps its permission bits and, where allowed,
its owner.  The extension must match what is written: images and heat maps ``.png`` (lossless; no
JPEG), counters ``.json``, ``bake`` ``.npz``; ``tradeoff`` writes ``tradeoff.csv``, ``.png`` and
``.md`` into its folder (made if missing).  Two outputs naming one file (``s.png``, ``./s.png``, a
link to it) are refused.  A command writes all its outputs to hidden temporary files
(``.NAME.raster-HOST-PID-RANDOM.tmp``) and renames them over their targets only when all are
complete, so a failed, interrupted (Ctrl-C, SIGTERM, SIGHUP) or refused command changes none of
them and leaves no temporary file.  SIGKILL cannot be caught: its temporaries stay until the next
write of the same file, which removes them.  Errors name your path, never a temporary's.
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import time
import tomllib
from dataclasses import fields
from pathlib import Path

import numpy as np
from tqdm import tqdm

import parallax
from raster import Camera, DirectionalLight, Mesh, Texture, __version__, rasterize, shade, to_srgb8
from raster.io import png_bytes
from raster.outputs import OutputError, OutputSet
from raster.text import did_you_mean, one_line

from . import bake, sweep, tradeoff, tradeoff_report
from .cli_common import Parser, UsageError, bundled_scenes_dir, check_output, key_value, positive_int
from .pipeline import Pipeline
from .scene import SceneError, load_scene

__all__ = ["main", "build_parser", "bundled_scenes_dir", "UsageError"]


def _heatmap_arg(text: str):
    counter, sep, path = text.rpartition(":")
    if not sep or not counter or not path:
        raise argparse.ArgumentTypeError(f"{text!r} is not COUNTER:PNG (e.g. parallax/iterations:iters.png)")
    return counter, Path(path)


# -- commands -------------------------------------------------------------------------------------
def _example(args) -> int:
    albedo_path = bundled_scenes_dir() / "textures" / "bricks_ambientcg" / "Bricks076C_diffuse.png"
    width, height = args.width, args.height
    with OutputSet() as outputs:
        image_out = check_output(outputs, args.output, "png", "output image")
        cam = Camera(eye=(0.0, -0.9, 0.52), target=(0.0, 0.0, 0.0), up=(0, 0, 1), fov_y=30.0, aspect=width / height)
        t0 = time.perf_counter()
        tex = Texture.from_image(albedo_path)
        fr = rasterize(Mesh.plane(size=1.0), cam, width, height, attributes=("uv", "normal"), num_threads=args.threads)
        colour = shade(fr, tex, light=DirectionalLight(direction=(0.3, 0.5, -1.0)), ambient=0.15,
                       num_threads=args.threads)
        image_out.write(png_bytes(to_srgb8(fr, colour, background=(0.02, 0.02, 0.03), num_threads=args.threads)))
    print(f"wrote {args.output} ({width}x{height}, {fr.count} fragments, {1e3 * (time.perf_counter() - t0):.0f} ms)")
    return 0 if np.isfinite(colour).all() else 1


def _render(args) -> int:
    with OutputSet() as outputs:  # every output checked now; all written, or none, at the end
        image_out = check_output(outputs, args.output, "png", "output image")
        counters_out = None if args.counters is None else check_output(outputs, args.counters, "json",
                                                                         "counters JSON")
        heat_outs = [(counter, check_output(outputs, png, "png", "heat map")) for counter, png in args.heatmap]
        scene = load_scene(args.scene, overrides=args.set, method=args.method)
        # Counted only when a counter is written: a frame that counts nothing allocates no counter arrays.
        pipeline = Pipeline(scene, num_threads=args.threads, counters=counters_out is not None or bool(heat_outs))
        timings = []
        result = None
        for _ in tqdm(range(args.repeat), desc="renders", unit="render", disable=None if args.repeat > 1 else True,
                      leave=False):
            # Only the last result is kept: a frame rendered while earlier ones are still held gets
            # fresh buffers (a page fault per 4 KiB), which a render loop does not pay.
            result = None
            result = pipeline.render(progress=args.repeat == 1)
            timings.append(dict(result.timings))
        for counter, _ in args.heatmap:
            if counter not in result.counters:
                names = result.counters.names()
                raise UsageError(f"--heatmap: counter {counter!r} was not counted in this render"
                                 f"{did_you_mean(counter, names)}; "
                                 f"counted: {', '.join(names) or 'none'}")
        image_out.write(png_bytes(result.srgb8()))
        if counters_out is not None:
            counters_out.write(result.counters.json_text())
        for counter, heat_out in heat_outs:
            heat_out.write(result.counters.heatmap_png(counter))
    out = scene.output
    print(f"wrote {args.output} ({out.width}x{out.height}, {result.fragments.count} fragments, "
          f"{result.timings['total']:.0f} ms)")
    if args.repeat > 1:
        print(_timings_table(timings))
    return 0


def _timings_table(timings) -> str:
    """Min, median and max per stage over the renders' ``timings`` dicts (ms)."""
    names = list(timings[0])
    lines = [f"{'stage':<14}{'min ms':>10}{'median ms':>12}{'max ms':>10}   ({len(timings)} renders)"]
    for name in names:
        v = np.array([t[name] for t in timings])
        lines.append(f"{name:<14}{v.min():>10.1f}{np.median(v):>12.1f}{v.max():>10.1f}")
    return "\n".join(lines)


def _scenes(args) -> int:
    folder = bundled_scenes_dir()
    rows = []
    for path in sorted(folder.glob("*.toml")):
        try:
            with open(path, "rb") as f:
                desc = tomllib.load(f).get("description", "")
        except (OSError, tomllib.TOMLDecodeError) as exc:
            desc = f"(unreadable: {exc})"
        rows.append((path.relative_to(folder.parent).as_posix(), str(desc)))
    width = max((len(r[0]) for r in rows), default=0)
    for name, desc in rows:
        print(f"{name:<{width}}  {desc}")
    return 0


def methods_index() -> str:
    """The index of the registered methods (``raster methods``): for each, its name and display name,
    the first paragraph of its module's docstring, its module file, its parameters with their defaults
    and the knob a trade-off sweeps.  Built from the registry, so a new method appears in it with no
    other edit."""
    lines = []
    for name in parallax.methods():
        cls = parallax.method_class(name)
        module = sys.modules[cls.__module__]
        summary = " ".join((module.__doc__ or cls.__doc__ or "").strip().split("\n\n")[0].split())
        path = Path(module.__file__).resolve()
        try:
            path = path.relative_to(bundled_scenes_dir().parent)
        except ValueError:
            pass
        defaults = cls.Params()
        params = ", ".join(f"{f.name}={getattr(defaults, f.name)!r}" for f in fields(cls.Params)) or "none"
        curves = {}
        for point in cls.sweep(quick=False):
            curves.setdefault(point.knob, []).append(point.mode or "-")
        sweep = "; ".join(f"{knob} ({', '.join(dict.fromkeys(modes))})" for knob, modes in curves.items())
        lines += [f"{name}: {cls.display_name or name}", f"    {summary}", f"    module      {path.as_posix()}",
                  f"    parameters  {params}", f"    sweeps      {sweep}"]
    return "\n".join(lines)


def _methods(args) -> int:
    print(methods_index())
    return 0


def _compare(args) -> int:
    with OutputSet() as outputs:
        figure_out = check_output(outputs, args.output, "png", "output image")
        names = parallax.methods()
        if "exact" not in names:
            raise UsageError("compare: the 'exact' reference method is not registered")
        if args.methods:
            chosen = [m.strip() for m in args.methods.split(",") if m.strip()]
            for m in chosen:
                parallax.method_class(m)  # an unknown name fails with the known ones
            names = chosen
        order = [n for n in dict.fromkeys(names) if n != "exact"] + ["exact"]
        load_scene(args.scene, overrides=args.set)  # report a bad scene before any rendering
        results = {}
        for name in tqdm(order, desc="methods", unit="method", disable=None, leave=False):
            scene = load_scene(args.scene, overrides=args.set, method=name)
            if not any(m.has_parallax for m in scene.materials.values()):
                raise UsageError(f"{args.scene}: materials: no material has a height map, so there is nothing to "
                                 "compare")
            results[name] = Pipeline(scene, num_threads=args.threads).render()
        ref = results["exact"].srgb8().astype(np.float64) / 255.0
        import matplotlib  # here, not at the top: importing it costs 0.3 s that other commands need not pay

        matplotlib.use("Agg", force=False)
        from matplotlib.figure import Figure

        H, W = ref.shape[:2]
        cols = len(order)
        panel_w = 4.0
        fig = Figure(figsize=(panel_w * cols, 2 * panel_w * H / W + 1.2), dpi=max(100, int(W / panel_w)))
        for j, name in enumerate(order):
            r = results[name]
            img = r.srgb8().astype(np.float64) / 255.0
            err = np.abs(img - ref).mean(axis=2)
            mse = float(np.mean((img - ref) ** 2))
            psnr = "inf" if mse == 0 else f"{10 * np.log10(1.0 / mse):.1f}"
            it = r.counters.stats("parallax/iterations")["mean"] if "parallax/iterations" in r.counters else 0.0
            ms = r.timings.get("parallax", 0.0)
            ax = fig.add_subplot(2, cols, j + 1)
            ax.imshow(img, interpolation="nearest")
            ax.set_title(f"{name}: {it:.1f} iterations/px, {ms:.0f} ms", fontsize=9)
            ax.set_axis_off()
            ax = fig.add_subplot(2, cols, cols + j + 1)
            ax.imshow(err, cmap="magma", vmin=0.0, vmax=0.25, interpolation="nearest")
            ax.set_title(f"|{name} - exact| (PSNR {psnr} dB)", fontsize=9)
            ax.set_axis_off()
        fig.suptitle(f"{Path(args.scene).name}: parallax stage time and mean iterations per covered pixel", fontsize=10)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", bbox_inches="tight")
        figure_out.write(buf.getvalue())
    for name in order:
        r = results[name]
        it = r.counters.stats("parallax/iterations")["mean"] if "parallax/iterations" in r.counters else 0.0
        print(f"{name:<10} {it:8.2f} iterations/px  {r.timings.get('parallax', 0.0):8.1f} ms parallax  "
              f"{r.timings['total']:8.1f} ms total")
    print(f"wrote {args.output}")
    return 0


def _map_xy(text: str):
    parts = text.lower().replace(",", "x").split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not WxH (e.g. 256x256)") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: both sizes must be positive")
    return w, h


def _method_list(text):
    """``sweep --methods A,B`` as names checked against the registry; ``None``: every registered one."""
    if text is None:
        return None
    methods = [m.strip() for m in text.split(",") if m.strip()]
    if not methods:
        raise UsageError("--methods: no method named")
    for m in methods:
        parallax.method_class(m)  # an unknown name fails with the known ones
    return methods


def _tradeoff(args) -> int:
    methods = None
    if args.methods is not None:
        methods = [m.strip() for m in args.methods.split(",") if m.strip()]
        if not methods:
            raise UsageError("--methods: no method named")
        for m in methods:
            parallax.method_class(m)  # an unknown name fails with the known ones
    out = args.output
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: output folder: exists and is not a directory")
    with OutputSet() as outputs:  # the three files checked now; all three replaced, or none, at the end
        try:
            tradeoff.reserve_outputs(outputs, out)
        except OutputError as exc:
            raise UsageError(str(exc)) from None
        load_scene(args.scene, overrides=args.set)  # report a bad scene before any rendering
        result = tradeoff.run_sweep(args.scene, overrides=args.set, methods=methods, repeat=args.repeat,
                                    threads=args.threads, quick=args.quick, map_xy=args.map_size, progress=True,
                                    log=print)
        paths = tradeoff.write_outputs(result, out, outputs=outputs)  # the folder is made if missing
    print(f"wrote {paths['csv']}, {paths['png']}, {paths['md']} ({len(result.rows)} points, "
          f"{result.seconds:.0f} s)")
    return 0


def _angles(text: str):
    out = []
    for part in text.split(","):
        try:
            a = float(part)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{part.strip()!r} is not an angle in degrees") from None
        if not 0.0 <= a < 90.0:
            raise argparse.ArgumentTypeError(f"{part.strip()!r}: a view angle is 0 (along the normal) to below 90 "
                                             "degrees")
        out.append(a)
    return out


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (value > 0.0 and np.isfinite(value)):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive number")
    return value


def _sweep(args) -> int:
    cores = os.cpu_count() or 1
    if args.workers is not None and args.scheduler is not None:
        raise UsageError("--workers and --scheduler: give one (a local cluster, or an existing one)")
    if args.workers is not None and args.workers > 4 * cores:
        raise UsageError(f"--workers {args.workers}: more than 4 per core ({cores} cores) only queue for the cores")
    if not args.inputs and not args.bundled:
        raise UsageError("no input: name height images, folders of them or scene files, or give --bundled")
    methods = _method_list(args.methods)
    points = sweep.plan_points(methods, [sweep.parse_knob(k) for k in args.knob], args.quick, args.map_size)
    out = args.output
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: output folder: exists and is not a directory")
    scenes = [(tradeoff_report.ROOT / path, own, repeat) for path, own, repeat in tradeoff_report.REPORT_SCENES] \
        if args.bundled else []
    cases = sweep.cases_from_inputs(args.inputs, args.angles or [None], args.depth, args.set, args.repeat, scenes)
    with OutputSet() as outputs:  # every file checked now; all replaced, or none, at the end
        try:
            sweep.reserve_outputs(outputs, out, cases)
        except OutputError as exc:
            raise UsageError(str(exc)) from None
        meta = {"date": time.strftime("%Y-%m-%d %H:%M"), "machine": sweep.machine(), "threads": args.threads,
                "load_before": sweep.load_average()}
        t0 = time.perf_counter()
        stats = {}
        with sweep.open_client(args.workers, args.scheduler, args.threads, note=print) as client:
            meta["execution"] = ("serial, in one process" if client is None else
                                 f"{len(client.scheduler_info()['workers'])} dask workers "
                                 f"({'the cluster at ' + args.scheduler if args.scheduler else 'a local cluster'})")
            results = sweep.run(cases, points, args.threads, directory=out, client=client, resume=not args.fresh,
                                progress=True, log_line=print, stats=stats)
        meta.update(seconds=time.perf_counter() - t0, load_after=sweep.load_average(), **stats)
        paths = sweep.write_outputs(results, out, args.threads, meta, outputs)
    print(f"wrote {len(cases)} cases' tradeoff files and {paths['md']} ({len(cases)} x {len(points)} points, "
          f"{stats['measured']} measured now, {stats['resumed']} from the journal; {meta['seconds']:.0f} s)")
    return 0


# -- the parser -----------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="raster", description="Reference software rasterizer for parallax mapping.")
    parser.add_argument("--version", action="version", version=f"raster {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)

    ex = sub.add_parser("example", help="render the built-in example (a lit brick plane) to a PNG")
    ex.add_argument("-o", "--output", required=True, type=Path, help="PNG file to write")
    ex.add_argument("--width", type=positive_int, default=960)
    ex.add_argument("--height", type=positive_int, default=540)
    ex.add_argument("--threads", type=positive_int, default=None, help="kernel threads (default: all cores)")
    ex.set_defaults(run=_example)

    def scene_options(p):
        p.add_argument("--set", action="append", default=[], type=key_value, metavar="KEY=VALUE",
                       help="override a scene key with a TOML value (materials.bricks.depth=0.05); repeatable")
        p.add_argument("--threads", type=positive_int, default=None, help="kernel threads (default: all cores)")

    rd = sub.add_parser("render", help="render a scene file to a PNG")
    rd.add_argument("scene", type=Path, help="scene file (TOML, see docs/scenes.md)")
    rd.add_argument("-o", "--output", required=True, type=Path, help="PNG file to write")
    rd.add_argument("--counters", type=Path, default=None, metavar="JSON", help="write the per-pixel counters' report")
    rd.add_argument("--heatmap", action="append", default=[], type=_heatmap_arg, metavar="COUNTER:PNG",
                    help="write a heat map of one counter (e.g. parallax/iterations:iters.png); repeatable")
    rd.add_argument("--method", default=None, metavar="NAME", help="use this parallax method for every material")
    rd.add_argument("--repeat", type=positive_int, default=1, metavar="N",
                    help="render N times and print per-stage timings")
    scene_options(rd)
    rd.set_defaults(run=_render)

    sc = sub.add_parser("scenes", help="list the bundled scenes")
    sc.set_defaults(run=_scenes)

    mt = sub.add_parser("methods", help="list the registered parallax methods: parameters, defaults, swept knobs")
    mt.set_defaults(run=_methods)

    cp = sub.add_parser("compare", help="render a scene with every method and write a labelled grid with error images")
    cp.add_argument("scene", type=Path)
    cp.add_argument("-o", "--output", required=True, type=Path, help="PNG file to write")
    cp.add_argument("--methods", default=None, metavar="A,B", help="only these methods (default: every registered one)")
    scene_options(cp)
    cp.set_defaults(run=_compare)

    tr = sub.add_parser("tradeoff", help="sweep every method's quality knob against exact: CSV, Pareto plot, table")
    tr.add_argument("scene", type=Path, help="scene file (TOML, see docs/scenes.md)")
    tr.add_argument("-o", "--output", required=True, type=Path, metavar="DIR",
                    help="folder for tradeoff.csv, tradeoff.png and tradeoff.md (created if missing)")
    tr.add_argument("--methods", default=None, metavar="A,B",
                    help="only these methods (default: every registered one; exact is always the reference)")
    tr.add_argument("--repeat", type=positive_int, default=3, metavar="N",
                    help="timed renders per point (median; after one warm-up render), default 3")
    tr.add_argument("--set", action="append", default=[], type=key_value, metavar="KEY=VALUE",
                    help="override a scene key with a TOML value (output.width=640); repeatable")
    tr.add_argument("--threads", type=positive_int, default=2, help="kernel threads (default: 2)")
    tr.add_argument("--quick", action="store_true", help="at most two points per curve (smoke tests)")
    tr.add_argument("--map-size", type=_map_xy, default=(256, 256), metavar="WxH",
                    help="texels per layer of donnelly's textbook maps (default 256x256, Donnelly's; the other "
                         "distance maps follow the resolution policy, map_size = \"auto\")")
    tr.set_defaults(run=_tradeoff)

    sw = sub.add_parser("sweep", help="the trade-off over many height maps and view angles, serially or on dask: "
                                       "per map tradeoff files, and a combined report")
    sw.add_argument("inputs", nargs="*", type=Path, metavar="INPUT",
                    help="height images (on the bench view's plane), folders of them, or scene files (.toml)")
    sw.add_argument("--bundled", action="store_true",
                    help="also the report's cases (python -m renderer.tradeoff_report: four scenes, four height maps), with their settings")
    sw.add_argument("-o", "--output", required=True, type=Path, metavar="DIR",
                    help="folder for CASE.csv/.png/.md, sweep.csv/.png/.md and the journal (created if missing)")
    sw.add_argument("--methods", default=None, metavar="A,B",
                    help="only these methods (default: every registered one; exact is always the reference)")
    sw.add_argument("--knob", action="append", default=[], metavar="METHOD[/MODE].KNOB=V1,V2",
                    help="only these of a method's declared points (e.g. layered.max_layers=8,32); repeatable")
    sw.add_argument("--angles", type=_angles, default=None, metavar="A,B",
                    help="view angles, degrees from the normal (default: 60 for a height image, a scene's own camera)")
    sw.add_argument("--depth", type=_positive_float, default=sweep.DEFAULT_DEPTH,
                    help=f"relief depth of a height image's plane (default {sweep.DEFAULT_DEPTH:g})")
    sw.add_argument("--repeat", type=positive_int, default=None, metavar="N",
                    help="timed renders per point (default 3; the bundled scenes' own: 5 for bench, 3 others)")
    sw.add_argument("--set", action="append", default=[], type=key_value, metavar="KEY=VALUE",
                    help="override a key of every case's scene (output.width=640; a height image's material is "
                         "'map'); repeatable")
    sw.add_argument("--threads", type=positive_int, default=2, help="kernel threads per point (default: 2)")
    sw.add_argument("--quick", action="store_true", help="at most two points per curve (smoke tests)")
    sw.add_argument("--map-size", type=_map_xy, default=(256, 256), metavar="WxH",
                    help="texels per layer of donnelly's textbook maps (default 256x256)")
    sw.add_argument("--workers", type=positive_int, default=None, metavar="N",
                    help="run on a dask LocalCluster of N one-task workers (needs the sweep extra)")
    sw.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run on the dask cluster at ADDRESS (tcp://host:8786); its workers need "
                         "--nthreads 1 --resources sweep=1")
    sw.add_argument("--fresh", action="store_true", help="measure every point again (ignore DIR/journal)")
    sw.set_defaults(run=_sweep)

    bake.add_commands(sub)
    return parser


def main(argv=None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help and --version exit 0 through argparse
        return int(exc.code or 0)
    if not getattr(args, "run", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return args.run(args)
    except KeyboardInterrupt:
        print("raster: interrupted", file=sys.stderr)
        return 130
    except SceneError as exc:
        print(exc, file=sys.stderr)
        return 2
    except UsageError as exc:
        print(f"raster {args.command}: {exc}", file=sys.stderr)
        return 2
    except (ValueError, OSError) as exc:
        # Input the validators refused (ValueError and its subclasses: bad values, files, images,
        # maps) and the environment (OSError: permissions, a full disk).  Any other exception is a bug
        # in the renderer, and keeps its traceback so that it can be reported.
        print(f"raster {args.command}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"raster {args.command}: error: out of memory (every documented input stays within "
              "raster/limits.py's MEMORY_BUDGET_BYTES; please report the command)", file=sys.stderr)
        return 2
