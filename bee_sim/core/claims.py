"""Who adopts an orphan: the one contention rule, shared by the world and the retask node.

Each bee may score each listed orphan in [0, 1]; a score above the threshold asks to adopt it.
The highest score wins; ties go to the lower bee id. NaN never claims.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

NO_WINNER = -1


def resolve_claims(scores: np.ndarray, active: np.ndarray, listed: np.ndarray,
                   threshold: float) -> np.ndarray:
    """Winning bee per orphan slot, or NO_WINNER.

    scores (..., N, O) claim scores; active (..., N) bees that may adopt; listed (..., O)
    slots that hold an orphan. Leading axes are batch axes.
    """
    eligible = (scores > threshold) & active[..., :, None] & listed[..., None, :]
    winner = np.where(eligible, scores, -np.inf).argmax(axis=-2)  # first max: the lowest id
    return np.where(eligible.any(axis=-2), winner, NO_WINNER)


# ------------------------------------------------------------------ orphan slots
# Messages and records name orphans by flower id; the world's arrays index them by slot of
# the orphan list (`Observation.orphan_ids`). These are the one mapping between the two.

def slot_of(orphan_ids: np.ndarray) -> dict[int, int]:
    """Flower id -> its slot in the orphan list (`orphan_ids`, -1 for an empty slot)."""
    return {int(f): k for k, f in enumerate(np.asarray(orphan_ids).tolist()) if f >= 0}


def scores_by_slot(orphan_ids: np.ndarray, n_bees: int,
                   claims: Iterable[tuple[int, Sequence[int], Sequence[float]]]) -> np.ndarray:
    """(N, O) claim scores from (bee, flowers, scores) claims that name orphans by flower id.
    A flower that is not on the list, or a bee outside 0..N-1, claims nothing."""
    slots = slot_of(orphan_ids)
    scores = np.zeros((n_bees, len(orphan_ids)))
    for bee, flowers, values in claims:
        if 0 <= bee < n_bees:
            for f, v in zip(flowers, values, strict=False):  # a ragged claim: what pairs up
                k = slots.get(int(f))
                if k is not None:
                    scores[bee, k] = v
    return scores


def winners_by_slot(orphan_ids: np.ndarray, pairs: Iterable[tuple[int, int]]
                    ) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """(O,) winning bee per slot from (flower, bee) adoptions, and the pairs whose flower is
    not on the list (the caller decides what such a pair means)."""
    slots = slot_of(orphan_ids)
    winners = np.full(len(orphan_ids), NO_WINNER, dtype=np.int64)
    unlisted = []
    for flower, bee in pairs:
        k = slots.get(int(flower))
        if k is None:
            unlisted.append((int(flower), int(bee)))
        else:
            winners[k] = bee
    return winners, unlisted


def adoptions(orphan_ids: np.ndarray, winners: np.ndarray) -> list[tuple[int, int]]:
    """(flower, bee) for every slot with a winner: what a message or a record carries."""
    return [(int(orphan_ids[k]), int(bee)) for k, bee in enumerate(np.asarray(winners).tolist())
            if bee != NO_WINNER and orphan_ids[k] >= 0]
