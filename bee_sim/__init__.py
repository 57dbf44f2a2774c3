"""bee_sim: the bee-foraging world of the HDRL paper, as a library and a ROS 2 service.

`bee_sim.parallel_env(**kwargs)` makes the PettingZoo Parallel environment, as PettingZoo
environments expose theirs; `bee_sim.core` holds the rules.
"""

__version__ = "0.1.0"


def parallel_env(**kwargs):
    """The PettingZoo Parallel API environment (see bee_sim.env.BeeForagingEnv)."""
    from .env import BeeForagingEnv
    return BeeForagingEnv(**kwargs)


def __getattr__(name):
    if name == "BeeForagingEnv":
        from .env import BeeForagingEnv
        return BeeForagingEnv
    raise AttributeError(name)
