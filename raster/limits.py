"""Resource limits: every size an input can ask for, checked before anything is allocated.

The budget is that no input the validators accept makes a command use more than
:data:`MEMORY_BUDGET_BYTES` (4 GiB) or run for more than a few minutes on a 2-core machine.  Each
limit below is enforced where the value is read, and the error names the limit (its constant and its
value), so a user who hits one knows it is a documented cap and not a bug.  The per-item costs that
set each cap are stated next to it; ``docs/conventions.md`` ("Resource limits") lists them for users.

Everything here is plain data: the module imports nothing, so every layer (``raster``, ``parallax``,
``renderer``) may use it.
"""

from __future__ import annotations

__all__ = [
    "MEMORY_BUDGET_BYTES", "MAX_FRAME_SAMPLES", "MAX_IMAGE_PIXELS", "MAX_SCENE_BYTES", "MAX_SCENE_NESTING",
    "MAX_SUBDIVISIONS", "MAX_MESH_TRIANGLES", "MAX_OBJ_BYTES", "MAX_LAYERS", "MAX_DIRECTIONS", "MAX_STEPS", "MAX_BINS",
    "MAX_BAKE_VOXELS",
    "MAX_BAKE_DOMAIN_VOXELS", "MAX_BAKE_PATCHES", "MAX_BAKE_TABLE_BYTES",
    "MAX_MAP_FILE_BYTES", "MAX_MAP_ARRAY_BYTES", "MAX_DEPTH_UV_SCALE", "MAX_TILES", "MAX_COLOUR", "MAX_INTENSITY",
    "MAX_SHININESS", "MAX_COORDINATE", "MIN_NEAR", "MIN_FOV_DEGREES", "limit_error",
]

#: The memory no accepted input may exceed (peak resident set of one command).
MEMORY_BUDGET_BYTES = 4 << 30

#: Samples of one frame: ``width * height * supersampling**2``.  A frame costs about 110 bytes per
#: sample with no effects (fragment buffers, visibility buffer, counters, image) and about 500 with
#: every effect on (measured on sunken.toml: lighting, self-shadow, silhouette, depth offset, mipmaps,
#: with counters and a heat map written: 2.1 GB at 2^22 samples).  2^22 samples (2048 x 2048, or
#: 1024 x 1024 at 2 x 2 supersampling) keeps that worst case near half the budget.
MAX_FRAME_SAMPLES = 1 << 22

#: Pixels an input image (texture, height map, normal map) may declare, checked from its header
#: before it is decoded: 4096 x 4096.  A height map costs about 40 bytes per texel (float64 heights
#: plus the exact method's max-mip pyramid), an albedo about 24 (float32 RGBA plus mip levels).
MAX_IMAGE_PIXELS = 1 << 24

#: Bytes of one scene file (a scene is a few kilobytes of TOML).
MAX_SCENE_BYTES = 1 << 20

#: Nesting depth of tables and arrays in a scene file (a scene needs 4).
MAX_SCENE_NESTING = 32

#: Quads per edge of a subdivided plane; 1024 gives 2 M triangles.
MAX_SUBDIVISIONS = 1024

#: Triangles of one mesh (about 200 bytes each through transform, clipping and setup).
MAX_MESH_TRIANGLES = 1 << 22

#: Bytes of one OBJ file (read whole, then parsed line by line: about 25x its size in Python objects
#: at worst, so 64 MiB stays near 1.6 GiB).
MAX_OBJ_BYTES = 64 << 20

#: Layers (march samples) a layered method may take per ray; 1024 layers over a full frame of rays
#: take seconds, not minutes.
MAX_LAYERS = 1024

#: Direction samples of the paper's hemisphere refined bake (its time grows linearly with them:
#: about 18 s per 64 directions on a 512 x 512 x 41 map and 2 cores, so 256 stay near 1.5 minutes,
#: and near 4 minutes at MAX_BAKE_VOXELS).
MAX_DIRECTIONS = 256

#: Steps one ray may take in a distance-map method: map steps (``iterations``) and finish steps
#: (``finish``, or ``iterations`` in adaptive mode).  On the bundled reliefs rays stop within about
#: 1300 steps up to 89 degrees (the adaptive sweeps use 256); only rays within a few thousandths of
#: the horizon over flat ground need more, and stop at the cap, short of the surface and safe.  The
#: cap bounds a frame's time at about 709k x 4096 steps.
MAX_STEPS = 4096

#: Direction bins one batch of rays may use (``refined``'s ``max_bins``): each bin is a map of up
#: to MAX_BAKE_VOXELS bytes (uint8), so 64 bins stay within 2 GiB (rays over the whole hemisphere
#: up to 85 degrees need about 60 bins of 10 degrees).
MAX_BINS = 64

#: Voxels of one baked distance map (2^25: 1024 x 1024 x 32).  A bake holds about 12 bytes per voxel
#: of float32 working arrays, 400 MiB at the cap; a refined map keeps up to 32 uint8 bins beside it.
MAX_BAKE_VOXELS = 1 << 25

#: Voxels of a bake's working domain: the map padded around the tile with the band in which a
#: voxel's nearest solid (or free) cell, or the paper's direction lines, can lie (the Euclidean
#: textbook map and the paper's refined map run an exact EDT over it, about 14 bytes a voxel at
#: once, plus 8 for the bounds kept).  A deeper relief gets a narrower band than it asks for; the
#: values then stop at the band's width, which keeps them lower bounds (``parallax/bakers``).
MAX_BAKE_DOMAIN_VOXELS = 1 << 26

#: Height-map patches (texel cells, the tile and its band) of the safe Euclidean bake's box
#: distances: about 24 bytes each (float64 maxima, one float64 layer, float32 temporaries).
MAX_BAKE_PATCHES = 1 << 25

#: Bytes of the patch-maximum table a direction-bin bake tests its intervals with (uint16 planes of
#: the padded patches, ``parallax/bakers/cone.py``): a larger height map gets fewer levels (shorter
#: intervals, lower values: still lower bounds).  A 1024^2 map takes all 36 planes, 81 MiB.
MAX_BAKE_TABLE_BYTES = 1 << 28

#: Size of a distance-map cache or ``.npz`` file on disk, and the uncompressed size of any one
#: array inside it (read from the zip directory before decompressing, so a zip bomb is refused).
MAX_MAP_FILE_BYTES = 2 << 30
MAX_MAP_ARRAY_BYTES = 2 << 30

#: Relief depth times uv scale (the height of the relief in texels per texture repeat is this times
#: the texture's width).  Beyond it the ray offsets overflow the samplers' index range.
MAX_DEPTH_UV_SCALE = 1e4

#: Texture repeats across one object (``tiles``); beyond it a float32 texture coordinate has no
#: sub-texel precision left.
MAX_TILES = 1e4

#: Caps on scene colours (albedo, light colour, background, ambient, specular), light intensities
#: and the specular exponent, so that no product of them overflows float32 (3.4e38) on the way to
#: a pixel: colour <= 1e3, intensity <= 1e6, and a point light's 1/d^2 clipped at d^2 >= 1e-12 gives
#: at most 1e21, which leaves seventeen orders of magnitude to spare.
MAX_COLOUR = 1e3
MAX_INTENSITY = 1e6
MAX_SHININESS = 1e4

#: Caps on positions, offsets and scales in world units (|x| <= 1e6), and on the near plane
#: (>= 1e-6), so that camera and transform products stay finite and depth keeps some precision.
MAX_COORDINATE = 1e6
MIN_NEAR = 1e-6
#: The narrowest vertical field of view, degrees: below it the projection's 1/tan(fov/2) overflows
#: toward the float range (at 1e-320 degrees it is infinite).
MIN_FOV_DEGREES = 1e-3


def limit_error(what: str, value, name: str, limit) -> str:
    """The message for a value over a limit: ``"what is VALUE, over the limit NAME = LIMIT"``."""
    return f"{what} is {value}, over the limit {name} = {limit} (raster/limits.py)"
