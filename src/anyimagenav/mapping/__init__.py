"""Bird's-eye-view maps: the grid, occupancy / explored / traversable layers,
the relevance map of Eq. 1-4, frontier extraction and a map picture.

Grid convention: ``row = floor((y - oy)/cell_m)``, ``col = floor((x - ox)/cell_m)``
with ``origin_xy_m = (ox, oy)`` the corner of cell (0, 0); see :mod:`anyimagenav.mapping.grid`.
"""

from anyimagenav.mapping.grid import GridSpec, embed
from anyimagenav.mapping.occupancy import OccupancyMap, OccupancyMapConfig

__all__ = [
    "GridSpec",
    "OccupancyMap",
    "OccupancyMapConfig",
    "embed",
]
