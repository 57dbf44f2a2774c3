"""The primitive actions of one bee (Table 2), as integers.

An action is `DO_NOTHING`, `GROOM_OFFLOAD`, `GROOM_RECHARGE`, or `HARVEST + k`: harvest the
flower in slot k of the bee's task set, as listed in its observation.
"""

DO_NOTHING = 0
GROOM_OFFLOAD = 1
GROOM_RECHARGE = 2
HARVEST = 3  # first harvest action; HARVEST + k targets task slot k

NAMES = ("DO_NOTHING", "GROOM_OFFLOAD", "GROOM_RECHARGE", "HARVEST")


def n_actions(max_tasks: int) -> int:
    """Size of a bee's action space: three fixed actions plus one per task slot (sec. 4.1)."""
    return HARVEST + max_tasks


def describe(action: int) -> str:
    return NAMES[action] if action < HARVEST else f"HARVEST[{action - HARVEST}]"
