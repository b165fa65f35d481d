"""Buildings: floor plans, the corridor graph and routes on it, the map importers (native,
HULOP MapService, ROS occupancy grids), the embedded default building, rasters and drawing.

Lazy face: see docs/architecture.md ("Package faces").
"""

from typing import TYPE_CHECKING

import lazy_loader  # type: ignore[import-untyped]

if TYPE_CHECKING:
    from pingnav.building.default import ROUTES as ROUTES
    from pingnav.building.default import default_building as default_building
    from pingnav.building.draw import draw_plan as draw_plan
    from pingnav.building.draw import save_figure as save_figure
    from pingnav.building.graph import CorridorGraph as CorridorGraph
    from pingnav.building.graph import Endpoint as Endpoint
    from pingnav.building.graph import GraphPath as GraphPath
    from pingnav.building.graph import connected_components as connected_components
    from pingnav.building.graph import disconnected_parts as disconnected_parts
    from pingnav.building.hulop import is_hulop_file as is_hulop_file
    from pingnav.building.hulop import load_hulop as load_hulop
    from pingnav.building.io import load_map as load_map
    from pingnav.building.model import LANDMARK_TYPES as LANDMARK_TYPES
    from pingnav.building.model import Beacon as Beacon
    from pingnav.building.model import Floor as Floor
    from pingnav.building.model import FloorPlan as FloorPlan
    from pingnav.building.model import Landmark as Landmark
    from pingnav.building.model import LandmarkType as LandmarkType
    from pingnav.building.model import Link as Link
    from pingnav.building.model import LinkKind as LinkKind
    from pingnav.building.model import Node as Node
    from pingnav.building.model import Obstacle as Obstacle
    from pingnav.building.native import dumps as dumps
    from pingnav.building.native import load_native as load_native
    from pingnav.building.native import save_native as save_native
    from pingnav.building.occupancy import load_occupancy_grid as load_occupancy_grid
    from pingnav.building.raster import FloorRaster as FloorRaster
    from pingnav.building.raster import floor_rasters as floor_rasters
    from pingnav.building.route import FloorChange as FloorChange
    from pingnav.building.route import NearbyLandmark as NearbyLandmark
    from pingnav.building.route import Route as Route
    from pingnav.building.route import RouteOptions as RouteOptions
    from pingnav.building.route import Turn as Turn
    from pingnav.building.route import TurnKind as TurnKind
    from pingnav.building.route import Waypoint as Waypoint
    from pingnav.building.route import describe as describe
    from pingnav.building.route import plan_route as plan_route
    from pingnav.building.route import spoken_distance as spoken_distance
    from pingnav.building.route import wrap_angle as wrap_angle

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "model": [
            "Beacon",
            "Floor",
            "FloorPlan",
            "Landmark",
            "LandmarkType",
            "LANDMARK_TYPES",
            "Link",
            "LinkKind",
            "Node",
            "Obstacle",
        ],
        "graph": [
            "CorridorGraph",
            "Endpoint",
            "GraphPath",
            "connected_components",
            "disconnected_parts",
        ],
        "route": [
            "FloorChange",
            "NearbyLandmark",
            "Route",
            "RouteOptions",
            "Turn",
            "TurnKind",
            "Waypoint",
            "describe",
            "plan_route",
            "spoken_distance",
            "wrap_angle",
        ],
        "io": [
            "load_map",
        ],
        "default": [
            "ROUTES",
            "default_building",
        ],
        "native": [
            "dumps",
            "load_native",
            "save_native",
        ],
        "hulop": [
            "is_hulop_file",
            "load_hulop",
        ],
        "occupancy": [
            "load_occupancy_grid",
        ],
        "raster": [
            "FloorRaster",
            "floor_rasters",
        ],
        "draw": [
            "draw_plan",
            "save_figure",
        ],
    },
)
