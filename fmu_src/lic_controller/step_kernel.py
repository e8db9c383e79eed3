"""One sample of the controller, (15), (13) and (16), written once for Python and for C.

:data:`STEP` is the arithmetic of one sample ``j`` on ``n`` joints in the small subset of
Python that :mod:`lic_controller.ctranslate` translates into C statement for statement;
CPython runs the same source where no compiled library is there (no C compiler when the
FMU was built, another platform, ``LIC_CONTROLLER_KERNELS=python``). Both do the same IEEE
operations in the same order, so they give identical results, and the same as the
arithmetic this replaced (``tests/test_controller_kernel.py``).

Per joint ``i``, with ``e = X_d - X`` and ``ė = Ẋ_d - Ẋ``:

* ``z = a e + ė + y``                                  (15)
* ``T = k1 z + m_k[j]``                                (13) with the gains (22)
* ``y <- Φ y + Γ L_p e + Γ L_v ė + Γ L_r F``           (16), zero-order hold

and the checks of a sample, in the order the controller makes them: a non-finite input
(code 1), a position error past the divergence bound (code 2), a non-finite output (code
3); on any of them nothing of the sample is kept. Then ``T`` is saturated to the torque
limit (``inf`` where there is none) and counted, and ``z`` is recorded for the update (14).

Everything the kernel reads and writes is in one array of doubles ``buf`` (:data:`HEADER`,
then the blocks of :data:`BLOCKS`, ``n`` entries each, see :func:`offset`), plus four flat
arrays: the reference rows ``X_d, Ẋ_d`` (``stride`` ``n``: the built-in reference (33)
sampled on the grid; ``stride`` 0: the inputs ``X_d, Ẋ_d`` in ``buf``), the learned
profile ``m_k`` and the record of ``z``, each ``(N, n)`` row after row. The FMU's native
FMI layer reads and writes the inputs and outputs in ``buf`` directly
(:mod:`fmu_common.shared`).
"""
from __future__ import annotations

import array

HEADER = ("n", "sample", "samples", "stride", "saturated", "saturated_samples", "spare1", "spare2")
"""``buf[0 ..]``: joints ``n``, the sample ``j`` to compute next, samples ``N`` per trial, the
row stride of the reference (``n`` or 0), whether the last sample was saturated, how many
samples of the trial were (counts, held as doubles)."""
BLOCKS = ("X", "Xdot", "F", "X_d", "Xdot_d",        # inputs
          "T", "z", "m",                            # outputs of the last sample
          "y",                                      # the compensator's state (16)
          "a", "k1", "phi", "glp", "glv", "glr",    # gains: a, k1, Φ, Γ L_p, Γ L_v, Γ L_r
          "e_max", "t_max",                         # divergence bound, torque limit (inf: none)
          "T_new", "z_new", "y_new")                # a sample before its checks
"""The blocks of ``n`` doubles after the header, in this order."""

OK, NONFINITE_INPUT, DIVERGED, NONFINITE_OUTPUT = 0, 1, 2, 3
"""What the kernel returns."""


def offset(name: str, n: int) -> int:
    """Index in ``buf`` of entry 0 of block ``name`` for ``n`` joints."""
    return len(HEADER) + BLOCKS.index(name) * n


def buffer_size(n: int) -> int:
    """Length of ``buf`` for ``n`` joints."""
    return len(HEADER) + len(BLOCKS) * n


def _offsets(ind: str) -> str:
    names = {"X": "X", "Xdot": "XDOT", "F": "F", "X_d": "XD", "Xdot_d": "XDD", "T": "T",
             "z": "Z", "m": "M", "y": "Y", "a": "A", "k1": "K1", "phi": "PHI", "glp": "GLP",
             "glv": "GLV", "glr": "GLR", "e_max": "EMAX", "t_max": "TMAX", "T_new": "TN",
             "z_new": "ZN", "y_new": "YN"}
    return "\n".join(f"{ind}{names[b]} = {len(HEADER)} + {k} * n" for k, b in enumerate(BLOCKS))


STEP = '''\
def step(buf, xd, xdd, mk, zrec):
    """Sample j of (15), (13), (16); returns 0, or why nothing of it was kept (1, 2, 3)."""
    n = int(buf[0])
    j = int(buf[1])
    last = int(buf[2]) - 1
{offsets}
    r = j
    if r > last:
        r = last                     # after the trial's last sample: its values held
    ref = r * int(buf[3])            # the reference's row (stride 0: the inputs X_d, Xdot_d)
    row = r * n                      # the learned profile's row
    # a non-finite input: the verdict of sum(X) + sum(Xdot) + sum(F) + sum(X_d) + sum(Xdot_d)
    sx = 0.0
    sv = 0.0
    sf = 0.0
    sr = 0.0
    srd = 0.0
    for i in range(n):
        sx = sx + buf[X + i]
        sv = sv + buf[XDOT + i]
        sf = sf + buf[F + i]
        sr = sr + xd[ref + i]
        srd = srd + xdd[ref + i]
    total = sx + sv + sf + sr + srd
    if not total - total == 0.0:
        return 1
    for i in range(n):
        e = xd[ref + i] - buf[X + i]
        if abs(e) > buf[EMAX + i]:
            return 2                 # past the divergence bound
    st = 0.0
    sy = 0.0
    for i in range(n):
        e = xd[ref + i] - buf[X + i]                                   # e = X_d - X
        ed = xdd[ref + i] - buf[XDOT + i]                              # de/dt = Xdot_d - Xdot
        y = buf[Y + i]
        z = buf[A + i] * e + ed + y                                    # (15)
        t = buf[K1 + i] * z + mk[row + i]                              # (13) with (22)
        yn = buf[PHI + i] * y + buf[GLP + i] * e + buf[GLV + i] * ed + buf[GLR + i] * buf[F + i]  # (16)
        buf[TN + i] = t
        buf[ZN + i] = z
        buf[YN + i] = yn
        st = st + t
        sy = sy + yn
    total = st + sy
    if not total - total == 0.0:
        return 3
    saturated = 0
    for i in range(n):
        t = buf[TN + i]
        limit = buf[TMAX + i]
        if t > limit:                # saturated to the torque limit
            t = limit
            saturated = 1
        elif t < -limit:
            t = -limit
            saturated = 1
        buf[T + i] = t
        buf[Z + i] = buf[ZN + i]
        buf[M + i] = mk[row + i]
        buf[Y + i] = buf[YN + i]
        if j <= last:
            zrec[j * n + i] = buf[ZN + i]                              # for the update (14)
    buf[4] = saturated
    buf[5] = buf[5] + saturated
    buf[1] = j + 1
    return 0
'''.format(offsets=_offsets("    "))
"""The kernel, in the subset of :mod:`lic_controller.ctranslate`."""


def python_source() -> str:
    """:data:`STEP` as CPython runs it."""
    return STEP


def python_step():
    """The kernel ``step(buf, xd, xdd, mk, zrec)`` compiled by CPython."""
    namespace: dict = {}
    exec(compile(STEP, "<lic_controller.step_kernel>", "exec"), namespace)
    return namespace["step"]


def c_source(digest: str) -> str:
    """:data:`STEP` in C: ``int lic_controller_step(void **p)`` calls it with the five arrays
    ``p[0] .. p[4]``; ``lic_controller_kernel_digest()`` returns ``digest``."""
    from .ctranslate import translate
    body = translate(STEP)["step"]
    return "\n".join([
        "/* Generated by lic_controller.step_kernel from its Python source: do not edit.",
        "   IEEE double arithmetic in the order of the Python source. */",
        "#include <math.h>", "#include <stdlib.h>", "", body,
        "int lic_controller_step(void **p)",
        "{",
        "    return step((double *)p[0], (double *)p[1], (double *)p[2], (double *)p[3], (double *)p[4]);",
        "}", "",
        f'const char *lic_controller_kernel_digest(void) {{ return "{digest}"; }}', ""])


def new_buffer(n: int) -> array.array:
    """A zeroed ``buf`` for ``n`` joints."""
    return array.array("d", bytes(8 * buffer_size(n)))
