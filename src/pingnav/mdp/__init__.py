"""The walker's MDP (paper Sec. 3): poses, the instruction vocabulary and its speech text,
ego-centric features, the reparameterization of motion, the reward, and the interfaces a
guided walk is built on (observation, policy, speech channel).

Lazy face: see docs/architecture.md ("Package faces").
"""

from typing import TYPE_CHECKING

import lazy_loader  # type: ignore[import-untyped]

if TYPE_CHECKING:
    from pingnav.mdp.actions import ENCODING_SIZE as ENCODING_SIZE
    from pingnav.mdp.actions import SILENCE as SILENCE
    from pingnav.mdp.actions import Direction as Direction
    from pingnav.mdp.actions import Instruction as Instruction
    from pingnav.mdp.actions import InstructionType as InstructionType
    from pingnav.mdp.actions import decode as decode
    from pingnav.mdp.actions import encode_batch as encode_batch
    from pingnav.mdp.features import EgoBins as EgoBins
    from pingnav.mdp.features import EgoFeatures as EgoFeatures
    from pingnav.mdp.guidance import InstructionEvent as InstructionEvent
    from pingnav.mdp.guidance import Observation as Observation
    from pingnav.mdp.guidance import Policy as Policy
    from pingnav.mdp.guidance import SpeechChannel as SpeechChannel
    from pingnav.mdp.reparam import integrate as integrate
    from pingnav.mdp.reparam import reparameterize as reparameterize
    from pingnav.mdp.reparam import wrap as wrap
    from pingnav.mdp.reward import RewardConfig as RewardConfig
    from pingnav.mdp.reward import RouteReward as RouteReward
    from pingnav.mdp.reward import next_waypoint_index as next_waypoint_index
    from pingnav.mdp.state import Pose as Pose
    from pingnav.mdp.vocabulary import PLANNER_VOCABULARY as PLANNER_VOCABULARY
    from pingnav.mdp.vocabulary import instruction_of as instruction_of
    from pingnav.mdp.vocabulary import nearest_index as nearest_index
    from pingnav.mdp.vocabulary import next_floor as next_floor
    from pingnav.mdp.vocabulary import realize as realize

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "state": [
            "Pose",
        ],
        "actions": [
            "Direction",
            "ENCODING_SIZE",
            "Instruction",
            "InstructionType",
            "SILENCE",
            "decode",
            "encode_batch",
        ],
        "guidance": [
            "InstructionEvent",
            "Observation",
            "Policy",
            "SpeechChannel",
        ],
        "features": [
            "EgoBins",
            "EgoFeatures",
        ],
        "reparam": [
            "integrate",
            "reparameterize",
            "wrap",
        ],
        "reward": [
            "RewardConfig",
            "RouteReward",
            "next_waypoint_index",
        ],
        "vocabulary": [
            "PLANNER_VOCABULARY",
            "instruction_of",
            "nearest_index",
            "next_floor",
            "realize",
        ],
    },
)
