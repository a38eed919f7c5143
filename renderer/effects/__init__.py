"""Effects a scene may ask for, one module each (Mitsuba style: the docstring is the parameter table).

Each module declares the counters it bumps and provides ``Params`` and ``read_params(table)`` (the
scene reader's factory: defaults sit next to the read, unknown keys fail with the known ones).  A
scene that does not name an effect never imports its work into the pipeline: the stage is not
built, allocates nothing and bumps no counter.  Supersampling is an output setting
(``output.supersampling``), implemented in :mod:`renderer.effects.supersample`.
"""

from . import depth_offset, lighting, mipmap, self_shadow, silhouette

#: Effect name (the key under ``[effects]``) -> module.
EFFECTS = {
    "lighting": lighting,
    "self_shadow": self_shadow,
    "mipmap": mipmap,
    "depth_offset": depth_offset,
    "silhouette": silhouette,
}

__all__ = ["EFFECTS"]
