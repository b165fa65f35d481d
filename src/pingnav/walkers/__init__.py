"""Simulated blind walkers: profiles of what differs between users, populations of them,
and the walker that reacts to instructions in a building."""

from pingnav.walkers.config import WalkerConfig
from pingnav.walkers.profile import (
    ProfileError,
    WalkerProfile,
    sample_population,
    sample_profile,
)
from pingnav.walkers.walker import (
    EventKind,
    Walker,
    WalkerEvent,
    WalkerMode,
    floors_between,
    shared_rasters,
)

__all__ = [
    "EventKind",
    "ProfileError",
    "Walker",
    "WalkerConfig",
    "WalkerEvent",
    "WalkerMode",
    "WalkerProfile",
    "floors_between",
    "sample_population",
    "sample_profile",
    "shared_rasters",
]
