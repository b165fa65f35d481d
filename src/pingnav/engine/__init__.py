"""The guided-walk engine: one walk stepped a tick at a time (:mod:`.walk`), many walks
in lockstep whose planners decide together (:mod:`.batch`), and the simulated study
cohort (:mod:`.cohort`, imported on its own: it brings in the NavCog policy, the sensors
and the walkers)."""

from pingnav.engine.batch import run_lockstep
from pingnav.engine.walk import GuidedWalk, InstructionEvent, WalkConfig, WalkLog

__all__ = ["GuidedWalk", "InstructionEvent", "WalkConfig", "WalkLog", "run_lockstep"]
