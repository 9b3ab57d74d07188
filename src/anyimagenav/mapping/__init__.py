"""Bird's-eye-view maps: the grid, occupancy / explored / traversable layers,
the relevance map of Eq. 1-4, frontier extraction, odometry drift correction by scan
matching against the map, and a map picture.

Grid convention: ``row = floor((y - oy)/cell_m)``, ``col = floor((x - ox)/cell_m)``
with ``origin_xy_m = (ox, oy)`` the corner of cell (0, 0); see :mod:`anyimagenav.mapping.grid`.
"""

from anyimagenav.mapping.draw import draw_map
from anyimagenav.mapping.frontiers import (
    Frontier,
    FrontierConfig,
    extract_frontiers,
    frontier_cells,
    heading_deviation_deg,
)
from anyimagenav.mapping.grid import GridSpec, embed
from anyimagenav.mapping.occupancy import OccupancyMap, OccupancyMapConfig
from anyimagenav.mapping.relevance import (
    ProjectedCone,
    RelevanceGate,
    RelevanceGateConfig,
    RelevanceMap,
    RelevanceMapConfig,
    calibrate_rays,
    column_max_depth,
    cone_mask,
    fuse_confidence_weighted,
    gaussian_row_weights,
    project_relevance,
    row_weighted_max,
)
from anyimagenav.mapping.scan_match import (
    ScanMatchConfig,
    ScanMatcher,
    ScanMatchResult,
    ScanMatchStatus,
    planar_pose,
)
from anyimagenav.mapping.similarity import (
    best_match_and_mutual_nn,
    best_match_relevance,
    dense_relevance,
    mutual_nn_fraction,
    normalise_relevance,
    positional_relevance,
)

__all__ = [
    "Frontier",
    "FrontierConfig",
    "GridSpec",
    "OccupancyMap",
    "OccupancyMapConfig",
    "ProjectedCone",
    "RelevanceGate",
    "RelevanceGateConfig",
    "RelevanceMap",
    "RelevanceMapConfig",
    "ScanMatchConfig",
    "ScanMatchResult",
    "ScanMatchStatus",
    "ScanMatcher",
    "best_match_and_mutual_nn",
    "best_match_relevance",
    "calibrate_rays",
    "column_max_depth",
    "cone_mask",
    "dense_relevance",
    "draw_map",
    "embed",
    "extract_frontiers",
    "frontier_cells",
    "fuse_confidence_weighted",
    "gaussian_row_weights",
    "heading_deviation_deg",
    "mutual_nn_fraction",
    "normalise_relevance",
    "planar_pose",
    "positional_relevance",
    "project_relevance",
    "row_weighted_max",
]
