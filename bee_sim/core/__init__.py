"""The world's rules: numpy, with the step's loops compiled by numba; imports neither rclpy nor
torch (a test checks it)."""

from .actions import DO_NOTHING, GROOM_OFFLOAD, GROOM_RECHARGE, HARVEST, n_actions
from .features import BEE_FEATURES, FLOWER_FEATURES, BeeFeature, FlowerFeature
from .play import Actor, Turn, play
from .reach import in_reach, row_reaches
from .scenario import NO_FAILURE, Scenario, generate
from .score import Score
from .world import CAUSES, Observation, StepResult, World

__all__ = [
           "BEE_FEATURES",
           "CAUSES",
           "DO_NOTHING",
           "FLOWER_FEATURES",
           "GROOM_OFFLOAD",
           "GROOM_RECHARGE",
           "HARVEST",
           "NO_FAILURE",
           "Actor",
           "BeeFeature",
           "FlowerFeature",
           "Observation",
           "Scenario",
           "Score",
           "StepResult",
           "Turn",
           "World",
           "generate",
           "in_reach",
           "n_actions",
           "play",
           "row_reaches",
]
