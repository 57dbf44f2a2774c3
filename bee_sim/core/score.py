"""The score of an episode: what the paper's tables report, kept apart from the reward."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any


@dataclass(frozen=True)
class Score:
    pollen: float                 # pollen stored by the bees (overflow excluded)
    pollen_available: float       # sum of p_j over the scenario
    pollen_lost: float            # pollen harvested beyond capacity (missed offloads)
    flowers: int                  # flowers harvested
    flowers_total: int
    hard_in_window: int           # hard-deadline flowers harvested inside their window
    hard_total: int
    priorities: tuple[float, ...]
    priority_harvested: tuple[int, ...]   # per priority level, as `priorities`
    priority_available: tuple[int, ...]
    failures_stochastic: int
    failures_energy: int
    failures_lost: int            # agents that stopped answering (the ROS 2 service)
    orphans: int                  # unharvested tasks left by failed bees
    orphans_adopted: int
    orphans_harvested: int
    claims_rejected: int          # winning claims dropped because the task set was full
    invalid_actions: int
    late_harvests: int            # harvests of hard flowers outside their window (no yield)
    unreachable: int              # flowers no bee's row can reach
    reward: float                 # summed reward of all bees (for learners, not a score)
    steps: int

    @property
    def hd_percent(self) -> float:
        """HD%: hard-deadline flowers harvested in their window, as % of hard flowers."""
        return 100.0 * self.hard_in_window / self.hard_total if self.hard_total else 0.0

    @property
    def efficiency(self) -> float:
        """Harvest efficiency: pollen harvested as % of the pollen available (Table 7)."""
        return 100.0 * self.pollen / self.pollen_available if self.pollen_available else 0.0

    @property
    def failures(self) -> int:
        return self.failures_stochastic + self.failures_energy + self.failures_lost

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["priorities"] = list(self.priorities)
        out["priority_harvested"] = list(self.priority_harvested)
        out["priority_available"] = list(self.priority_available)
        out.update(hd_percent=self.hd_percent, efficiency=self.efficiency,
                   failures=self.failures)
        return out

    def summary(self) -> str:
        """A few human lines, as the command line prints them."""
        per = ", ".join(f"{p:g}: {h}/{a}" for p, h, a in
                        zip(self.priorities, self.priority_harvested, self.priority_available,
                            strict=True))
        return "\n".join([
            (f"pollen      {self.pollen:.1f} of {self.pollen_available:.0f} "
             f"({self.efficiency:.1f}% efficiency, {self.pollen_lost:.1f} lost to overflow)"),
            (f"flowers     {self.flowers} of {self.flowers_total} harvested "
             f"(by priority {per}; {self.unreachable} unreachable)"),
            (f"HD%         {self.hd_percent:.1f} ({self.hard_in_window} of {self.hard_total} "
             f"hard flowers in window; {self.late_harvests} late attempts)"),
            (f"failures    {self.failures} (stochastic {self.failures_stochastic}, energy "
             f"{self.failures_energy}, lost {self.failures_lost})"),
            (f"orphans     {self.orphans} tasks orphaned, {self.orphans_adopted} adopted, "
             f"{self.orphans_harvested} of those harvested"),
            (f"actions     {self.invalid_actions} invalid; {self.steps} steps; "
             f"reward {self.reward:.1f}"),
        ])
