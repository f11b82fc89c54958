"""Geometry for the planners: personal spaces, group spaces, point-polygon distances.

Pure vectorised numpy functions on ``(..., 2)`` arrays in metres.
"""

from planners.geometry.egg import egg_angles, egg_boundary, personal_space
from planners.geometry.hull import convex_hull_space, group_hull_spaces, pad_polygons
from planners.geometry.polygon import signed_distance

__all__ = [
    "convex_hull_space",
    "egg_angles",
    "egg_boundary",
    "group_hull_spaces",
    "pad_polygons",
    "personal_space",
    "signed_distance",
]
