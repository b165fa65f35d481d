"""Dynamics models of walkers (paper Sec. 3.2 and the appendix): the step interface, the
baselines and the LSTM, the model registry, transitions, rollouts and their evaluation.

Lazy face: see docs/architecture.md ("Package faces").
"""

from typing import TYPE_CHECKING

import lazy_loader  # type: ignore[import-untyped]

if TYPE_CHECKING:
    from pingnav.dynamics.base import MODEL_NAMES as MODEL_NAMES
    from pingnav.dynamics.base import DynamicsModel as DynamicsModel
    from pingnav.dynamics.base import State as State
    from pingnav.dynamics.base import load_model as load_model
    from pingnav.dynamics.base import make_model as make_model
    from pingnav.dynamics.base import repeat_state as repeat_state
    from pingnav.dynamics.base import save_model as save_model
    from pingnav.dynamics.base import take_state as take_state
    from pingnav.dynamics.baselines import ConstantVelocity as ConstantVelocity
    from pingnav.dynamics.baselines import Kalman as Kalman
    from pingnav.dynamics.baselines import KalmanConfig as KalmanConfig
    from pingnav.dynamics.baselines import Linear as Linear
    from pingnav.dynamics.baselines import LinearConfig as LinearConfig
    from pingnav.dynamics.contract import ModelContractError as ModelContractError
    from pingnav.dynamics.contract import check_model as check_model
    from pingnav.dynamics.evaluate import make_windows as make_windows
    from pingnav.dynamics.evaluate import predict_windows as predict_windows
    from pingnav.dynamics.evaluate import window_errors as window_errors
    from pingnav.dynamics.lstm import LSTMConfig as LSTMConfig
    from pingnav.dynamics.lstm import LSTMModel as LSTMModel
    from pingnav.dynamics.lstm import LSTMReparam as LSTMReparam
    from pingnav.dynamics.lstm import LSTMVelocity as LSTMVelocity
    from pingnav.dynamics.registry import KINDS as KINDS
    from pingnav.dynamics.registry import model_class as model_class
    from pingnav.dynamics.rollout import Cursor as Cursor
    from pingnav.dynamics.rollout import History as History
    from pingnav.dynamics.rollout import Prediction as Prediction
    from pingnav.dynamics.rollout import rollout as rollout
    from pingnav.dynamics.rollout import rollout_from as rollout_from
    from pingnav.dynamics.rollout import warm_start as warm_start
    from pingnav.dynamics.spec import SPACES as SPACES
    from pingnav.dynamics.spec import STEP_SIZE as STEP_SIZE
    from pingnav.dynamics.spec import FeatureSpec as FeatureSpec
    from pingnav.dynamics.spec import ModelError as ModelError
    from pingnav.dynamics.spec import SurroundingsEncoder as SurroundingsEncoder
    from pingnav.dynamics.transitions import Segment as Segment
    from pingnav.dynamics.transitions import TransitionSet as TransitionSet
    from pingnav.dynamics.transitions import build_transitions as build_transitions
    from pingnav.dynamics.transitions import make_segment as make_segment
    from pingnav.dynamics.transitions import step_inputs as step_inputs

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "base": [
            "DynamicsModel",
            "State",
            "MODEL_NAMES",
            "make_model",
            "save_model",
            "load_model",
            "repeat_state",
            "take_state",
        ],
        "spec": [
            "FeatureSpec",
            "ModelError",
            "SurroundingsEncoder",
            "STEP_SIZE",
            "SPACES",
        ],
        "registry": [
            "KINDS",
            "model_class",
        ],
        "transitions": [
            "Segment",
            "TransitionSet",
            "build_transitions",
            "make_segment",
            "step_inputs",
        ],
        "contract": [
            "ModelContractError",
            "check_model",
        ],
        "rollout": [
            "Cursor",
            "History",
            "Prediction",
            "rollout",
            "rollout_from",
            "warm_start",
        ],
        "evaluate": [
            "make_windows",
            "predict_windows",
            "window_errors",
        ],
        "baselines": [
            "ConstantVelocity",
            "Kalman",
            "KalmanConfig",
            "Linear",
            "LinearConfig",
        ],
        "lstm": [
            "LSTMConfig",
            "LSTMModel",
            "LSTMReparam",
            "LSTMVelocity",
        ],
    },
)
