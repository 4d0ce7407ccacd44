"""Test set-up: the arch comes from TAICHIDEM_ARCH (default cpu), never from TI_ARCH; float64 by default."""
import os

import pytest

import taichidem as td


def pytest_configure(config):
    td.init(arch=os.environ.get("TAICHIDEM_ARCH", "cpu"), precision="f64")


@pytest.fixture
def f64():
    """Make sure the runtime is float64 (a test that switched to f32 re-initialises)."""
    from taichidem import runtime
    if runtime.precision() != "f64":
        td.init(arch=os.environ.get("TAICHIDEM_ARCH", "cpu"), precision="f64")
    yield
