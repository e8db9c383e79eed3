"""Shared fixtures: the FMUs built once per test session."""
from __future__ import annotations

import pytest

from lic.build import build_fmus


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    """``{"controller": Path, "plant": Path}`` of freshly built FMUs."""
    return build_fmus(tmp_path_factory.mktemp("fmus"))
