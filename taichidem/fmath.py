"""Transcendental functions for contact terms that work on every backend, in both precisions.

SPIR-V's extended instruction set (GLSL.std.450), which Taichi's Vulkan, Metal and OpenGL backends
compile to, defines ``exp``, ``log``, ``pow`` and ``tanh`` for 16- and 32-bit floats only: a float64 kernel
that calls them does not compile there ("Instruction Log does not 64bits operation"). These wrappers
compile to the plain Taichi call on the CPU and CUDA (float64 exact) and, on a gfx backend in float64,
evaluate the function in float32 and widen the result (relative error ~1e-7, far below the fits they
serve: Mikami's bridge fit, the Gidaspow drag). The choice is made at compile time. :func:`cbrt` is
accurate to ~1e-14 on every backend (JKR's length scale and its closed-form solve need it per pair).
"""
import taichi as ti

from . import runtime

__all__ = ["exp", "log", "pow", "tanh", "cbrt"]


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


@ti.func
def _halley_cbrt(y, x):
    """One Halley step towards x**(1/3) from y > 0 (cubic convergence)."""
    y3 = y * y * y
    return y * ((y3 + 2.0 * x) / (2.0 * y3 + x))        # the ratio first: no x^(4/3) to overflow


@ti.func
def cbrt(x):
    """Cube root of a positive normal number x (float64: 1e-300 ≤ x ≤ 1e300, on a gfx backend
    1e-37 ≤ x ≤ 1e37, float32's range; float32: 1e-37 ≤ x ≤ 1e37) [-].

    On the CPU and CUDA a first guess from the bits (the exponent divided by three: within 3.2 %) and
    two Halley steps (cubic convergence): ≤ 6.5e-15 relative in float64 (about 30 ulps: far below any
    contact law's accuracy; JKR's solve polishes its root with a Newton step anyway), ≤ 2.1e-7 in
    float32. Each step is on the critical path of a contact's force, so the count is the least that
    leaves float64 error at this level (a third step: 7e-16, and 8 % more time per step on a JKR bed).
    On a gfx backend ``pow`` (float32 there, see above) and, in float64, one Halley step (1e-7 → ~1e-15)."""
    y = x * 0.0
    if ti.static(runtime.is_gfx()):
        y = pow(x, 1.0 / 3.0)
        if ti.static(runtime.precision() == "f64"):
            y = _halley_cbrt(y, x)
    elif ti.static(runtime.precision() == "f64"):
        y = ti.bit_cast(ti.bit_cast(x, ti.u64) // ti.u64(3) + ti.u64(0x2A9F7893782DA1CE), ti.f64)
        for _ in ti.static(range(2)):
            y = _halley_cbrt(y, x)
    else:
        y = ti.bit_cast(ti.bit_cast(x, ti.u32) // ti.u32(3) + ti.u32(0x2A51067F), ti.f32)
        for _ in ti.static(range(2)):
            y = _halley_cbrt(y, x)
    return y
