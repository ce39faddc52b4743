"""Algorithm 1 of the paper: the high-level decision from the two time windows.

decision 1: Tw1 < inf and Tw1 <= Tw2   green to the CHV, the CAV passes first
decision 2: Tw2 < inf and Tw2 < Tw1    green to the CHV, the CAV passes second
decision 3: otherwise                  red to the CHV, the CAV passes first
"""

from __future__ import annotations

import numpy as np

CHV_SIGNAL = {1: "green", 2: "green", 3: "red"}
CAV_ORDER = {1: "first", 2: "second", 3: "first"}
GOAL_OF_DECISION = {1: 1, 2: 2, 3: 1}


def algorithm1(tw1, tw2) -> np.ndarray:
    """Decision (1, 2 or 3, int8) for arrays of time windows (s, +inf = unreachable)."""
    tw1 = np.asarray(tw1, dtype=float)
    tw2 = np.asarray(tw2, dtype=float)
    d = np.full(np.broadcast(tw1, tw2).shape, 3, dtype=np.int8)
    d = np.where(np.isfinite(tw2) & (tw2 < tw1), 2, d)
    d = np.where(np.isfinite(tw1) & (tw1 <= tw2), 1, d)
    return d.astype(np.int8)
