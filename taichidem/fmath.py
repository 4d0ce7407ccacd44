"""Transcendental functions for contact terms that work on every backend, in both precisions.

SPIR-V's extended instruction set (GLSL.std.450), which Taichi's Vulkan, Metal and OpenGL backends
compile to, defines ``exp``, ``log``, ``pow`` and ``tanh`` for 16- and 32-bit floats only: a float64 kernel
that calls them does not compile there ("Instruction Log does not 64bits operation"). These wrappers
compile to the plain Taichi call on the CPU and CUDA (float64 exact) and, on a gfx backend in float64,
evaluate the function in float32 and widen the result (relative error ~1e-7, far below the fits they
serve: Mikami's bridge fit, the Gidaspow drag, JKR's length scale and Newton bounds). The choice is
made at compile time.
"""
import taichi as ti

from . import runtime

__all__ = ["exp", "log", "pow", "tanh"]


def _narrow() -> bool:
    return runtime.is_gfx() and runtime.precision() == "f64"


@ti.func
def exp(x):
    """e**x [-]."""
    r = x * 0.0
    if ti.static(_narrow()):
        r = ti.cast(ti.exp(ti.cast(x, ti.f32)), ti.f64)
    else:
        r = ti.exp(x)
    return r


@ti.func
def log(x):
    """Natural logarithm of x (x > 0)."""
    r = x * 0.0
    if ti.static(_narrow()):
        r = ti.cast(ti.log(ti.cast(x, ti.f32)), ti.f64)
    else:
        r = ti.log(x)
    return r


@ti.func
def pow(x, y):
    """x**y (x >= 0 for a non-integer y)."""
    r = x * 0.0
    if ti.static(_narrow()):
        r = ti.cast(ti.pow(ti.cast(x, ti.f32), ti.cast(y, ti.f32)), ti.f64)
    else:
        r = ti.pow(x, y)
    return r


@ti.func
def tanh(x):
    """Hyperbolic tangent of x."""
    r = x * 0.0
    if ti.static(_narrow()):
        r = ti.cast(ti.tanh(ti.cast(x, ti.f32)), ti.f64)
    else:
        r = ti.tanh(x)
    return r
