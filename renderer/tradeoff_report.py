"""Regenerate ``docs/tradeoff.md`` and ``docs/tradeoff/`` (plots and CSVs) from fresh sweeps.

    python -m renderer.tradeoff_report            # every report scene, ~7-10 min on 2 cores
                                                  # (a cold map cache adds the bakes, ~1 min a scene)
    python -m renderer.tradeoff_report --from-csv # rebuild the Markdown from docs/tradeoff/*.csv
    python -m renderer.tradeoff_report --workers 2                     # on a dask LocalCluster
    python -m renderer.tradeoff_report --scheduler tcp://host:8786     # on a dask cluster

Each scene of :data:`REPORT_SCENES` is swept as ``raster tradeoff SCENE -o DIR`` sweeps it (with
the overrides listed there: the steps of :func:`renderer.tradeoff.run_sweep`, run by
:func:`renderer.sweep.run`, serially in this process unless ``--workers`` or ``--scheduler`` is
given, which changes where the points are measured and not their accuracy), writing
``docs/tradeoff/<scene>.csv``, ``.png`` and ``.md``; a scene's seconds are those its reference,
bakes and points took on the workers.  The report then adds, per scene, the
comparisons of ``refined`` with ``donnelly`` at equal accuracy (the cheapest point of each that
reaches a mean hit error) and at equal step count (the same fixed budget, with and without the
finish; the same adaptive tolerance), each also for the paper's map (``refined``'s
``hemisphere-*`` points, against ``donnelly`` at the same setting), the bench view's figures beside
the project's targets (read from the "Targets" section of ``docs/performance.md``, :func:`targets`)
and the llvmpipe anchor figures (read from ``docs/anchors/llvmpipe.toml``, :func:`llvmpipe_anchors`,
which says how they were measured), and the hand-written discussion kept in
``docs/tradeoff/discussion.md`` (spliced in verbatim: it is written against the data of the run it
describes, so read it with the run's date in mind).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import re
import subprocess
import sys
import time
import tomllib
from pathlib import Path

from raster.io import atomic_write_text

from . import sweep, tradeoff
from .cli_common import positive_int

ROOT = Path(__file__).resolve().parent.parent

#: (scene file or height image, overrides, repeat): the bench view as is (5 renders a point); the
#: other scenes with self-shadowing off (so that the time is that of the view rays' parallax), at 640
#: pixels wide (their own aspect), and every other bundled height map on the bench plane, all with 3
#: renders a point (``sweep.report_case`` builds each case).
REPORT_SCENES = (
    ("scenes/bench.toml", (), 5),
    ("scenes/rock.toml", (("effects.self_shadow", "false"), ("output.width", "640"), ("output.height", "360")), 3),
    ("scenes/roof.toml", (("effects.self_shadow", "false"), ("output.width", "640"), ("output.height", "360")), 3),
    ("scenes/panel.toml", (("effects.self_shadow", "false"), ("output.width", "640"), ("output.height", "480")), 3),
) + tuple(
    # The bundled height maps that no scene above shows, each on the bench view's plane at 60 degrees
    # (``sweep.MAP_SCENE``, the image as height and albedo, depth 0.08), 640 x 360, 3 renders a point.
    (f"scenes/textures/{entry['file']}",
     (("materials.map.invert", "true" if entry["invert"] else "false"), ("output.width", "640"),
      ("output.height", "360")), 3)
    for name, entry in tomllib.loads((ROOT / "scenes" / "textures" / "height_maps.toml").read_text()).items()
    if name in ("bricks_godot", "terrain_himalaya", "terrain_jacksboro", "terrain_raylib")
)
#: The curves of the safe maps (every ``donnelly`` / ``refined`` mode but the textbook ones).
SAFE_MODES = ("fixed", "fixed-nofinish", "adaptive", "hemisphere-fixed", "hemisphere-adaptive")
THRESHOLDS = (2.0, 1.0, 0.5, 0.25)

#: Where the figures the bench-view table compares against are stated, once each.
TARGETS_DOC = ROOT / "docs" / "performance.md"
ANCHORS = ROOT / "docs" / "anchors" / "llvmpipe.toml"

#: The bench-view table's rows: label, how to pick our row, the target's key in the "Targets" section
#: of ``docs/performance.md``, the llvmpipe figure's key in ``docs/anchors/llvmpipe.toml`` (the
#: closest GLSL port: the anchor's own configuration is stated there).
TARGET_ROWS = [
    ("offset (limited)", dict(method="offset", mode="limited"), "offset-limited", "offset-limited"),
    ("layered 32 (POM, linear)", dict(method="layered", mode="linear", value=32), "layered-32", "pom-32"),
    ("Donnelly 16 + finish (safe map, auto size)", dict(method="donnelly", mode="fixed", value=16), "donnelly-16",
     "donnelly-16"),
    ("Donnelly 16, no finish (safe map, auto size)", dict(method="donnelly", mode="fixed-nofinish", value=16),
     "donnelly-16", "donnelly-16"),
    ("Donnelly 16, 256x256x16 (textbook map, no finish: the GPU port's loop)",
     dict(method="donnelly", mode="textbook-fixed", value=16), "donnelly-16", "donnelly-16"),
    ("exact", dict(method="exact"), "exact", "reference-1024"),
]
#: The target of the last row (refined, adaptive, the cheapest point at a mean error <= 1 texel).
REFINED_TARGET = "refined-1-texel"


def targets(path: Path = TARGETS_DOC) -> dict:
    """The targets stated in the "Targets" section of ``docs/performance.md``: ``{key: bound}``,
    from the rows of its table whose first cell is a backquoted key (the bound is the number after
    the ``≤`` or ``≥`` of the row's last cell)."""
    text = path.read_text(encoding="utf-8")
    section = text.split("\n## Targets", 1)[1].split("\n## ", 1)[0]
    out = {}
    for key, rest in re.findall(r"^\| `([\w-]+)` \|(.*)$", section, re.M):
        m = re.search(r"[≤≥]\s*([0-9.]+)", rest.rstrip().rstrip("|").rsplit("|", 1)[-1])
        if m:
            value = float(m.group(1))
            out[key] = int(value) if value.is_integer() else value
    return out


def llvmpipe_anchors(path: Path = ANCHORS) -> dict:
    """``docs/anchors/llvmpipe.toml``: ``provenance`` (how the figures were measured), ``figures``
    (``{key: {label, ms_per_frame, steps, uv_error_texel?, psnr_db?}}``; a figure that was not
    recorded is absent) and ``side_by_side``."""
    with open(path, "rb") as f:
        return tomllib.load(f)


def _pick(rows, **want):
    for r in rows:
        if all((r[k] == v) if not isinstance(v, (int, float)) else (float(r[k]) == float(v)) for k, v in want.items()):
            return r
    return None


def cheapest(rows, method, threshold, key="ms_per_frame", modes=SAFE_MODES):
    """The row of ``method`` (in ``modes``) with the least ``key`` whose mean hit error is <= ``threshold``."""
    ok = [r for r in rows if r["method"] == method and r["mode"] in modes and r["hit_error_mean"] <= threshold]
    return min(ok, key=lambda r: r[key]) if ok else None


def _f(v, d=1):
    if v is None:
        return "—"
    if isinstance(v, float) and v == float("inf"):
        return "∞"
    return f"{v:.{d}f}"


def _point(r):
    if r is None:
        return "not reached"
    value = f"{r['value']:g}" if isinstance(r["value"], float) else r["value"]
    return f"{r['mode']} {r['knob']}={value}"


def equal_accuracy_table(rows) -> str:
    lines = ["| mean error ≤ (texel) | donnelly: cheapest point | ms | iter | refined: cheapest point | ms | iter "
             "| refined/donnelly ms | fewest iterations: donnelly | refined |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for thr in THRESHOLDS:
        d, r = cheapest(rows, "donnelly", thr), cheapest(rows, "refined", thr)
        di, ri = cheapest(rows, "donnelly", thr, "iterations_mean"), cheapest(rows, "refined", thr, "iterations_mean")
        ratio = _f(r["ms_per_frame"] / d["ms_per_frame"], 2) if d and r else "—"
        lines.append(f"| {thr:g} | {_point(d)} | {_f(d and d['ms_per_frame'])} | {_f(d and d['iterations_mean'])} "
                     f"| {_point(r)} | {_f(r and r['ms_per_frame'])} | {_f(r and r['iterations_mean'])} | {ratio} "
                     f"| {_f(di and di['iterations_mean'])} | {_f(ri and ri['iterations_mean'])} |")
    return "\n".join(lines)


def best_overall_table(rows) -> str:
    """For each error level, the cheapest point of any method by time and by mean fetches."""
    lines = ["| mean error ≤ (texel) | fastest point | ms | overshoot % | fewest fetches | fetches/fragment | ms |",
             "|---|---|---|---|---|---|---|"]
    for thr in (8.0, 4.0, 2.0, 1.0, 0.5, 0.25):
        ok = [r for r in rows if r["hit_error_mean"] <= thr and r["method"] != "exact"]
        if not ok:
            lines.append(f"| {thr:g} | only exact | — | — | — | — | — |")
            continue
        t = min(ok, key=lambda r: r["ms_per_frame"])
        f = min(ok, key=lambda r: (r["fetches_mean"], r["ms_per_frame"]))
        lines.append(f"| {thr:g} | {t['method']} {_point(t)} | {_f(t['ms_per_frame'])} | "
                     f"{_f(100 * t['overshoot_rate'])} | {f['method']} {_point(f)} | {_f(f['fetches_mean'])} "
                     f"| {_f(f['ms_per_frame'])} |")
    return "\n".join(lines)


def _fixed_pairs(rows):
    """``(label, donnelly row, refined row)`` at equal fixed budgets: the same mode (with the finish,
    without it), then the paper's map (``hemisphere-fixed``) against ``donnelly``'s ``fixed``."""
    out = []
    for mode in ("fixed", "fixed-nofinish"):
        for k in sorted({r["value"] for r in rows if r["method"] == "donnelly" and r["mode"] == mode}):
            out.append((f"{mode} {k:g} steps", _pick(rows, method="donnelly", mode=mode, value=k),
                        _pick(rows, method="refined", mode=mode, value=k)))
    for k in sorted({r["value"] for r in rows if r["method"] == "refined" and r["mode"] == "hemisphere-fixed"}):
        out.append((f"fixed {k:g} steps, refined: the paper's map", _pick(rows, method="donnelly", mode="fixed", value=k),
                    _pick(rows, method="refined", mode="hemisphere-fixed", value=k)))
    return [(label, d, r) for label, d, r in out if d is not None and r is not None]


def equal_steps_table(rows) -> str:
    lines = ["| budget | donnelly error (texel) | refined error | donnelly iter mean | refined iter mean "
             "| donnelly overshoot % | refined overshoot % | donnelly ms | refined ms | map MiB donnelly / refined |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for label, d, r in _fixed_pairs(rows):
        lines.append(f"| {label} | {_f(d['hit_error_mean'], 3)} | {_f(r['hit_error_mean'], 3)} "
                     f"| {_f(d['iterations_mean'])} | {_f(r['iterations_mean'])} "
                     f"| {_f(100 * d['overshoot_rate'], 2)} | {_f(100 * r['overshoot_rate'], 2)} "
                     f"| {_f(d['ms_per_frame'])} | {_f(r['ms_per_frame'])} "
                     f"| {_f(d['map_mib'])} / {_f(r['map_mib'])} |")
    return "\n".join(lines)


def _adaptive_pairs(rows):
    """``(label, donnelly row, refined row)`` at equal adaptive tolerances, then the paper's map
    (``hemisphere-adaptive``) against ``donnelly``'s ``adaptive``."""
    out = []
    for tol in sorted({r["value"] for r in rows if r["method"] == "donnelly" and r["mode"] == "adaptive"}, reverse=True):
        out.append((f"adaptive {tol:g}", _pick(rows, method="donnelly", mode="adaptive", value=tol),
                    _pick(rows, method="refined", mode="adaptive", value=tol)))
    for tol in sorted({r["value"] for r in rows if r["method"] == "refined" and r["mode"] == "hemisphere-adaptive"},
                      reverse=True):
        out.append((f"adaptive {tol:g}, refined: the paper's map",
                    _pick(rows, method="donnelly", mode="adaptive", value=tol),
                    _pick(rows, method="refined", mode="hemisphere-adaptive", value=tol)))
    return [(label, d, r) for label, d, r in out if d is not None and r is not None]


def equal_tolerance_table(rows) -> str:
    lines = ["| adaptive stop at (texel above the surface) | donnelly iter mean / p95 | refined iter mean / p95 "
             "| refined/donnelly iterations | refined/donnelly fetches | donnelly error | refined error "
             "| map MiB donnelly / refined |", "|---|---|---|---|---|---|---|---|"]
    for label, d, r in _adaptive_pairs(rows):
        ratio = r["iterations_mean"] / d["iterations_mean"] if d["iterations_mean"] else float("nan")
        fratio = r["fetches_mean"] / d["fetches_mean"] if d["fetches_mean"] else float("nan")
        lines.append(f"| {label} | {_f(d['iterations_mean'])} / {_f(d['iterations_p95'], 0)} "
                     f"| {_f(r['iterations_mean'])} / {_f(r['iterations_p95'], 0)} | {_f(ratio, 3)} | {_f(fratio, 3)} "
                     f"| {_f(d['hit_error_mean'], 3)} | {_f(r['hit_error_mean'], 3)} "
                     f"| {_f(d['map_mib'])} / {_f(r['map_mib'])} |")
    return "\n".join(lines)


def front_list(rows) -> str:
    front = sorted((r for r in rows if r["pareto"]), key=lambda r: r["ms_per_frame"])
    return ", ".join(f"{r['method']} {_point(r) if r['mode'] else ''} ({_f(r['ms_per_frame'])} ms, "
                     f"{_f(r['hit_error_mean'], 3)} texel)".replace("  ", " ") for r in front)


def targets_table(rows) -> str:
    goal, lp = targets(), llvmpipe_anchors()["figures"]
    lines = ["| method (bench view) | ours ms/frame | ours parallax stage ms | target ms | llvmpipe ms "
             "| ours mean hit error (texel) | ours mean uv error | llvmpipe mean uv error | ours PSNR dB | llvmpipe dB |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for label, want, target_key, anchor_key in TARGET_ROWS:
        r = _pick(rows, **want)
        if r is None:
            continue
        a = lp.get(anchor_key, {}) if anchor_key else {}
        lp_ms = a.get("ms_per_frame")
        lines.append(f"| {label} | {_f(r['ms_per_frame'])} | {_f(r['ms_parallax'])} | ≤ {goal[target_key]:g} "
                     f"| {'—' if lp_ms is None else f'{lp_ms:g}'} | {_f(r['hit_error_mean'], 2)} "
                     f"| {_f(r['uv_error_mean'], 2)} | {_f(a.get('uv_error_texel'), 2)} | {_f(r['psnr_db'])} "
                     f"| {_f(a.get('psnr_db'))} |")
    ad = [r for r in rows if r["method"] == "refined" and r["mode"] == "adaptive"]
    best = min((r for r in ad if r["hit_error_mean"] <= 1.0), key=lambda r: r["ms_per_frame"], default=None)
    bound = f"≤ {goal[REFINED_TARGET]:g}"
    if best is not None:
        lines.append(f"| refined adaptive, cheapest at mean error ≤ 1 texel ({_point(best)}) | "
                     f"{_f(best['ms_per_frame'])} | {_f(best['ms_parallax'])} | {bound} | — "
                     f"| {_f(best['hit_error_mean'], 2)} "
                     f"| {_f(best['uv_error_mean'], 2)} | — | {_f(best['psnr_db'])} | — |")
    else:
        low = min(ad, key=lambda r: r["hit_error_mean"], default=None)
        note = (f" (lowest: {_f(low['hit_error_mean'], 2)} texel at {_point(low)}, {_f(low['ms_per_frame'])} ms)"
                if low is not None else "")
        lines.append(f"| refined adaptive at mean error ≤ 1 texel | not reached{note} | — | {bound} | — | — | — | — | — "
                     "| — |")
    return "\n".join(lines)


def _git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def build_markdown(per_scene, meta) -> str:
    out = ["# What accuracy costs in time", "",
           "Generated by `python -m renderer.tradeoff_report` (the sweep of `raster tradeoff SCENE -o DIR`, run on "
           "each scene below; data in [`docs/tradeoff/`](tradeoff/)). Do not edit by hand except "
           "[`docs/tradeoff/discussion.md`](tradeoff/discussion.md), which is spliced in.", "",
           "## How it was measured", "",
           f"- Run: {meta['date']}, commit `{meta['commit']}`, {meta['machine']}; total {meta['seconds'] / 60:.1f} "
           f"min. Load average (1 min) before / after: {meta['load_before']} / {meta['load_after']} — "
           "the machine was shared with other work, so times carry that noise (see the discussion).",
           "- Time: median of N full renders through the pipeline (N per scene below) after one warm-up render, "
           "2 threads, ms per frame including rasterization, albedo and composition, counting nothing (as `raster "
           "render` without `--counters`; iterations and fetches come from one more, counted render); `parallax ms` "
           "in the tables is the parallax stage alone.",
           "- Accuracy at ray level: the frame's own rays (fragment uv and tangent-space view before parallax), "
           "traced in float64 by each point and by `exact`; hit error = 3-D distance of the hit points in texels "
           "(u, v × texel_scale; w × depth × texel_scale), mean and p95 over every ray; overshoot = hit more than "
           "0.5 texel beyond exact's first hit along the ray. PSNR (RGB) and SSIM (Wang et al. 2004, 11×11 "
           "gaussian σ = 1.5, on Rec. 709 luma) of the sRGB8 frame against the `exact` frame.",
           "- Knobs: layered `max_layers` 4…256 (`min_layers` = max/4) per refine mode; donnelly and refined "
           "(refined: `omega = \"auto\"`, the 10° direction bins that cover the frame's rays) on maps of the "
           "resolution policy (`map_size = \"auto\"`, uint8): `fixed` = `iterations` 1…64 map steps then the "
           "default finish (≤ 32 steps), `fixed-nofinish` = 16 and 64 map steps with `finish = 0` (Donnelly's "
           "original loop on the new map), `adaptive` = `tolerance` 4…0.1 texel (≤ 256 finish steps); donnelly "
           "also on Donnelly's original map (textbook, `safe = false`, 256×256×16): `textbook-fixed` 4, 16, 64 "
           "steps without finish and `textbook-adaptive` at 1 and 0.25 texel; refined also on the paper's map "
           "(`omega = \"hemisphere\"`, 64 directions over 70°): `hemisphere-fixed` 16 steps + finish and "
           "`hemisphere-adaptive` at 0.25 texel. Bake time and map memory are those of the maps a frame reads "
           "(for refined: the Euclidean fallback plus the bins, or plus the paper's map); bake times are those "
           "recorded when each map was baked.", ""]
    bench = next((rows for name, rows, _ in per_scene if name == "bench.toml"), None)
    if bench is not None:
        anchor = llvmpipe_anchors()["provenance"]
        out += ["## The bench view beside the targets and llvmpipe", "",
                "Our figures are from this run; the targets are those of "
                "[`docs/performance.md`](performance.md#targets), \"Targets\"; the llvmpipe figures come from "
                "[`docs/anchors/llvmpipe.toml`](anchors/llvmpipe.toml) — GLSL ports rendered by "
                f"{anchor['renderer']} with {anchor['threads']} threads, measured {anchor['date']}; the file says "
                "how — and their error is the mean **uv** error against a 1024-step march: compare it with our "
                "uv column. A figure the anchors do not record is left blank (—).", "",
                targets_table(bench), ""]
    discussion = ROOT / "docs" / "tradeoff" / "discussion.md"
    if discussion.exists():
        out += [discussion.read_text().rstrip(), ""]
    for name, rows, info in per_scene:
        stem = Path(name).stem
        out += [f"## `{name}`", "",
                f"{info}", "", f"![{stem}](tradeoff/{stem}.png)", "",
                f"**Pareto front (error against time):** {front_list(rows)}.", "",
                "**Cheapest point at each accuracy** (any method but exact):", "", best_overall_table(rows), "",
                "**Refined vs Donnelly at equal accuracy** (safe maps; any mode, the paper's map's included; "
                "cheapest by time, and fewest mean iterations):", "", equal_accuracy_table(rows), "",
                "**At equal step count** (the same fixed budget: at most that many map steps, a read of 0 ends "
                "them, then the finish if any):", "", equal_steps_table(rows), "",
                "**At equal map-independent stopping rule** (adaptive, same tolerance):", "",
                equal_tolerance_table(rows), "",
                f"Every point: [`tradeoff/{stem}.md`](tradeoff/{stem}.md) (CSV: [`tradeoff/{stem}.csv`]"
                f"(tradeoff/{stem}.csv)).", ""]
    return "\n".join(out) + "\n"


def _cpu_model() -> str:
    """The CPU's model name as the kernel reports it (``/proc/cpuinfo``), or the platform's guess."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def _load():
    try:
        return f"{os.getloadavg()[0]:.2f}"
    except OSError:
        return "?"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m renderer.tradeoff_report", description=__doc__.splitlines()[0])
    ap.add_argument("--from-csv", action="store_true", help="only rebuild the Markdown from docs/tradeoff/*.csv")
    ap.add_argument("--scenes", default=None, help="comma-separated subset of the report scenes (file stems)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--workers", type=positive_int, default=None, help="sweep on a dask LocalCluster of N workers")
    ap.add_argument("--scheduler", default=None, help="sweep on the dask cluster at this address")
    args = ap.parse_args(argv)
    try:
        return _main(args)
    except (sweep.SweepError, ValueError, OSError) as exc:
        print(f"{ap.prog}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2


def _main(args) -> int:
    folder = ROOT / "docs" / "tradeoff"
    folder.mkdir(parents=True, exist_ok=True)
    chosen = REPORT_SCENES
    if args.scenes:
        keep = set(args.scenes.split(","))
        chosen = [s for s in REPORT_SCENES if Path(s[0]).stem in keep]
    meta = {"date": datetime.datetime.now().strftime("%Y-%m-%d %H:%M"), "commit": _git_commit(),
            "machine": f"{platform.machine()}, {_cpu_model()}, {os.cpu_count()} cores, "
                       f"Python {platform.python_version()}",
            "load_before": _load()}
    t0 = time.perf_counter()
    per_scene = []
    if not args.from_csv:
        print(f"sweeping {', '.join(path for path, _, _ in chosen)} ...", file=sys.stderr, flush=True)
        cases = [sweep.report_case(ROOT / path, None, overrides, repeat) for path, overrides, repeat in chosen]
        with sweep.open_client(args.workers, args.scheduler, args.threads,
                               note=lambda line: print(line, file=sys.stderr)) as client:
            if client is not None:
                meta["machine"] += f"; swept on {len(client.scheduler_info()['workers'])} dask workers"
            results = sweep.run(cases, sweep.plan_points(), args.threads, client=client, progress=True)
        for (path, overrides, repeat), case_result in zip(chosen, results):
            res = case_result.result(args.threads)
            stem = Path(path).stem
            tradeoff.write_outputs(res, folder, stem=stem)
            sets = " ".join(f"--set {k}={v}" for k, v in overrides)
            W, H = res.frame
            command = "raster tradeoff" if path.endswith(".toml") else "raster sweep --angles 60"
            info = (f"`{command} {path} -o DIR --repeat {repeat}{' ' + sets if sets else ''}`: {W}×{H}, "
                    f"{res.rays} rays, {len(res.rows)} points, median of {repeat} renders, {res.threads} threads, "
                    f"{res.seconds:.0f} s (load average {_load()} at the end).")
            atomic_write_text(folder / f"{stem}.info", info + "\n")
            print(f"  {stem}: {res.seconds:.0f} s", file=sys.stderr, flush=True)
    for path, overrides, repeat in chosen:
        stem = Path(path).stem
        csv_path = folder / f"{stem}.csv"
        info_path = folder / f"{stem}.info"
        if csv_path.exists():
            info = info_path.read_text().strip() if info_path.exists() else ""
            per_scene.append((Path(path).name, tradeoff.read_csv(csv_path), info))
    meta["seconds"] = time.perf_counter() - t0
    meta["load_after"] = _load()
    if args.from_csv:
        old = (ROOT / "docs" / "tradeoff" / "run.info")
        if old.exists():
            meta.update(dict(line.split("=", 1) for line in old.read_text().splitlines() if "=" in line))
            meta["seconds"] = float(meta["seconds"])
    else:
        atomic_write_text(folder / "run.info", "".join(f"{k}={v}\n" for k, v in meta.items()))
    atomic_write_text(ROOT / "docs" / "tradeoff.md", build_markdown(per_scene, meta))
    print(f"wrote docs/tradeoff.md ({meta['seconds'] / 60:.1f} min)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
