"""The one index of the observation's feature axes (Table 3), shared by every layer.

`obs.bee[..., BeeFeature.ENERGY]` and `obs.tasks[..., FlowerFeature.T_MAX]` name a column
the same way in the world, the policies, the learners, the MILP and the nodes.
"""

from __future__ import annotations

from enum import IntEnum


class BeeFeature(IntEnum):
    """Columns of `Observation.bee`: position, load and energy as shares, failure, time.

    The first six are Table 3's. STEPS_LEFT is ours: t / T alone does not say how many steps
    a share of T is, so a policy that serves every horizon cannot tell whether a window of
    0.05 T holds one pass of its flower or three (docs/rules.md, Observation)."""
    X = 0            # column / (g - 1)
    Y = 1            # row / (g - 1)
    LOAD = 2         # pollen carried / capacity
    TERMINATED = 3   # 1 once the bee has failed
    ENERGY = 4       # energy / E_max
    TIME = 5         # t / T
    STEPS_LEFT = 6   # min(T - t, S) / S, S = env.steps_left_scale steps


class FlowerFeature(IntEnum):
    """Columns of `Observation.tasks` and `Observation.orphans`."""
    X = 0            # column / (g - 1)
    Y = 1            # row / (g - 1)
    HARVESTED = 2    # 1 once harvested
    T_MIN = 3        # t_min / T
    T_MAX = 4        # t_max / T
    PRIORITY = 5     # rho_j
    HARD = 6         # w_j: 1 for a hard deadline
    URGENCY = 7      # u_j of sec. 4.5
    IN_REACH = 8     # h_j: the bee can harvest it this step


BEE_FEATURES: tuple[str, ...] = tuple(f.name.lower() for f in BeeFeature)
FLOWER_FEATURES: tuple[str, ...] = tuple(f.name.lower() for f in FlowerFeature)
