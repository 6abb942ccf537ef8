"""Joint coordination of a motor program (paper Eq. 2-3): C = 2 - [D(W1) + D(W2)], with D the
diagonal dominance of a gain matrix."""

from __future__ import annotations

import numpy as np

from weightlift_ros.model.units import FloatArray


def coupling(gains: FloatArray) -> float:
    """C = n - sum_i D(W_i) over the learned controllers (paper Eq. 2; n = 2 gives 2 - [D1 + D2]),
    D(W) = sum_j |w_jj| / sum_jk |w_jk| (Eq. 3)."""
    g = np.abs(np.asarray(gains, dtype=np.float64)).reshape(-1, 3, 3)
    diag = np.trace(g, axis1=1, axis2=2)
    total = g.sum(axis=(1, 2))
    d = np.where(total > 0, diag / np.where(total > 0, total, 1.0), 1.0)
    return float(g.shape[0] - d.sum())
