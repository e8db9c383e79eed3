"""The plant's arithmetic written once, generated into Python and into C.

The acceleration template :data:`~scara_plant.dynamics.ACCELERATION` (the operations of
:func:`~scara_plant.dynamics.accelerations` on scalars) and a Butcher tableau
(:mod:`scara_plant.integrators`) are pasted into the source of two kernel functions, in a
small subset of Python (assignments, ``if``/``else``, ``for .. in range``, ``break``,
``+ - * /``, comparisons, ``and``/``or``/``not``, ``cos``/``sin``/``tanh``/``abs``, ``int``,
``buf[k]``):

``acc(buf)``
    ``q̈`` and ``f1`` at the state in ``buf`` with the torque in ``buf``; clears the flag
    ``stale`` (``q̈`` in ``buf`` now belongs to the state and torque there).
``step_<method>(buf)``
    ``n`` sub-steps of ``h / n`` with the torque held (``n``, ``h`` in ``buf``), the first
    stage's ``q̈`` taken from ``buf`` -- computed first when ``stale`` is set, and kept in
    ``buf`` as the acceleration at the start of the sample; a sub-step that crosses the surface ``X_s`` is split
    at the crossing (bisection, 40 halvings), so no stage straddles the kink of (6). For a
    method with an embedded error estimate and a tolerance ``> 0`` in ``buf``, the sample is
    taken again with twice the sub-steps while a sub-step's estimated local error (position,
    and ``h`` times velocity) is above the tolerance. Writes the new state and ``f1`` into
    ``buf`` and sets ``stale``; returns 1, leaving the state in ``buf`` as it was, when the
    new state is not finite (else 0).

:func:`python_source` is that source (run by :func:`python_kernels`); :func:`c_source`
translates the same syntax tree into C, statement for statement, parenthesised as the tree
is, so the compiled code does the same IEEE operations in the same order: the two give
identical results where they call the same ``libm`` (``native.py`` compiles without
``-ffast-math`` and with ``-ffp-contract=off``).

``buf`` is one array of doubles (:data:`LAYOUT`): the state and outputs, the torque, ``n``
and ``h``, and from :data:`LAYOUT` ``["par"]`` on the parameters folded into the template's
constants (:func:`parameter_vector`). One pointer is the whole interface of the compiled
kernels, the cheapest call through ctypes. Index 31 is the flag ``stale``; indices 16 to 30
are free for more signals (sensor models, say).
"""
from __future__ import annotations

import ast
from functools import lru_cache
import hashlib
import math
from pathlib import Path

from .dynamics import ACCELERATION, CONTACT
from .integrators import METHODS, Tableau
from .parameters import EnvironmentParameters, ScaraParameters

LAYOUT = {"q": 0, "qd": 3, "f1": 6, "qdd": 7, "tau": 10, "n": 13, "h": 14, "tol": 15,
          "stale": 31, "par": 32}
"""Index in ``buf`` of ``q = [z1, θ2, θ3]`` [m, rad], ``q̇`` (3 each), ``f1`` [N], ``q̈``,
``τ`` (3 each), the sub-steps ``n`` (a whole number), the sample ``h`` [s], the local error
tolerance [m, rad], the flag ``stale`` (nonzero: ``q̈`` in ``buf`` does not belong to the
state and torque there; whoever changes them sets it) and the first of the parameters."""
PARAMETERS = ("mz", "mzg", "m3a3", "m3a2a3", "m22_0", "b1", "b2", "b3", "c1", "c2", "c3",
              "vc", "ks", "xs", "ds")
"""The constants from ``buf[LAYOUT["par"]]`` on, in order (see :func:`parameter_vector`)."""
BUFFER_SIZE = LAYOUT["par"] + len(PARAMETERS)
"""Length of ``buf``."""
BISECTIONS = 40
"""Halvings of a sub-step that crosses ``X_s`` (locates the crossing to ``dt / 2^40``)."""
DOUBLINGS = 6
"""With an error tolerance: how often the sub-steps of a sample may be doubled (to at most
``2^6 n``); a sample whose error is still larger is taken with the last attempt."""
_STATE = ("z", "t2", "t3", "zd", "t2d", "t3d")


def parameter_vector(p: ScaraParameters, env: EnvironmentParameters) -> list:
    """The constants of the template, in the order of :data:`PARAMETERS`.

    ``m11 = m1 + m2 + m3`` and ``m11 g``, ``m3 a3²``, ``m3 a2 a3``, ``(m2 + m3) a2² + m3 a3²``
    of (29)-(30); viscous ``b`` and Coulomb ``F_c`` friction, ``v_c``; ``K_s``, ``X_s``,
    ``D_s`` of (6).
    """
    mz = p.z_mass
    m3a3 = p.m3 * p.a3 * p.a3
    return [mz, mz * p.gravity, m3a3, p.m3 * p.a2 * p.a3, (p.m2 + p.m3) * p.a2 * p.a2 + m3a3,
            *p.viscous_friction, *p.coulomb_friction, p.coulomb_velocity,
            env.contact_stiffness, env.contact_height, env.contact_damping]


# -- the source in the Python subset ----------------------------------------------------------
def _indent(code: str, ind: str) -> list[str]:
    return [ind + line if line.strip() else line for line in code.splitlines()]


def _acc(ind, z, zd, t3, t2d, t3d, out) -> list[str]:
    """The template with the state names substituted; ``q̈`` into ``out`` (3 names)."""
    code = ACCELERATION.format(z=z, zd=zd, t3=t3, t2d=t2d, t3d=t3d,
                               az=out[0], a2=out[1], a3=out[2])
    return _indent(code, ind)


def _sum(first: str, terms) -> str:
    """``first + c1 * x1 + c2 * x2 ...`` (left to right), the zero terms left out."""
    expr = first
    for c, x in terms:
        expr = f"{expr} + {c} * {x}" if expr else f"{c} * {x}"
    return expr


def _weighted(weights, names) -> str:
    """``β1 x1 + β2 x2 ...`` with ``β = 1`` written as ``x`` and ``β = 0`` left out."""
    parts = []
    for beta, x in zip(weights, names):
        if beta == 0.0:
            continue
        term = x if beta == 1.0 else f"{beta!r} * {x}"
        if not parts:
            parts.append(term)
        elif term.startswith("-"):
            parts.append(f"- {term[1:]}")
        else:
            parts.append(f"+ {term}")
    return " ".join(parts)


def _coefficients(t: Tableau, ind: str, dt: str, tag: str) -> list[str]:
    """``c_ij = a_ij dt`` for the nonzero ``a_ij`` (named ``{tag}{i}_{j}``) and ``dt / D``."""
    lines = []
    for i, row in enumerate(t.a, start=2):
        for j, a in enumerate(row, start=1):
            if a not in (0.0, 1.0):
                lines.append(f"{ind}{tag}{i}_{j} = {a!r} * {dt}")
    if t.divisor != 1.0:
        lines.append(f"{ind}{tag}w = {dt} / {t.divisor!r}")
    return lines


def _coef(t: Tableau, i: int, j: int, dt: str, tag: str) -> str:
    return dt if t.a[i - 2][j - 1] == 1.0 else f"{tag}{i}_{j}"


def _stages(t: Tableau, ind: str, y, k1, dt: str, tag: str, z_only=False):
    """Stages 2 .. s from the state names ``y`` with first-stage ``q̈`` ``k1``.

    Stage ``i`` has velocity ``{tag}v{i}{z,2,3}`` and acceleration ``{tag}a{i}{z,2,3}``
    (stage 1: ``y[3:]`` and ``k1``). ``z_only``: only what the new ``z1`` needs (the last
    stage's ``ż1``, no evaluation of ``q̈`` there).

    Returns
    -------
    (list of str, dict, dict)
        The lines, and the names of the stages' velocities and accelerations by stage.
    """
    z, _, t3, zd, t2d, t3d = y
    vel = {1: (zd, t2d, t3d)}
    acc = {1: tuple(k1)}
    lines = []
    for i, row in enumerate(t.a, start=2):
        used = [j for j, a in enumerate(row, start=1) if a != 0.0]
        c = {j: _coef(t, i, j, dt, tag) for j in used}
        if z_only and i == t.stages:
            vel[i] = (f"{tag}v{i}z",)
            lines.append(f"{ind}{vel[i][0]} = {_sum(zd, [(c[j], acc[j][0]) for j in used])}")
            break
        lines.append(f"{ind}qz = {_sum(z, [(c[j], vel[j][0]) for j in used])}")
        lines.append(f"{ind}q3 = {_sum(t3, [(c[j], vel[j][2]) for j in used])}")
        vel[i] = tuple(f"{tag}v{i}{axis}" for axis in "z23")
        for axis in range(3):
            lines.append(f"{ind}{vel[i][axis]} = "
                         f"{_sum(y[3 + axis], [(c[j], acc[j][axis]) for j in used])}")
        acc[i] = tuple(f"{tag}a{i}{axis}" for axis in "z23")
        lines += _acc(ind, "qz", vel[i][0], "q3", vel[i][1], vel[i][2], acc[i])
    return lines, vel, acc


def _result(t: Tableau, y, vel, acc, dt: str, tag: str, axis: int) -> str:
    """The new value of state variable ``y[axis]`` after the sub-step."""
    w = f"{tag}w" if t.divisor != 1.0 else dt
    rates = _rates(t, vel, acc, axis)
    return f"{y[axis]} + {w} * ({_weighted(t.beta, rates)})"


def _rates(t: Tableau, vel, acc, axis: int):
    return [vel[i][axis] for i in range(1, t.stages + 1)] if axis < 3 else \
        [acc[i][axis - 3] for i in range(1, t.stages + 1)]


def _error(t: Tableau, ind: str, vel, acc, dt: str) -> list[str]:
    """``worst = max(worst, |δq|, h |δq̇|)`` with the embedded estimate ``δ = dt Σ e_i K_i``."""
    lines = []
    for axis in range(6):
        delta = f"{dt} * ({_weighted(t.error, _rates(t, vel, acc, axis))})"
        lines += [f"{ind}e = abs({delta})" if axis < 3 else f"{ind}e = h * abs({delta})",
                  f"{ind}if e > worst:", f"{ind}    worst = e"]
    return lines


def _substep(t, ind, y, k1, dt, tag, out, axes=range(6)):
    """One sub-step of ``dt`` from ``y``: lines that assign ``out[axis]`` for ``axes``."""
    lines = _coefficients(t, ind, dt, tag)
    stage_lines, vel, acc = _stages(t, ind, y, k1, dt, tag, z_only=tuple(axes) == (0,))
    lines += stage_lines
    for axis in axes:
        lines.append(f"{ind}{out[axis]} = {_result(t, y, vel, acc, dt, tag, axis)}")
    return lines, vel, acc


def _unpack_parameters() -> list[str]:
    return [f"    {name} = buf[{LAYOUT['par'] + k}]" for k, name in enumerate(PARAMETERS)]


def _step_source(t: Tableau) -> str:
    """``step_<name>``: the sub-steps of a sample; with error weights, the number of
    sub-steps doubled (up to :data:`DOUBLINGS` times) until every sub-step's estimated local
    error is within the tolerance in ``buf``."""
    y = _STATE
    k1 = ("k1z", "k12", "k13")
    new = tuple(f"n_{v}" for v in y)
    adaptive = bool(t.error)
    b = " " * (8 if adaptive else 4)  # the body's indent
    i1, i2, i3 = b + " " * 4, b + " " * 8, b + " " * 12
    lines = [f"def step_{t.name}(buf):"]
    lines += _unpack_parameters()
    lines += [f"    u{i + 1} = buf[{LAYOUT['tau'] + i}]" for i in range(3)]
    lines += [f"    n = int(buf[{LAYOUT['n']}])", f"    h = buf[{LAYOUT['h']}]"]
    # the first stage of the sample: q̈ at the state and torque in buf, unless it is there
    lines += [f"    if buf[{LAYOUT['stale']}] != 0.0:"]
    lines += [f"        {name} = buf[{k}]" for k, name in enumerate(y) if name != "t2"]
    lines += _acc("        ", "z", "zd", "t3", "t2d", "t3d", k1)
    lines += [f"        buf[{LAYOUT['qdd'] + i}] = {name}" for i, name in enumerate(k1)]
    lines += [f"        buf[{LAYOUT['stale']}] = 0.0"]
    if adaptive:
        lines += [f"    tol = buf[{LAYOUT['tol']}]", f"    for attempt in range({DOUBLINGS + 1}):",
                  f"{b}worst = 0.0"]
    lines += [f"{b}{name} = buf[{k}]" for k, name in enumerate(y)]
    lines += [f"{b}{name} = buf[{LAYOUT['qdd'] + i}]" for i, name in enumerate(k1)]
    lines += [f"{b}dt = h / n", *_coefficients(t, b, "dt", "d"),
              f"{b}for i in range(n):", f"{i1}if i > 0:"]
    lines += _acc(i2, "z", "zd", "t3", "t2d", "t3d", k1)
    # the whole sub-step, z first: does it cross the surface?
    stage_lines, vel, acc = _stages(t, i1, y, k1, "dt", "d")
    lines += stage_lines
    lines.append(f"{i1}z1 = {_result(t, y, vel, acc, 'dt', 'd', 0)}")
    lines.append(f"{i1}if ks != 0.0 and not (z - xs) * (z1 - xs) >= 0.0:")
    # crossing: bisection on the length of the sub-step, ...
    lines += [f"{i2}lo = 0.0", f"{i2}hi = dt", f"{i2}for it in range({BISECTIONS}):",
              f"{i3}mid = 0.5 * (lo + hi)"]
    lines += _substep(t, i3, y, k1, "mid", "m", ("zm",), axes=(0,))[0]
    lines += [f"{i3}if (z - xs) * (zm - xs) > 0.0:", f"{i3}    lo = mid",
              f"{i3}else:", f"{i3}    hi = mid"]
    # ... the sub-step up to the crossing, z1 = X_s there, then the rest of the sub-step
    cross = tuple(f"x_{v}" for v in y)
    lines += _substep(t, i2, y, k1, "hi", "x", cross, axes=range(1, 6))[0]
    lines.append(f"{i2}{cross[0]} = xs")
    lines += _acc(i2, cross[0], cross[3], cross[2], cross[4], cross[5], k1)
    lines.append(f"{i2}rest = dt - hi")
    rest_lines, rest_vel, rest_acc = _substep(t, i2, cross, k1, "rest", "r", new)
    lines += rest_lines
    if adaptive:
        lines += _error(t, i2, rest_vel, rest_acc, "rest")
    lines.append(f"{i1}else:")
    lines.append(f"{i2}{new[0]} = z1")
    for axis in range(1, 6):
        lines.append(f"{i2}{new[axis]} = {_result(t, y, vel, acc, 'dt', 'd', axis)}")
    if adaptive:
        lines += _error(t, i2, vel, acc, "dt")
    lines += [f"{i1}{name} = {n}" for name, n in zip(y, new)]
    if adaptive:
        lines += [f"{b}if tol == 0.0 or worst <= tol:", f"{b}    break", f"{b}n = n * 2"]
    # x - x == 0 is false for inf and NaN: 1 = the state would no longer be finite
    lines += ["    if not (" + " and ".join(f"{v} - {v} == 0.0" for v in y) + "):",
              "        return 1"]
    lines += [f"    buf[{k}] = {name}" for k, name in enumerate(y)]
    lines += _indent(CONTACT.format(z="z", zd="zd"), "    ")
    lines += [f"    buf[{LAYOUT['f1']}] = fz", f"    buf[{LAYOUT['stale']}] = 1.0", "    return 0"]
    return "\n".join(lines) + "\n"


def _acc_source() -> str:
    lines = ["def acc(buf):"]
    lines += _unpack_parameters()
    lines += [f"    {name} = buf[{k}]" for k, name in enumerate(_STATE) if name != "t2"]
    lines += [f"    u{i + 1} = buf[{LAYOUT['tau'] + i}]" for i in range(3)]
    lines += _acc("    ", "z", "zd", "t3", "t2d", "t3d", ("az", "a2", "a3"))
    lines += [f"    buf[{LAYOUT['qdd'] + i}] = {a}" for i, a in enumerate(("az", "a2", "a3"))]
    lines += [f"    buf[{LAYOUT['f1']}] = fz", f"    buf[{LAYOUT['stale']}] = 0.0", "    return 0"]
    return "\n".join(lines) + "\n"


def python_source(methods=None) -> str:
    """The kernels ``acc`` and ``step_<name>`` for ``methods`` (default: all of
    :data:`~scara_plant.integrators.METHODS`) in the Python subset."""
    methods = _methods(methods)
    return "\n\n".join([_acc_source(), *(_step_source(t) for t in methods)])


def python_kernels(methods=None) -> dict:
    """``{"acc": acc, "step_<name>": ...}``: :func:`python_source` run by CPython."""
    namespace = {"cos": math.cos, "sin": math.sin, "tanh": math.tanh}
    exec(compile(python_source(methods), "<scara_plant.kernels>", "exec"), namespace)
    return {k: v for k, v in namespace.items() if k == "acc" or k.startswith("step_")}


# -- the same syntax tree in C ----------------------------------------------------------------
_BINARY = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
_COMPARE = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
_FUNCTIONS = {"cos": "cos", "sin": "sin", "tanh": "tanh", "abs": "fabs"}
_C_SIGNATURES = {"acc": "int scara_acc(double *buf)",
                 "step": "int scara_step_{name}(double *buf)"}


def _is_int_call(e) -> bool:
    return isinstance(e, ast.Call) and isinstance(e.func, ast.Name) and e.func.id == "int" \
        and len(e.args) == 1 and not e.keywords


class _C:
    """Translate one function of the Python subset into C (anything else is refused)."""

    def __init__(self, fn: ast.FunctionDef, integers: set):
        self.fn, self.integers = fn, integers
        self.doubles: list[str] = []
        self.int_locals: list[str] = []

    def expr(self, e) -> str:
        if isinstance(e, ast.BinOp) and type(e.op) in _BINARY:
            return f"({self.expr(e.left)} {_BINARY[type(e.op)]} {self.expr(e.right)})"
        if isinstance(e, ast.UnaryOp) and isinstance(e.op, ast.USub):
            return f"(-{self.expr(e.operand)})"
        if isinstance(e, ast.UnaryOp) and isinstance(e.op, ast.Not):
            return f"(!{self.expr(e.operand)})"
        if isinstance(e, ast.BoolOp):
            op = " && " if isinstance(e.op, ast.And) else " || "
            return "(" + op.join(self.expr(v) for v in e.values) + ")"
        if isinstance(e, ast.Compare) and len(e.ops) == 1 and type(e.ops[0]) in _COMPARE:
            return f"({self.expr(e.left)} {_COMPARE[type(e.ops[0])]} {self.expr(e.comparators[0])})"
        if isinstance(e, ast.Call) and isinstance(e.func, ast.Name) and e.func.id in _FUNCTIONS \
                and len(e.args) == 1 and not e.keywords:
            return f"{_FUNCTIONS[e.func.id]}({self.expr(e.args[0])})"
        if _is_int_call(e):  # a whole number held as a double: truncation, as in Python
            return f"((int) {self.expr(e.args[0])})"
        if isinstance(e, ast.Name):
            return e.id
        if isinstance(e, ast.Constant) and type(e.value) is float and math.isfinite(e.value):
            return repr(e.value)  # the shortest repr reads back as the same double
        if isinstance(e, ast.Constant) and type(e.value) is int:
            return str(e.value)
        if isinstance(e, ast.Subscript) and isinstance(e.value, ast.Name) \
                and isinstance(e.slice, ast.Constant) and type(e.slice.value) is int:
            return f"{e.value.id}[{e.slice.value}]"
        raise ValueError(f"kernels: no C for {ast.unparse(e)!r}")

    def target(self, t) -> str:
        if isinstance(t, ast.Name):
            if t.id not in self.doubles and t.id not in self.integers:
                self.doubles.append(t.id)
            return t.id
        return self.expr(t)

    def block(self, body, ind) -> list[str]:
        out = []
        for st in body:
            if isinstance(st, ast.Assign) and len(st.targets) == 1:
                if isinstance(st.targets[0], ast.Name) and _is_int_call(st.value) \
                        and st.targets[0].id not in self.integers:
                    self.integers.add(st.targets[0].id)
                    self.int_locals.append(st.targets[0].id)
                out.append(f"{ind}{self.target(st.targets[0])} = {self.expr(st.value)};")
            elif isinstance(st, ast.AugAssign) and type(st.op) in _BINARY:
                out.append(f"{ind}{self.target(st.target)} {_BINARY[type(st.op)]}= "
                           f"{self.expr(st.value)};")
            elif isinstance(st, ast.If):
                out.append(f"{ind}if {self.expr(st.test)} {{")
                out += self.block(st.body, ind + "    ")
                if st.orelse:
                    out.append(f"{ind}}} else {{")
                    out += self.block(st.orelse, ind + "    ")
                out.append(f"{ind}}}")
            elif isinstance(st, ast.For) and isinstance(st.target, ast.Name) \
                    and isinstance(st.iter, ast.Call) and getattr(st.iter.func, "id", "") == "range" \
                    and len(st.iter.args) == 1 and not st.orelse:
                i = st.target.id
                self.integers.add(i)
                out.append(f"{ind}for (int {i} = 0; {i} < {self.expr(st.iter.args[0])}; {i}++) {{")
                out += self.block(st.body, ind + "    ")
                out.append(f"{ind}}}")
            elif isinstance(st, ast.Return):
                out.append(f"{ind}return {self.expr(st.value)};")
            elif isinstance(st, ast.Break):
                out.append(f"{ind}break;")
            else:
                raise ValueError(f"kernels: no C for {ast.unparse(st)!r}")
        return out

    def function(self, signature: str) -> str:
        body = self.block(self.fn.body, "    ")
        decl = [f"    int {', '.join(self.int_locals)};"] if self.int_locals else []
        decl += [f"    double {', '.join(self.doubles[k:k + 8])};"
                 for k in range(0, len(self.doubles), 8)]
        return "\n".join([f"{signature}", "{", *decl, *body, "}"]) + "\n"


def _methods(methods) -> tuple:
    return tuple(METHODS.values() if methods is None else methods)


@lru_cache(maxsize=8)
def _c_body(methods: tuple) -> str:
    tree = ast.parse(python_source(methods))
    parts = ["/* Generated by scara_plant.kernels from the template in scara_plant/dynamics.py:",
             "   do not edit. IEEE double arithmetic in the order of the Python source. */",
             "#include <math.h>", ""]
    for fn in tree.body:
        if fn.name == "acc":
            signature = _C_SIGNATURES["acc"]
        else:
            signature = _C_SIGNATURES["step"].format(name=fn.name[len("step_"):])
        parts.append(_C(fn, set()).function(signature))
    return "\n".join(parts)


def source_digest(methods=None) -> str:
    """sha256 of the kernels' Python source and of this module (the translator): it names
    the compiled library and is compiled into it (``scara_kernels_digest()``), so a library
    is used only with the sources it was built from."""
    digest = hashlib.sha256(python_source(methods).encode())
    digest.update(Path(__file__).read_bytes())
    return digest.hexdigest()


def c_source(methods=None, digest: str | None = None) -> str:
    """:func:`python_source` translated into C: ``scara_acc``, ``scara_step_<name>`` and
    ``scara_kernels_digest()`` returning ``digest`` (default :func:`source_digest`)."""
    body = _c_body(_methods(methods))
    digest = source_digest(methods) if digest is None else digest
    return body + f'\nconst char *scara_kernels_digest(void) {{ return "{digest}"; }}\n'
