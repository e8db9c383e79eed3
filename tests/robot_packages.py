"""Skip a test module that needs the robots extra (``pip install -e '.[robots]'``) where it
is missing: pinocchio (PyPI ``pin``) for the robot plant, example-robot-data for the UR5.

Call :func:`require_robot_packages` at the top of the module, before importing anything that
needs them; it returns the ``pinocchio`` module."""
from __future__ import annotations

import importlib.metadata

import pytest


def require_robot_packages():
    pin = pytest.importorskip(
        "pinocchio", reason="the robot plant needs pinocchio (PyPI 'pin'): pip install -e '.[robots]'")
    try:
        importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("the UR5 comes from example-robot-data: pip install -e '.[robots]'",
                    allow_module_level=True)
    return pin
