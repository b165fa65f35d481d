"""Instruction policies: the interface, a route tracker, and NavCog3's rule policy."""

from pingnav.planning.base import Leg, Observation, Policy, RouteTracker, Step, TrackPoint
from pingnav.planning.navcog import DEFAULT_CONFIG, NavCogConfig, NavCogPolicy

__all__ = [
    "DEFAULT_CONFIG",
    "Leg",
    "NavCogConfig",
    "NavCogPolicy",
    "Observation",
    "Policy",
    "RouteTracker",
    "Step",
    "TrackPoint",
]
