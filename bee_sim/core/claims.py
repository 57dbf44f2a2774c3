"""Who adopts an orphan: the one contention rule, shared by the world and the retask node.

Each bee may score each listed orphan in [0, 1]; a score above the threshold asks to adopt it.
The highest score wins; ties go to the lower bee id. NaN never claims.
"""

from __future__ import annotations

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
