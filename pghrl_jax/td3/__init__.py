"""TD3 learner: config, networks, losses, replay, normaliser, compiled training, evaluation.

Public entry points: ``td3_preset`` / ``TD3Config``, ``train`` -> ``TrainResult``,
``evaluate`` (``prepare_evaluate`` compiles one ahead), ``MemberGroup`` (several variants in one program) and ``TrainingDiverged``.
"""

from pghrl_jax.td3.config import PRESETS, TD3Config, td3_preset
from pghrl_jax.td3.errors import TrainingDiverged
from pghrl_jax.td3.evaluate import evaluate, prepare_evaluate
from pghrl_jax.td3.state import TrainResult
from pghrl_jax.td3.train import MemberGroup, stack_group_params, train

__all__ = [
    "PRESETS",
    "MemberGroup",
    "TD3Config",
    "TrainResult",
    "TrainingDiverged",
    "evaluate",
    "prepare_evaluate",
    "stack_group_params",
    "td3_preset",
    "train",
]
