"""Shared fixtures: the read-only reference data in ../shared/data.

The data folder is found from BONEMECH_SHARED_DATA or, by default, ../shared/data
beside the repository (where CI puts it). A missing folder fails the tests that
need it loudly instead of skipping them.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path:
    env = os.environ.get("BONEMECH_SHARED_DATA")
    d = Path(env) if env else REPO.parent / "shared" / "data"
    if not d.is_dir():
        raise RuntimeError(
            f"reference data not found at {d}; set BONEMECH_SHARED_DATA to the shared/data folder"
        )
    return d


@pytest.fixture(scope="session", autouse=True)
def _run_in_temporary_directory(tmp_path_factory):
    """OpenSim writes opensim.log into the working directory: keep it out of the
    repository and out of the read-only reference data."""
    old = os.getcwd()
    os.chdir(tmp_path_factory.mktemp("cwd"))
    yield
    os.chdir(old)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    return shared_data_dir()


@pytest.fixture(scope="session")
def gait2392_dir(shared_data) -> Path:
    return shared_data / "opensim" / "gait2392"


@pytest.fixture(scope="session")
def gait10dof_dir(shared_data) -> Path:
    return shared_data / "opensim" / "gait10dof18musc"
