"""Distance-map bakers: the Euclidean map of Donnelly and the refined map of Romanyuk et al.

* :func:`bake_euclidean` (:mod:`.euclidean`) — distance to the nearest solid point;
* :func:`bake_refined` (:mod:`.refined`) — distance along the view directions that reach a point;
* :class:`DistanceMap` (:mod:`.distance_map`) — the baked array and what it was baked from;
* :func:`cached_bake` (:mod:`.cache`) — the on-disk cache every method goes through.

Grid, units, the safe constructions and the cache are described in ``docs/conventions.md``
("Distance maps").
"""

from .cache import cache_dir, cached_bake
from .distance_map import DistanceMap
from .euclidean import bake_euclidean
from .refined import bake_refined, direction_samples

__all__ = ["DistanceMap", "bake_euclidean", "bake_refined", "direction_samples", "cached_bake", "cache_dir"]
