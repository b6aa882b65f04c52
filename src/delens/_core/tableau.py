"""Butcher tableaux as data: a frozen table that checks its own consistency.

Only Dormand-Prince 5(4) is shipped (J. R. Dormand, P. J. Prince, J. Comput. Appl. Math. 6,
19-26, 1980), the pair used by scipy's ``RK45``. The arrays are handed to the numba stepping
kernel in :mod:`delens._core.rk45`.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction as F

import numpy as np


@dataclass(frozen=True)
class ButcherTableau:
    """An explicit embedded Runge-Kutta pair ``(c, a, b, b_embedded)``.

    ``b`` gives the propagated solution of order ``order``, ``b_embedded`` the embedded one of
    order ``order - 1``; their difference is the local error estimate.
    """

    name: str
    order: int
    c: tuple
    a: tuple  # strictly lower triangular rows, a[i] has i entries
    b: tuple
    b_embedded: tuple

    def __post_init__(self) -> None:
        stages = len(self.c)
        if len(self.a) != stages or any(len(row) != i for i, row in enumerate(self.a)):
            raise ValueError(f"{self.name}: a must be strictly lower triangular with {stages} rows")
        if len(self.b) != stages or len(self.b_embedded) != stages:
            raise ValueError(f"{self.name}: b and b_embedded need {stages} weights")
        if self.c[0] != 0:
            raise ValueError(f"{self.name}: an explicit method has c[0] = 0")
        for i, row in enumerate(self.a):
            if sum(row, F(0)) != self.c[i]:
                raise ValueError(f"{self.name}: row sum of a[{i}] is not c[{i}]")
        for name, weights, order in (
            ("b", self.b, self.order),
            ("b_embedded", self.b_embedded, self.order - 1),
        ):
            # Quadrature conditions sum(b c^(k-1)) = 1/k up to the order (exact rationals).
            for k in range(1, order + 1):
                total = sum((w * ci ** (k - 1) for w, ci in zip(weights, self.c)), F(0))
                if total != F(1, k):
                    raise ValueError(f"{self.name}: {name} fails sum(b c^{k - 1}) = 1/{k}")

    @property
    def stages(self) -> int:
        return len(self.c)

    def arrays(self):
        """``(c, a, b, error)`` as float64 arrays; ``a`` is square, ``error = b - b_embedded``."""
        n = self.stages
        a = np.zeros((n, n))
        for i, row in enumerate(self.a):
            a[i, : len(row)] = [float(x) for x in row]
        c = np.array([float(x) for x in self.c])
        b = np.array([float(x) for x in self.b])
        error = np.array([float(x - y) for x, y in zip(self.b, self.b_embedded)])
        return c, a, b, error


DORMAND_PRINCE_5_4 = ButcherTableau(
    name="Dormand-Prince 5(4)",
    order=5,
    c=(F(0), F(1, 5), F(3, 10), F(4, 5), F(8, 9), F(1), F(1)),
    a=(
        (),
        (F(1, 5),),
        (F(3, 40), F(9, 40)),
        (F(44, 45), F(-56, 15), F(32, 9)),
        (F(19372, 6561), F(-25360, 2187), F(64448, 6561), F(-212, 729)),
        (F(9017, 3168), F(-355, 33), F(46732, 5247), F(49, 176), F(-5103, 18656)),
        (F(35, 384), F(0), F(500, 1113), F(125, 192), F(-2187, 6784), F(11, 84)),
    ),
    b=(F(35, 384), F(0), F(500, 1113), F(125, 192), F(-2187, 6784), F(11, 84), F(0)),
    b_embedded=(
        F(5179, 57600),
        F(0),
        F(7571, 16695),
        F(393, 640),
        F(-92097, 339200),
        F(187, 2100),
        F(1, 40),
    ),
)
