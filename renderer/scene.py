"""The TOML scene format: read with :mod:`tomllib`, validated strictly into plain dataclasses.

Every key is documented in ``docs/scenes.md``.  Every problem is reported as one line
``FILE: key.path: problem`` (a :class:`SceneError`), with a did-you-mean for misspelt keys and
names.  Defaults sit next to the read (pbrt's ``GetOneFloat("g", 0.0f)``), and a key nobody read is
an error (pbrt's ``ReportUnused``).  Paths resolve relative to the scene file.

Validation never decodes an image (it checks that the file exists); the pipeline loads images and
reports an unreadable one with the same ``FILE: key.path: problem`` form.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import parallax
from raster import limits
from raster.io import read_regular_file
from raster.text import did_you_mean, file_kind, one_line

from .effects import EFFECTS

__all__ = [
    "SceneError", "Scene", "Output", "CameraSpec", "Material", "MethodSpec", "SceneObject", "Light",
    "load_scene", "parse_scene", "apply_override", "SHAPES", "FORMAT",
]

FORMAT = 1

#: Built-in primitives and their parameters: (kind, default, bounds) next to each other.
SHAPES = {
    "plane": {"size": ("number", 1.0), "tiles": ("number2", (1.0, 1.0)), "subdivisions": ("count", 1)},
    "cube": {"size": ("number", 1.0)},
    "sphere": {"radius": ("number", 0.5), "segments": ("count", 32), "rings": ("count", 16)},
    "cylinder": {"radius": ("number", 0.5), "height": ("number", 1.0), "segments": ("count", 32)},
}
_COUNT_MIN = {"segments": 3, "rings": 2, "subdivisions": 1}
#: Caps on the built-in shapes' counts: with them no shape exceeds MAX_MESH_TRIANGLES (a sphere of
#: 2048 segments x 1024 rings has 2^22 triangles, a plane of 1024 subdivisions 2^21).
_COUNT_MAX = {"segments": 2048, "rings": 1024, "subdivisions": limits.MAX_SUBDIVISIONS}


class SceneError(ValueError):
    """A bad scene: the message is one line, ``FILE: key.path: problem``."""


def _describe(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "an array"
    return repr(value)


_REQUIRED = object()
#: The largest integer a float holds (about 1.8e308); a larger TOML integer would overflow float().
_FLOAT_MAX_INT = int(1.7976931348623157e308)


class Table:
    """One TOML table being read: typed getters with defaults, range checks, and unused-key errors."""

    def __init__(self, data: dict, keypath: str, file: str, base: Path):
        self.data = data
        self.keypath = keypath
        self.file = file
        self.base = base
        self.read: set[str] = set()

    # -- errors ---------------------------------------------------------------------------------
    def where(self, key: str | None = None) -> str:
        if key is None:
            return self.keypath or "(top level)"
        return f"{self.keypath}.{key}" if self.keypath else key

    def error(self, key: str | None, problem: str) -> SceneError:
        return SceneError(f"{self.file}: {self.where(key)}: {problem}")

    def finish(self, extra_valid=()) -> None:
        """Reject every key that nobody read, naming the closest valid one."""
        valid = sorted(self.read | set(extra_valid))
        for key in self.data:
            if key not in self.read:
                if not valid:
                    raise self.error(key, f"unknown key; {self.where()} takes no keys")
                raise self.error(key, f"unknown key{did_you_mean(key, valid)}; valid keys here: {', '.join(valid)}")

    # -- getters --------------------------------------------------------------------------------
    def _raw(self, key, default):
        self.read.add(key)
        if key in self.data:
            return self.data[key], True
        if default is _REQUIRED:
            raise self.error(key, "missing (this key is required)")
        return default, False

    def has(self, key) -> bool:
        return key in self.data

    def number(self, key, default=_REQUIRED, *, min=None, gt=None, max=None, lt=None) -> float:
        value, given = self._raw(key, default)
        if not given:
            return value
        return self._check_number(key, value, min=min, gt=gt, max=max, lt=lt)

    def _check_number(self, key, value, *, min=None, gt=None, max=None, lt=None, label=None):
        label = label or key
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(label, f"must be a number, got {_describe(value)}")
        if isinstance(value, int) and not -_FLOAT_MAX_INT <= value <= _FLOAT_MAX_INT:
            raise self.error(label, f"must be a finite number, got an integer of {len(str(abs(value)))} digits "
                                    "(beyond the float range)")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(label, f"must be a finite number, got {value!r}")
        if min is not None and value < min:
            raise self.error(label, f"must be >= {min:g}, got {value:g}" if min != 0 else f"must not be negative, got {value:g}")
        if gt is not None and not value > gt:
            raise self.error(label, f"must be > {gt:g}, got {value:g}" if gt != 0 else f"must be positive, got {value:g}")
        if max is not None and value > max:
            raise self.error(label, f"must be <= {max:g}, got {value:g}")
        if lt is not None and not value < lt:
            raise self.error(label, f"must be < {lt:g}, got {value:g}")
        return value

    def integer(self, key, default=_REQUIRED, *, min=None, max=None) -> int:
        value, given = self._raw(key, default)
        if not given:
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"must be an integer, got {_describe(value)}")
        if min is not None and value < min:
            raise self.error(key, f"must be >= {min}, got {value}")
        if max is not None and value > max:
            raise self.error(key, f"must be <= {max}, got {value}")
        return int(value)

    def boolean(self, key, default=_REQUIRED) -> bool:
        value, given = self._raw(key, default)
        if given and not isinstance(value, bool):
            raise self.error(key, f"must be true or false, got {_describe(value)}")
        return value

    def string(self, key, default=_REQUIRED, *, choices=None) -> str:
        value, given = self._raw(key, default)
        if not given:
            return value
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {_describe(value)}")
        if choices is not None and value not in choices:
            raise self.error(key, f"is {value!r}{did_you_mean(value, choices)}; choose one of {', '.join(choices)}")
        return value

    def vector(self, key, default=_REQUIRED, *, n=3, min=None, gt=None, max=None, nonzero=False) -> tuple:
        value, given = self._raw(key, default)
        if not given:
            return value
        if not isinstance(value, list) or len(value) != n:
            raise self.error(key, f"must be an array of {n} numbers, got {_describe(value)}")
        out = tuple(self._check_number(key, v, min=min, gt=gt, max=max, label=f"{key}[{i}]")
                    for i, v in enumerate(value))
        if nonzero and not any(out):
            raise self.error(key, "must not be the zero vector")
        return out

    def number_or_vector(self, key, default=_REQUIRED, *, n=2, gt=None, min=None, max=None) -> tuple:
        """A number (used for every component) or an array of ``n`` numbers."""
        value, given = self._raw(key, default)
        if not given:
            return value
        if isinstance(value, list):
            self.read.discard(key)
            return self.vector(key, n=n, gt=gt, min=min, max=max)
        return (self._check_number(key, value, gt=gt, min=min, max=max),) * n

    def path(self, key, default=_REQUIRED, *, what="file") -> Path | None:
        value, given = self._raw(key, default)
        if not given:
            return value
        if not isinstance(value, str) or not value:
            raise self.error(key, f"must be a file path (a string), got {_describe(value)}")
        p = Path(value)
        p = p if p.is_absolute() else (self.base / p)
        try:
            mode = p.stat().st_mode
        except (FileNotFoundError, NotADirectoryError):
            raise self.error(key, f"{what} not found: {p}") from None
        except OSError as exc:
            raise self.error(key, f"cannot read {what} {p} ({exc.strerror})") from None
        kind = file_kind(mode)
        if kind is not None:
            raise self.error(key, f"{what} {p} is {kind}, not a regular file")
        return p

    def table(self, key, required=False) -> "Table | None":
        value, given = self._raw(key, _REQUIRED if required else None)
        if not given:
            return None
        if not isinstance(value, dict):
            raise self.error(key, f"must be a table, got {_describe(value)}")
        return Table(value, self.where(key), self.file, self.base)

    def tables(self, key) -> list["Table"]:
        """An array of tables (``[[key]]``); absent = empty."""
        value, given = self._raw(key, None)
        if not given:
            return []
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.error(key, f"must be an array of tables ([[{key}]]), got {_describe(value)}")
        return [Table(v, f"{self.where(key)}[{i}]", self.file, self.base) for i, v in enumerate(value)]

    def switch(self, key) -> "Table | None":
        """An effect switch: absent or ``false`` = off (None); ``true`` or a table of parameters = on."""
        value, given = self._raw(key, None)
        if not given or value is False:
            return None
        if value is True:
            return Table({}, self.where(key), self.file, self.base)
        if isinstance(value, dict):
            return Table(value, self.where(key), self.file, self.base)
        raise self.error(key, f"must be true, false or a table of parameters, got {_describe(value)}")


# -- the validated scene ------------------------------------------------------------------------
@dataclass(frozen=True)
class Output:
    width: int
    height: int
    supersampling: int
    background: tuple
    cull_backfaces: bool


@dataclass(frozen=True)
class CameraSpec:
    eye: tuple
    target: tuple
    up: tuple
    fov_y: float
    near: float
    far: float


@dataclass(frozen=True)
class MethodSpec:
    name: str
    params: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Material:
    name: str
    albedo: Path | None
    colour: tuple
    height: Path | None
    depth: float
    addressing: str
    uv_scale: tuple
    invert: bool
    normal_map: Path | None
    method: MethodSpec | None
    specular: float
    shininess: float

    @property
    def has_parallax(self) -> bool:
        """A relief to trace: a height map with a non-zero depth (``depth = 0`` is plain mapping)."""
        return self.height is not None and self.depth > 0.0 and self.method is not None


@dataclass(frozen=True)
class SceneObject:
    name: str
    shape: str | None
    params: dict
    obj: Path | None
    material: str
    translate: tuple
    rotate: tuple
    scale: tuple


@dataclass(frozen=True)
class Light:
    type: str
    direction: tuple | None
    position: tuple | None
    colour: tuple
    intensity: float


@dataclass(frozen=True)
class Scene:
    path: Path
    description: str
    output: Output
    camera: CameraSpec
    materials: dict
    objects: tuple
    lights: tuple
    effects: dict  # effect name -> that effect's Params dataclass (only the enabled ones)


# -- reading --------------------------------------------------------------------------------------
def load_scene(path, overrides=(), method: str | None = None) -> Scene:
    """Read and validate the scene file ``path``.

    ``overrides``: ``(key.path, TOML literal text)`` pairs applied before validation (``--set``);
    ``method``: a registry name that replaces every material's method (``--method``; the method's
    default parameters are used).
    """
    path = Path(path)
    file = str(path)
    try:
        data = read_regular_file(path, "scene file", limits.MAX_SCENE_BYTES, "MAX_SCENE_BYTES")
    except FileNotFoundError:
        raise SceneError(f"{file}: (file): scene file not found") from None
    except ValueError as exc:  # not a regular file, unreadable, or too large: the message names the file
        raise SceneError(f"{file}: (file): {str(exc).removeprefix(file + ': ')}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SceneError(f"{file}: (file): not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    return parse_scene(text, file=file, base=path.resolve().parent, overrides=overrides, method=method)


def parse_scene(text: str, file: str = "<scene>", base=None, overrides=(), method: str | None = None) -> Scene:
    """Validate scene ``text``; ``file`` names it in errors, ``base`` resolves relative paths."""
    base = Path(base) if base is not None else Path.cwd()
    if text.startswith("\ufeff"):
        text = text[1:]  # a UTF-8 byte-order mark (some Windows editors write one) is not TOML; drop it
    data = _parse_toml(text, file)
    if method is not None:  # first, so that --set can still give the new method its parameters
        _replace_methods(data, method, keep=())
    _drop_params_of_replaced_methods(data, overrides)
    for key, value_text in overrides:
        apply_override(data, key, value_text, file)
    if method is not None:  # a material that --set gave a height gets the method too, unless --set chose one
        chosen = {parts[1] for parts in (_split_key_or_none(k) for k, _ in overrides)
                  if parts and len(parts) == 3 and parts[0] == "materials" and parts[2] == "method"}
        _replace_methods(data, method, keep=chosen, only_missing_params=True)
    return _read_scene(Table(data, "", file, base), Path(file))


def _replace_methods(data: dict, method: str, keep, only_missing_params: bool = False) -> None:
    """``--method``: every material with a height map uses ``method`` with its defaults (the file's
    ``params`` belong to the file's method and are dropped), except the materials in ``keep``;
    ``only_missing_params``: the pass after ``--set``, which sets the method on materials that
    ``--set`` gave a height, and keeps the parameters ``--set`` gave them."""
    materials = data.get("materials")
    if not isinstance(materials, dict):
        return
    for name, mat in materials.items():
        if not isinstance(mat, dict) or "height" not in mat or name in keep:
            continue
        if only_missing_params:  # the second pass: only materials the first pass did not see
            if mat.get("method") != method:
                mat["method"] = method
            continue
        mat["method"] = method
        mat.pop("params", None)


def _split_key_or_none(key: str):
    try:
        return _split_key(key)
    except ValueError:
        return None


def _parse_toml(text: str, file: str) -> dict:
    """``tomllib.loads`` with every failure as a one-line :class:`SceneError`, and a nesting cap."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"at line (\d+)", msg)
        line = f"line {m.group(1)}" if m else "(syntax)"
        raise SceneError(f"{file}: {line}: TOML syntax error: {msg}") from None
    except RecursionError:  # tomllib recurses once per nested array or inline table
        raise SceneError(f"{file}: (syntax): " + limits.limit_error(
            "the nesting of arrays and tables", "in the hundreds", "MAX_SCENE_NESTING", limits.MAX_SCENE_NESTING)) from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits (Python's int-to-string cap)
        raise SceneError(f"{file}: (syntax): TOML value error: {one_line(exc)}") from None
    depth = _nesting(data)
    if depth > limits.MAX_SCENE_NESTING:
        raise SceneError(f"{file}: (syntax): " + limits.limit_error(
            "the nesting of arrays and tables", depth, "MAX_SCENE_NESTING", limits.MAX_SCENE_NESTING))
    return data


def _nesting(data) -> int:
    """How deeply tables and arrays nest in parsed TOML (a flat table is 1); iterative, no recursion."""
    deepest, stack = 0, [(data, 1)]
    while stack:
        node, depth = stack.pop()
        deepest = max(deepest, depth)
        children = node.values() if isinstance(node, dict) else node
        stack.extend((c, depth + 1) for c in children if isinstance(c, (dict, list)))
    return deepest


def _drop_params_of_replaced_methods(data: dict, overrides) -> None:
    """``--set materials.M.method=OTHER`` replaces the method, so the file's ``params`` of the old
    method are dropped (as ``--method`` does); ``--set materials.M.params.KEY=...`` then adds new ones."""
    materials = data.get("materials")
    if not isinstance(materials, dict):
        return
    for key, value_text in overrides:
        try:
            parts = _split_key(key)
            value = parse_value(value_text)
        except ValueError:
            continue  # apply_override reports it
        if len(parts) == 3 and parts[0] == "materials" and parts[2] == "method":
            mat = materials.get(parts[1])
            if isinstance(mat, dict) and mat.get("method", "layered") != value:
                mat.pop("params", None)


def parse_value(text: str):
    """A ``--set`` value: a TOML literal (``0.05``, ``true``, ``[1, 2, 3]``, ``"exact"``); a bare word
    that is not a TOML literal (``exact``) is taken as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except RecursionError:
        raise ValueError(f"the value nests arrays or tables too deeply (limit MAX_SCENE_NESTING = "
                         f"{limits.MAX_SCENE_NESTING})") from None
    except tomllib.TOMLDecodeError:
        if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_\-./]*", text):
            return text
        raise ValueError(f"{text!r} is not a TOML value (quote strings: '\"text\"')") from None


def _split_key(key: str):
    parts = []
    for token in key.split("."):
        m = re.fullmatch(r"([^\[\]]*)((?:\[\d+\])*)", token)
        if not m or (not m.group(1) and not m.group(2)):
            raise ValueError(f"bad key path {key!r}")
        if m.group(1):
            parts.append(int(m.group(1)) if m.group(1).isdigit() else m.group(1))
        parts += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return parts


def apply_override(data: dict, key: str, value_text: str, file: str = "<scene>") -> None:
    """Set ``key`` (``materials.bricks.depth``, ``objects[0].material`` or ``objects.0.material``) in the
    raw TOML data to the TOML literal ``value_text``, creating tables on the way."""
    try:
        parts = _split_key(key)
        value = parse_value(value_text)
    except ValueError as exc:
        raise SceneError(f"{file}: {key}: --set: {exc}") from None
    node = data
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        here = ".".join(str(p) for p in parts[: i + 1])
        if isinstance(part, int):
            if not isinstance(node, list) or not -len(node) <= part < len(node):
                raise SceneError(f"{file}: {key}: --set: {here} is not an existing array element")
        elif not isinstance(node, dict):
            raise SceneError(f"{file}: {key}: --set: {'.'.join(str(p) for p in parts[:i]) or 'top level'} is not a table")
        if i == 1 and parts[0] == "materials" and isinstance(node, dict) and part not in node:
            raise SceneError(f"{file}: {key}: --set: no material {part!r}{did_you_mean(part, node)} in the scene "
                             f"(materials: {', '.join(map(str, node)) or 'none'}); --set changes materials, the "
                             "scene file defines them")
        if last:
            node[part] = value
        else:
            if isinstance(node, dict) and part not in node:
                node[part] = {}
            node = node[part]


def _read_scene(top: Table, path: Path) -> Scene:
    if not top.data:
        raise top.error(None, "the scene is empty: it needs 'format = 1', a [camera] and at least one [[objects]]")
    first = next(iter(top.data))
    fmt = top.integer("format")
    if fmt != FORMAT:
        raise top.error("format", f"unsupported scene format {fmt}; this renderer reads format = {FORMAT}")
    if first != "format":
        raise top.error("format", "must be the first key of the file")
    description = top.string("description", "")
    output = _read_output(top.table("output"), top)
    camera = _read_camera(top.table("camera", required=True))
    mats_table = top.table("materials")
    materials = {}
    if mats_table is not None:
        for name in list(mats_table.data):
            materials[name] = _read_material(mats_table, name)
        mats_table.read |= set(mats_table.data)
    objects = tuple(_read_object(t, i, materials) for i, t in enumerate(top.tables("objects")))
    if not objects:
        raise top.error("objects", "the scene has no objects (add at least one [[objects]] table)")
    lights = tuple(_read_light(t) for t in top.tables("lights"))
    effects = _read_effects(top.table("effects"), top, lights)
    top.finish()
    return Scene(path, description, output, camera, materials, objects, lights, effects)


def _read_output(t: Table | None, top: Table) -> Output:
    t = t or Table({}, "output", top.file, top.base)
    width = t.integer("width", 640, min=1, max=16384)
    height = t.integer("height", 360, min=1, max=16384)
    ss = t.integer("supersampling", 1, min=1, max=8)
    background = t.vector("background", (0.0, 0.0, 0.0), min=0.0, max=limits.MAX_COLOUR)
    cull = t.boolean("cull_backfaces", True)
    samples = width * height * ss * ss
    if samples > limits.MAX_FRAME_SAMPLES:
        raise t.error("supersampling" if ss > 1 else "width", limits.limit_error(
            f"{width}x{height} at {ss}x{ss} samples per pixel: the frame's sample count", samples,
            "MAX_FRAME_SAMPLES", limits.MAX_FRAME_SAMPLES))
    t.finish()
    return Output(width, height, ss, background, cull)


def _read_camera(t: Table) -> CameraSpec:
    eye = t.vector("eye", min=-limits.MAX_COORDINATE, max=limits.MAX_COORDINATE)
    target = t.vector("target", (0.0, 0.0, 0.0), min=-limits.MAX_COORDINATE, max=limits.MAX_COORDINATE)
    up = t.vector("up", (0.0, 0.0, 1.0), min=-limits.MAX_COORDINATE, max=limits.MAX_COORDINATE, nonzero=True)
    fov = t.number("fov_y", 45.0, min=limits.MIN_FOV_DEGREES, lt=180.0)
    near = t.number("near", 0.01, min=limits.MIN_NEAR, max=limits.MAX_COORDINATE)
    far = t.number("far", 100.0, gt=0.0, max=limits.MAX_COORDINATE)
    t.finish()
    if near >= far:
        raise t.error("near", f"must be smaller than far ({near:g} >= {far:g})")
    if eye == target:
        raise t.error("target", "is the same point as the eye")
    f = [b - a for a, b in zip(eye, target)]
    cross = (f[1] * up[2] - f[2] * up[1], f[2] * up[0] - f[0] * up[2], f[0] * up[1] - f[1] * up[0])
    if math.sqrt(sum(c * c for c in cross)) <= 1e-9 * math.sqrt(sum(c * c for c in f)) * math.sqrt(sum(u * u for u in up)):
        raise t.error("up", "is parallel to the view direction (eye -> target)")
    return CameraSpec(eye, target, up, fov, near, far)


def _read_material(mats: Table, name: str) -> Material:
    value = mats.data[name]
    if not isinstance(value, dict):
        raise mats.error(name, f"must be a table ([materials.{name}]), got {_describe(value)}")
    t = Table(value, mats.where(name), mats.file, mats.base)
    albedo, colour = None, (0.8, 0.8, 0.8)
    if isinstance(t.data.get("albedo"), list):
        colour = t.vector("albedo", min=0.0, max=limits.MAX_COLOUR)
    else:
        albedo = t.path("albedo", None, what="albedo image")
    height = t.path("height", None, what="height image")
    depth = t.number("depth", 0.05, min=0.0)
    addressing = t.string("addressing", "repeat", choices=("repeat", "clamp"))
    uv_scale = t.number_or_vector("uv_scale", (1.0, 1.0), n=2, gt=0.0, max=limits.MAX_TILES)
    if depth * max(uv_scale) > limits.MAX_DEPTH_UV_SCALE:
        raise t.error("depth", limits.limit_error(f"depth * uv_scale ({depth:g} x {max(uv_scale):g})", f"{depth * max(uv_scale):g}",
                                                  "MAX_DEPTH_UV_SCALE", f"{limits.MAX_DEPTH_UV_SCALE:g}"))
    invert = t.boolean("invert", False)
    normal_map = t.path("normal_map", None, what="normal map image")
    specular = t.number("specular", 0.0, min=0.0, max=limits.MAX_COLOUR)
    shininess = t.number("shininess", 32.0, gt=0.0, max=limits.MAX_SHININESS)
    method = None
    method_name = t.string("method", "layered")
    params_t = t.table("params")
    params = dict(params_t.data) if params_t is not None else {}
    if height is not None:
        method = _check_method(t, method_name, params)
    elif t.has("method") or params_t is not None:
        raise t.error("method" if t.has("method") else "params", "a parallax method needs a 'height' image")
    t.finish()
    return Material(name, albedo, colour, height, depth, addressing, uv_scale, invert, normal_map, method,
                    specular, shininess)


def _check_method(t: Table, name: str, params: dict) -> MethodSpec:
    try:
        parallax.method_class(name)
    except parallax.UnknownMethodError as exc:
        raise t.error("method", str(exc)) from None
    try:
        parallax.get(name, **params)
    except parallax.ParallaxError as exc:
        msg = str(exc)
        m = re.search(r"parameter '([^']+)'", msg)
        key = f"params.{m.group(1)}" if m else "params"
        raise t.error(key, msg) from None
    return MethodSpec(name, dict(params))


def _read_object(t: Table, index: int, materials: dict) -> SceneObject:
    shape = t.string("shape", None, choices=tuple(SHAPES))
    obj = t.path("obj", None, what="OBJ file")
    if (shape is None) == (obj is None):
        raise t.error(None, "needs exactly one of 'shape' (" + ", ".join(SHAPES) + ") or 'obj' (a file path)")
    params = {}
    if shape is not None:
        for key, (kind, default) in SHAPES[shape].items():
            if kind == "number":
                params[key] = t.number(key, default, gt=0.0, max=limits.MAX_COORDINATE)
            elif kind == "number2":  # tiles: texture repeats across the plane
                params[key] = t.number_or_vector(key, default, n=2, gt=0.0, max=limits.MAX_TILES)
            else:
                params[key] = t.integer(key, default, min=_COUNT_MIN[key], max=_COUNT_MAX[key])
    name = t.string("name", f"{shape or Path(obj).stem}{index}")
    material = t.string("material")
    if material not in materials:
        known = ", ".join(materials) or "none defined"
        raise t.error("material", f"unknown material {material!r}{did_you_mean(material, materials)}; materials: {known}")
    translate = t.vector("translate", (0.0, 0.0, 0.0), min=-limits.MAX_COORDINATE, max=limits.MAX_COORDINATE)
    rotate = t.vector("rotate", (0.0, 0.0, 0.0), min=-360.0, max=360.0)
    scale = t.number_or_vector("scale", (1.0, 1.0, 1.0), n=3, gt=0.0, max=limits.MAX_COORDINATE)
    t.finish()
    return SceneObject(name, shape, params, obj, material, translate, rotate, scale)


def _read_light(t: Table) -> Light:
    kind = t.string("type", choices=("directional", "point"))
    direction = position = None
    if kind == "directional":
        direction = t.vector("direction", min=-limits.MAX_COORDINATE, max=limits.MAX_COORDINATE, nonzero=True)
    else:
        position = t.vector("position", min=-limits.MAX_COORDINATE, max=limits.MAX_COORDINATE)
    colour = t.vector("colour", (1.0, 1.0, 1.0), min=0.0, max=limits.MAX_COLOUR)
    intensity = t.number("intensity", 1.0, min=0.0, max=limits.MAX_INTENSITY)
    t.finish()
    return Light(kind, direction, position, colour, intensity)


def _read_effects(t: Table | None, top: Table, lights) -> dict:
    if t is None:
        return {}
    enabled = {}
    for name in t.data:
        if name not in EFFECTS:
            raise t.error(name, f"unknown effect{did_you_mean(name, EFFECTS)}; effects: {', '.join(EFFECTS)}")
    for name, module in EFFECTS.items():
        sub = t.switch(name)
        if sub is not None:
            enabled[name] = module.read_params(sub)
            sub.finish()
    t.finish()
    if "self_shadow" in enabled and "lighting" not in enabled:
        raise t.error("self_shadow", "needs effects.lighting (shadows darken the light that lighting adds)")
    if "lighting" in enabled and not lights:
        raise t.error("lighting", "needs at least one [[lights]] table")
    return enabled
