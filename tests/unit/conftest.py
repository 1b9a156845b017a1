"""Model fixtures shared by the unit tests."""
from pathlib import Path

import pytest

from model.params import load_pump
from model.system import PumpSystem

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = ROOT / "configs" / "pumps" / "reference.yaml"


@pytest.fixture(scope="session")
def reference_pump():
    return load_pump(REFERENCE)


@pytest.fixture(scope="session")
def reference_system(reference_pump):
    return PumpSystem(reference_pump)


@pytest.fixture(scope="session")
def reference_path():
    return REFERENCE
