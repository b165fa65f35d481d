"""The guided-walk engine: one walk stepped a tick at a time (:mod:`.walk`), and many
walks in lockstep whose planners decide together (:mod:`.batch`)."""

from pingnav.engine.batch import run_lockstep
from pingnav.engine.walk import GuidedWalk, InstructionEvent, WalkConfig, WalkLog

__all__ = ["GuidedWalk", "InstructionEvent", "WalkConfig", "WalkLog", "run_lockstep"]
