"""Test set-up: the arch comes from TAICHIDEM_ARCH (default cpu), never from TI_ARCH; float64 by default."""
import os

import pytest

import taichidem as td


def pytest_configure(config):
    td.init(arch=os.environ.get("TAICHIDEM_ARCH", "cpu"), precision="f64")


#: Taichi 1.7 crashes (a segfault) once one process holds about 512 field trees, and a tree is never
#: freed; a Simulation adds about 5. A test worker that builds a few hundred simulations would crash, so
#: each test module starts on a fresh runtime once the count passes this budget (a module builds far
#: fewer than (512 - 300) / 5 simulations).
FIELD_TREE_BUDGET = 300


@pytest.fixture(scope="module", autouse=True)
def _fresh_runtime_before_the_field_trees_run_out():
    from taichi.lang import impl
    prog = impl.get_runtime().prog
    if prog is not None and prog.get_snode_tree_size() > FIELD_TREE_BUDGET:
        td.init(arch=os.environ.get("TAICHIDEM_ARCH", "cpu"), precision="f64")
    yield


@pytest.fixture
def f64():
    """Make sure the runtime is float64 (a test that switched to f32 re-initialises)."""
    from taichidem import runtime
    if runtime.precision() != "f64":
        td.init(arch=os.environ.get("TAICHIDEM_ARCH", "cpu"), precision="f64")
    yield
