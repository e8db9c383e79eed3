"""Explicit Runge-Kutta methods for the plant, as Butcher tableaus.

A method advances ``y' = F(y)`` over a sub-step ``dt`` by

    Y_i = y + dt Σ_j a_ij K_j,   K_i = F(Y_i),   y(t + dt) = y + (dt / D) Σ_i β_i K_i,

with ``b_i = β_i / D``. The plant's state is ``y = (q, q̇)`` and ``F = (q̇, q̈(q, q̇, τ))``
with :func:`~scara_plant.dynamics.accelerations`; :mod:`scara_plant.kernels` writes the
stages out on scalars. Which method and how many sub-steps per sample is measured in
``docs/plant-integrator.md`` (``benchmarks/bench_integrator.py``).
"""
from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction as Fr


@dataclass(frozen=True)
class Tableau:
    """One explicit Runge-Kutta method.

    Parameters
    ----------
    name : str
        Key of the method (``ScaraParameters.integrator``).
    order : int
        Its order of accuracy ``p`` (global error ``O(dt^p)``).
    a : tuple of tuple of float
        Rows ``a_i1 .. a_i,i-1`` of the stages ``i = 2 .. s`` (the first stage has none).
    beta : tuple of float
        Numerators ``β_i`` of the weights ``b_i = β_i / D``.
    divisor : float
        ``D`` (1 for weights given as floats).
    reference : str
        Where the method is published.
    """

    name: str
    order: int
    a: tuple
    beta: tuple
    divisor: float
    reference: str

    @property
    def stages(self) -> int:
        """Number of stages ``s``, i.e. evaluations of ``q̈`` per sub-step."""
        return len(self.beta)

    def __post_init__(self):
        if len(self.a) != len(self.beta) - 1 or any(len(row) != i + 1 for i, row in enumerate(self.a)):
            raise ValueError(f"tableau {self.name!r}: a must have rows of length 1 .. s-1")


def tableau(name, order, a, b, reference, divisor=1) -> Tableau:
    """A :class:`Tableau` from exact fractions (rounded once to the nearest double)."""
    return Tableau(name, order, tuple(tuple(float(v) for v in row) for row in a),
                   tuple(float(v) for v in b), float(divisor), reference)


RK4 = tableau("rk4", 4, [[Fr(1, 2)], [0, Fr(1, 2)], [0, 0, 1]], [1, 2, 2, 1],
              "Kutta (1901); the classical Runge-Kutta method", divisor=6)
"""The classical fourth-order method, 4 stages; ``(dt / 6)(K1 + 2 K2 + 2 K3 + K4)``."""

RK6 = tableau("rk6", 6, [
    [Fr(1, 3)],
    [0, Fr(2, 3)],
    [Fr(1, 12), Fr(1, 3), Fr(-1, 12)],
    [Fr(-1, 16), Fr(9, 8), Fr(-3, 16), Fr(-3, 8)],
    [0, Fr(9, 8), Fr(-3, 8), Fr(-3, 4), Fr(1, 2)],
    [Fr(9, 44), Fr(-9, 11), Fr(63, 44), Fr(18, 11), 0, Fr(-16, 11)],
], [11, 0, 81, 81, -32, -32, 11], "Butcher (1964), J. Austral. Math. Soc. 4, 179-194; "
   "Butcher, Numerical Methods for ODEs (2016), sec. 325", divisor=120)
"""Butcher's sixth-order method, 7 stages (the minimum for order 6)."""

DP5 = tableau("dp5", 5, [
    [Fr(1, 5)],
    [Fr(3, 40), Fr(9, 40)],
    [Fr(44, 45), Fr(-56, 15), Fr(32, 9)],
    [Fr(19372, 6561), Fr(-25360, 2187), Fr(64448, 6561), Fr(-212, 729)],
    [Fr(9017, 3168), Fr(-355, 33), Fr(46732, 5247), Fr(49, 176), Fr(-5103, 18656)],
], [Fr(35, 384), 0, Fr(500, 1113), Fr(125, 192), Fr(-2187, 6784), Fr(11, 84)],
    "Dormand & Prince (1980), J. Comput. Appl. Math. 6, 19-26 (the fifth-order solution, "
    "used with a fixed step)")
"""Dormand-Prince's fifth-order solution, 6 stages (its 7th stage only estimates errors)."""

METHODS = {t.name: t for t in (RK4, RK6, DP5)}
"""The methods the plant offers (``ScaraParameters.integrator``)."""
