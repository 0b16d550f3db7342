"""The paper's formulas written out by hand in scalar Python, for tests in every folder to check
the vectorised code against (never the code's own output).

``tests/`` is on ``sys.path`` because its ``conftest.py`` is (pytest's default import mode).
"""

from __future__ import annotations

import math


def h_hand(X, X1, X2, d: float) -> float:
    """Eq. 30: ``1 - alpha^2/a^2 - beta^2/b^2`` in the frame of ``X1 -> X2``, ``a = l/2``,
    ``b = d/2``, with the length floored at ``d`` (``controllers.cbf``'s documented rule for a
    degenerate lane; for ``l >= d`` it is the paper's formula exactly)."""
    dx, dy = X2[0] - X1[0], X2[1] - X1[1]
    length = math.hypot(dx, dy)
    ex, ey = (dx / length, dy / length) if length > 0 else (1.0, 0.0)
    a = max(length, d) / 2
    rx, ry = X[0] - (X1[0] + X2[0]) / 2, X[1] - (X1[1] + X2[1]) / 2
    alpha, beta = ex * rx + ey * ry, -ey * rx + ex * ry
    return 1 - alpha**2 / a**2 - beta**2 / (d / 2) ** 2
