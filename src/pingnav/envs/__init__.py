"""Gymnasium environments of pingnav.

Importing this package registers ``pingnav/Navigation-v0``
(:class:`pingnav.envs.navigation.NavigationEnv`, keyword arguments passed through
``gymnasium.make``); registering twice is avoided, so the import may be repeated or
reloaded.
"""

from __future__ import annotations

from typing import Any

import gymnasium

NAVIGATION_ID = "pingnav/Navigation-v0"
"""The id of the navigation environment."""

if NAVIGATION_ID not in gymnasium.registry:
    gymnasium.register(id=NAVIGATION_ID, entry_point="pingnav.envs.navigation:NavigationEnv")

__all__ = ["NAVIGATION_ID", "NavigationEnv"]


def __getattr__(name: str) -> Any:
    if name == "NavigationEnv":  # imported on first use: the simulator is heavy to import
        from pingnav.envs.navigation import NavigationEnv

        return NavigationEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
