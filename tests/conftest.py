"""Shared fixtures: repository paths and the test-only plugin distribution."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import settings
from stevedore import ExtensionManager

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
EXAMPLES = ROOT / "examples"


def wenger_robot(**params: Any) -> dict[str, Any]:
    """The robot section of the paper's arm (Wenger's preset, 0.1 m links, shoulder 1.2 m
    above the floor), with ``params`` added: the robot of most small test scenarios."""
    return {
        "plugin": "analytic_3r",
        "params": {
            "preset": "wenger_orthogonal",
            "link_radius_m": 0.1,
            "mount": {"xyz_m": [0, 0, 1.2]},
            **params,
        },
    }


@pytest.fixture(scope="session")
def testplugins_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The deliberately broken plugin distribution, installed into a temporary folder."""
    target = tmp_path_factory.mktemp("testplugins")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "--target",
            str(target),
            str(ROOT / "tests" / "testplugins"),
        ],
        check=True,
    )
    return target


@pytest.fixture
def with_testplugins(testplugins_dir: Path) -> Iterator[Path]:
    """Make the test-only distribution visible to entry-point discovery for one test."""
    sys.path.insert(0, str(testplugins_dir))
    importlib.invalidate_caches()
    ExtensionManager.ENTRY_POINT_CACHE.clear()
    try:
        yield testplugins_dir
    finally:
        sys.path.remove(str(testplugins_dir))
        importlib.invalidate_caches()
        ExtensionManager.ENTRY_POINT_CACHE.clear()


# Property tests draw the same examples on every run, so CI never fails by chance; run
# with HYPOTHESIS_PROFILE=explore to search new examples.
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("explore", deadline=None, max_examples=2000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
