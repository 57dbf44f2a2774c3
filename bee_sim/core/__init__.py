"""The world's rules, pure numpy: imports neither rclpy nor torch (a test checks it)."""

from .actions import DO_NOTHING, GROOM_OFFLOAD, GROOM_RECHARGE, HARVEST, n_actions
from .reach import in_reach, row_reaches
from .scenario import NO_FAILURE, Scenario, generate
from .score import Score
from .world import BEE_FEATURES, CAUSES, FLOWER_FEATURES, Observation, StepResult, World

__all__ = ["DO_NOTHING", "GROOM_OFFLOAD", "GROOM_RECHARGE", "HARVEST", "n_actions", "in_reach",
           "row_reaches", "NO_FAILURE", "Scenario", "generate", "Score", "BEE_FEATURES",
           "CAUSES", "FLOWER_FEATURES", "Observation", "StepResult", "World"]
