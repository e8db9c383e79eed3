"""The task axes of an FMU: how many, their kind (length or angle) and names.

An FMU's vector variables (``X[1] .. X[n]``, ``k1[1] .. k1[n]``, ...) have one entry per task
axis. The number of axes and each axis' kind are fixed when the FMU is built (its
modelDescription lists the variables with their units), so the build writes them into the
FMU's resources as :data:`CONFIG_FILE` and the slave reads them when it is constructed
(at build time from the build folder, at run time from the FMU's ``resources`` folder).
Without the file an FMU has the SCARA's three axes ``[z1, θ2, θ3]`` (length, angle, angle).

A length axis (``"m"``) has positions in m, forces in N, target inertia in kg, damping in
N s/m, stiffness in N/m; an angle axis (``"rad"``) rad, N m, kg m², N m s/rad, N m/rad.
"""
from __future__ import annotations

from dataclasses import dataclass
import json
import os

CONFIG_FILE = "axes.json"
"""File in the FMU's resources with ``{"units": [...], "names": [...]}`` (and, for a plant,
its own build settings)."""

UNITS = {
    "m": {"position": "m", "velocity": "m/s", "acceleration": "m/s2", "force": "N",
          "inertia": "kg", "damping": "N.s/m", "stiffness": "N/m"},
    "rad": {"position": "rad", "velocity": "rad/s", "acceleration": "rad/s2", "force": "N.m",
            "inertia": "kg.m2", "damping": "N.m.s/rad", "stiffness": "N.m/rad"},
}
"""Per axis kind (named by its position unit: length ``"m"``, angle ``"rad"``), the unit of
each quantity."""


@dataclass(frozen=True)
class AxisLayout:
    """The task axes of an FMU.

    Parameters
    ----------
    units : tuple of str
        Per axis ``"m"`` (a length) or ``"rad"`` (an angle).
    names : tuple of str
        Per axis, the name the variables' descriptions use.
    """

    units: tuple
    names: tuple

    def __post_init__(self):
        if not self.units or any(u not in UNITS for u in self.units):
            raise ValueError(f"axis units must be a non-empty list of 'm' or 'rad', got {self.units!r}")
        if len(self.names) != len(self.units):
            raise ValueError(f"{len(self.units)} axis units but {len(self.names)} names")

    @property
    def n(self) -> int:
        """Number of axes."""
        return len(self.units)

    def of(self, quantity: str) -> tuple:
        """The unit of ``quantity`` (a key of :data:`UNITS`' entries) on every axis."""
        return tuple(UNITS[u][quantity] for u in self.units)

    def to_json(self, **extra) -> str:
        """The text of :data:`CONFIG_FILE` (``extra``: further settings of the FMU)."""
        return json.dumps({"units": list(self.units), "names": list(self.names), **extra},
                          indent=1, sort_keys=True)


SCARA = AxisLayout(("m", "rad", "rad"), ("z1 (prismatic)", "theta2 (revolute)", "theta3 (revolute)"))
"""The SCARA's task space ``X = [z1, θ2, θ3]`` (31): the layout of an FMU without :data:`CONFIG_FILE`."""


def default_names(units) -> tuple:
    """Axis names for ``units``: the robot plant's ``x, y, z, phi_x, phi_y, phi_z, q7, ...``
    (:mod:`robot_plant.task_space`) when the axes start with 3 lengths and 3 angles, the
    SCARA's for its units, else ``axis1, axis2, ...``."""
    units = tuple(units)
    if units == SCARA.units:
        return SCARA.names
    if len(units) >= 6 and units[:6] == ("m",) * 3 + ("rad",) * 3:
        return ("x", "y", "z", "phi_x", "phi_y", "phi_z") + tuple(
            f"task joint {k}" for k in range(1, len(units) - 5))
    return tuple(f"axis{i}" for i in range(1, len(units) + 1))


def read_config(resources) -> dict:
    """The FMU's :data:`CONFIG_FILE` as a dict (``{}`` when it has none)."""
    if not resources:
        return {}
    path = os.path.join(str(resources), CONFIG_FILE)
    if not os.path.isfile(path):
        return {}
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


def read_layout(resources) -> AxisLayout:
    """The axes of the FMU unpacked with this ``resources`` folder (:data:`SCARA` without
    :data:`CONFIG_FILE`)."""
    config = read_config(resources)
    if not config:
        return SCARA
    return AxisLayout(tuple(config["units"]), tuple(config["names"]))
