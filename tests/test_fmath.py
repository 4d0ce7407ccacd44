"""taichidem.fmath: the backend-safe transcendental helpers, against numpy on the runtime's backend.

The cube root (a bit-level first guess and Halley steps on the CPU, float32 ``pow`` plus a Halley step on
gfx backends in float64) is checked over 600 decades of positive normal numbers (74 where float32's
range bounds it): it feeds JKR's length
scale and its closed-form solve on every pair, so a wrong guess constant or a missing step would show as
a relative error far above round-off."""
import numpy as np
import pytest
import taichi as ti

import taichidem as td  # noqa: F401  (the runtime comes from conftest)
from taichidem import fmath, runtime


@pytest.mark.gpu_path
def test_cbrt_to_round_off_over_the_normal_range():
    f64 = runtime.precision() == "f64"
    cubes = np.array([0.125, 1.0, 8.0, 27.0, 1000.0])
    # float64 over 600 decades; float32, and float64 on a gfx backend (float32 ``pow`` first), over 74
    wide = np.geomspace(1e-300, 1e300, 6001) if f64 and not runtime.is_gfx() else np.geomspace(1e-37, 1e37, 6001)
    x = np.concatenate([wide, cubes]).astype(np.float64 if f64 else np.float32)
    n = len(x)
    xi = ti.field(runtime.real(), n)
    yo = ti.field(runtime.real(), n)
    xi.from_numpy(x)

    @ti.kernel
    def k():
        for i in range(n):
            yo[i] = fmath.cbrt(xi[i])
    k()
    y = yo.to_numpy().astype(np.float64)
    err = np.abs(y / np.cbrt(x.astype(np.float64)) - 1.0)
    # two Halley steps from a guess within 3.2 %: float64 ≤ 6.5e-15 (measured 6.4e-15 over 1e-200..1e200;
    # on gfx float32's pow and one step, ~1e-15), float32 ≤ 2.1e-7; bound at about twice that. A wrong
    # guess constant or a missing step gives 1e-5 or worse
    assert err.max() < (1.3e-14 if f64 else 4e-7)
    np.testing.assert_allclose(y[-len(cubes):], [0.5, 1.0, 2.0, 3.0, 10.0], rtol=1.3e-14 if f64 else 4e-7)
