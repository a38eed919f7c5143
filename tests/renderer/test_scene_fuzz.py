"""Random mutations of valid scenes never give a traceback: a Scene or a one-line SceneError."""

import copy
import json
import math
import tomllib

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from renderer.scene import Scene, SceneError, parse_scene

from renderer_helpers import BUNDLED, SCENES

BASES = [tomllib.loads(p.read_text()) for p in BUNDLED]


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def to_toml(data: dict) -> str:
    """Top-level keys, each as ``key = inline value`` (inline tables and arrays nest any depth)."""
    return "\n".join(f"{json.dumps(str(k))} = {_toml_value(v)}" for k, v in data.items()) + "\n"


values = st.one_of(
    st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
    st.sampled_from(["", "plane", "cube", "sphere", "layered", "exact", "clamp", "repeat", "nope", "textures/x.png",
                     "textures/bricks_ambientcg/Bricks076C_height.png", "point", "directional"]),
    # Fresh containers each draw (st.just would hand out one shared object that later mutations edit).
    st.lists(st.floats(-5, 5), max_size=4), st.builds(dict), st.builds(lambda: [{}]),
)
names = st.sampled_from(["width", "height", "depth", "method", "params", "shape", "material", "eye", "up", "albedo",
                         "height", "invert", "uv_scale", "rotate", "scale", "type", "direction", "position",
                         "lighting", "self_shadow", "penumbra", "samples", "max_layers", "format", "widht", "x"])


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


@st.composite
def mutated(draw):
    data = copy.deepcopy(draw(st.sampled_from(BASES)))
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(data) if p]
        path = draw(st.sampled_from(paths))
        parent = data
        for part in path[:-1]:
            parent = parent[part]
        action = draw(st.sampled_from(["set", "delete", "add"]))
        if action == "set":
            parent[path[-1]] = draw(values)
        elif action == "delete":
            del parent[path[-1]]
        elif isinstance(parent, dict):
            parent[draw(names)] = draw(values)
        if not data:
            break
    return data


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_mutated_scenes_validate_or_fail_in_one_line(data):
    text = to_toml(data)
    try:
        scene = parse_scene(text, file="fuzz.toml", base=SCENES)
    except SceneError as exc:
        msg = str(exc)
        assert msg.startswith("fuzz.toml: ") and "\n" not in msg
        assert msg.count(": ") >= 2
    else:
        assert isinstance(scene, Scene)


def test_serializer_round_trips_every_bundled_scene():
    for base in BASES:
        assert tomllib.loads(to_toml(base)) == base
        parse_scene(to_toml(base), file="x.toml", base=SCENES)
