"""Test set-up: the arch comes from TAICHIDEM_ARCH (default cpu), never from TI_ARCH; float64 by default."""
import os

import pytest

import taichidem as td

# Compiling dominates the tests' run time (most scenes have a few hundred spheres and run a few hundred
# steps): skip Taichi's advanced optimisation passes (about 35-40 % less compile time, same arithmetic),
# in this process and in the `taichidem` subprocesses the tests start. TAICHIDEM_FAST_COMPILE=0 turns it off.
os.environ.setdefault("TAICHIDEM_FAST_COMPILE", "1")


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
    # a module that switched to float32 (a parametrised f32 case) hands the next module float64 again:
    # under xdist the next module on this worker is any module, and most assume the float64 default
    from taichidem import runtime
    if runtime.precision() != "f64":
        td.init(arch=os.environ.get("TAICHIDEM_ARCH", "cpu"), precision="f64")


@pytest.fixture
def f64():
    """Make sure the runtime is float64 (a test that switched to f32 re-initialises)."""
    from taichidem import runtime
    if runtime.precision() != "f64":
        td.init(arch=os.environ.get("TAICHIDEM_ARCH", "cpu"), precision="f64")
    yield


@pytest.hookimpl(tryfirst=True)       # before xdist's own hook, which reads the mark under loadgroup
def pytest_collection_modifyitems(config, items):
    """Keep each module that has a module-scoped fixture of its own on one xdist worker.

    Such a fixture builds (and compiles) a simulation once for several tests; under ``-n 2`` with the
    default ``--dist load`` the tests of a module are dealt out to both workers in turn, so each worker
    builds it. Marking the module's tests ``xdist_group`` (by module) makes ``--dist loadgroup`` (CI)
    run them on one worker; the other tests are dealt out as before. No effect without xdist or with
    another ``--dist``."""
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None or getattr(item, "module", None) is None:
            continue
        mod_id = item.nodeid.split("::", 1)[0]
        own = any(fd.scope == "module" and fd.baseid == mod_id
                  for defs in info.name2fixturedefs.values() for fd in defs)
        if own:
            item.add_marker(pytest.mark.xdist_group(mod_id))
