"""Sensing: simulated phone sensors (pedometer, heading, BLE), the path-loss model, a
particle-filter localizer on the floor plan, and the path-loss fit on real scans."""

from pingnav.sensing.ble import BeaconArrays, BleScan, PathLossModel, beacon_arrays, floors_apart
from pingnav.sensing.particle_filter import (
    Localizer,
    LocalizerConfig,
    ParticleSet,
    TrackResult,
    track_walk,
)
from pingnav.sensing.phone import PhoneSensors, SensorConfig, SensorFrame, WalkTrace, route_walk

__all__ = [
    "BeaconArrays",
    "BleScan",
    "Localizer",
    "LocalizerConfig",
    "ParticleSet",
    "PathLossModel",
    "PhoneSensors",
    "SensorConfig",
    "SensorFrame",
    "TrackResult",
    "WalkTrace",
    "beacon_arrays",
    "floors_apart",
    "route_walk",
    "track_walk",
]
