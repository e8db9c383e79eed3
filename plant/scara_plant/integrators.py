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
    error : tuple of float, optional
        Weights ``e_i`` of an embedded estimate ``dt Σ e_i K_i`` of the local error that
        needs no stage beyond the ``s`` (empty: none; the method then runs with fixed
        sub-steps only).
    """

    name: str
    order: int
    a: tuple
    beta: tuple
    divisor: float
    reference: str
    error: tuple = ()

    @property
    def stages(self) -> int:
        """Number of stages ``s``, i.e. evaluations of ``q̈`` per sub-step."""
        return len(self.beta)

    def __post_init__(self):
        if len(self.a) != len(self.beta) - 1 or any(len(row) != i + 1 for i, row in enumerate(self.a)):
            raise ValueError(f"tableau {self.name!r}: a must have rows of length 1 .. s-1")
        if self.error and len(self.error) != len(self.beta):
            raise ValueError(f"tableau {self.name!r}: error needs one weight per stage")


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

DOP853 = Tableau("dop853", 8, (
    (0.05260015195876773,),
    (0.0197250569845379, 0.0591751709536137),
    (0.02958758547680685, 0.0, 0.08876275643042054),
    (0.2413651341592667, 0.0, -0.8845494793282861, 0.924834003261792),
    (0.037037037037037035, 0.0, 0.0, 0.17082860872947386, 0.12546768756682242),
    (0.037109375, 0.0, 0.0, 0.17025221101954405, 0.06021653898045596, -0.017578125),
    (0.03709200011850479, 0.0, 0.0, 0.17038392571223998, 0.10726203044637328,
     -0.015319437748624402, 0.008273789163814023),
    (0.6241109587160757, 0.0, 0.0, -3.3608926294469414, -0.868219346841726,
     27.59209969944671, 20.154067550477894, -43.48988418106996),
    (0.47766253643826434, 0.0, 0.0, -2.4881146199716677, -0.590290826836843,
     21.230051448181193, 15.279233632882423, -33.28821096898486, -0.020331201708508627),
    (-0.9371424300859873, 0.0, 0.0, 5.186372428844064, 1.0914373489967295,
     -8.149787010746927, -18.52006565999696, 22.739487099350505, 2.4936055526796523,
     -3.0467644718982196),
    (2.273310147516538, 0.0, 0.0, -10.53449546673725, -2.0008720582248625,
     -17.9589318631188, 27.94888452941996, -2.8589982771350235, -8.87285693353063,
     12.360567175794303, 0.6433927460157636),
), (
    0.054293734116568765, 0.0, 0.0, 0.0, 0.0, 4.450312892752409, 1.8915178993145003,
    -5.801203960010585, 0.3111643669578199, -0.1521609496625161, 0.20136540080403034,
    0.04471061572777259
), 1.0, "Dormand & Prince (1980) / Prince & Dormand (1981); the eighth-order solution of "
   "DOP853 in Hairer, Norsett & Wanner, Solving ODEs I, 2nd ed. (1993), sec. II.10, "
   "coefficients as in Hairer's dop853.f", error=(
    0.01312004499419488, 0.0, 0.0, 0.0, 0.0, -1.2251564463762044, -0.4957589496572502,
    1.6643771824549864, -0.35032884874997366, 0.3341791187130175, 0.08192320648511571,
    -0.022355307863886294))
"""The eighth-order solution of DOP853, 12 stages, with the weights of its fifth-order
error estimate (a conservative estimate of the eighth-order solution's local error; its
third-order estimate and dense output are not used)."""

METHODS = {t.name: t for t in (RK4, RK6, DP5, DOP853)}
"""The methods the plant offers (``ScaraParameters.integrator``)."""
