"""Evaluate a ContactModel on one hand-made contact record (no engine): for unit tests of terms.

The record is built exactly as ``Engine._contact`` builds it (normal n = +z).
"""
import numpy as np
import taichi as ti

from taichidem import runtime
from taichidem.models.base import contact_type


@ti.data_oriented
class TermProbe:
    def __init__(self, model, scene):
        self.model = model
        self.real = runtime.real()
        self.C = contact_type(self.real)
        pairs = scene.pair_properties()
        self.tables = model._tables(pairs)
        n = len(scene.materials)
        for t, tab in zip(model.terms, self.tables):
            t._allocate(n, self.real, tab)
        self.H = max(1, model.history_size)
        self.hist = ti.Vector.field(self.H, self.real, ())
        self.out = ti.field(self.real, 16)

    def reach(self, radius_max):
        return self.model.reach(self.tables, radius_max)

    @ti.kernel
    def _k(self, delta: ti.f64, Rs: ti.f64, ms: ti.f64, Ri: ti.f64, vn: ti.f64, vtx: ti.f64,
           wx: ti.f64, wy: ti.f64, wz: ti.f64, wrx: ti.f64, wry: ti.f64, wrz: ti.f64, Ii: ti.f64,
           dt: ti.f64, mi: ti.i32, mj: ti.i32, is_wall: ti.i32):
        zero = ti.Vector([0.0, 0.0, 0.0])
        n = ti.Vector([0.0, 0.0, 1.0])
        c = self.C(n=n, delta=delta, Rs=Rs, ms=ms, Ri=Ri, vn=vn, vt=ti.Vector([vtx, 0.0, 0.0]),
                   wi=ti.Vector([wx, wy, wz]), wrel=ti.Vector([wrx, wry, wrz]), Ii=Ii, dt=dt, mi=mi, mj=mj,
                   is_wall=is_wall, fn=0.0, kn=0.0, fn_off=0.0, a=0.0, touch=0, ft=zero, torque=zero, bond=0)
        c, h = self.model.evaluate(c, self.hist[None])
        self.hist[None] = h
        self.out[0] = c.fn
        self.out[1] = c.kn
        self.out[2] = c.fn_off
        self.out[3] = c.a
        self.out[4] = c.touch
        self.out[5] = c.bond
        for q in ti.static(range(3)):
            self.out[6 + q] = c.ft[q]
            self.out[9 + q] = c.torque[q]

    def __call__(self, delta, Rs, *, ms=1e-9, Ri=None, vn=0.0, vt=0.0, w=(0, 0, 0), wrel=None, Ii=1e-18,
                 dt=1e-7, mi=0, mj=0, is_wall=0):
        Ri = 2 * Rs if Ri is None else Ri
        wrel = w if wrel is None else wrel
        self._k(float(delta), float(Rs), float(ms), float(Ri), float(vn), float(vt), *map(float, w),
                *map(float, wrel), float(Ii), float(dt), int(mi), int(mj), int(is_wall))
        o = self.out.to_numpy()
        return {"fn": o[0], "kn": o[1], "fn_off": o[2], "a": o[3], "touch": int(o[4]), "bond": int(o[5]),
                "ft": o[6:9].copy(), "torque": o[9:12].copy()}

    def reset(self):
        self.hist.fill(0.0)

    @property
    def history(self):
        return np.asarray(self.hist.to_numpy()).reshape(-1)


#: Columns of a :class:`BatchProbe` input row (floats) and output row.
BATCH_IN = ("nx", "ny", "nz", "delta", "Rs", "ms", "Ri", "vn", "vtx", "vty", "vtz", "wix", "wiy", "wiz",
            "wrx", "wry", "wrz", "Ii", "dt")
BATCH_OUT = ("fn", "kn", "fn_off", "a", "touch", "bond", "ftx", "fty", "ftz", "tqx", "tqy", "tqz")


@ti.data_oriented
class BatchProbe:
    """Evaluate a ContactModel on K hand-made contact records at once, each keeping its own history
    between calls: one compiled kernel per model, however many records and steps.

    ``step(rows, ints)``: ``rows`` (K, len(BATCH_IN)) floats, ``ints`` (K, 3) = (mi, mj, is_wall); returns
    (K, len(BATCH_OUT)) outputs; ``history`` is the (K, H) history after the call."""

    def __init__(self, model, scene, K: int):
        self.model = model
        self.real = runtime.real()
        self.C = contact_type(self.real)
        self.tables = model._tables(scene.pair_properties())
        n = len(scene.materials)
        for t, tab in zip(model.terms, self.tables):
            t._allocate(n, self.real, tab)
        self.K = K
        self.H = max(1, model.history_size)
        self.hist = ti.Vector.field(self.H, self.real, K)
        self.inp = ti.field(self.real, (K, len(BATCH_IN)))
        self.iin = ti.field(ti.i32, (K, 3))
        self.out = ti.field(self.real, (K, len(BATCH_OUT)))

    def reach(self, radius_max):
        return self.model.reach(self.tables, radius_max)

    @ti.kernel
    def _k(self):
        for k in range(self.K):
            q = ti.Vector([self.inp[k, j] for j in ti.static(range(len(BATCH_IN)))])
            zero = ti.Vector([0.0, 0.0, 0.0])
            c = self.C(n=ti.Vector([q[0], q[1], q[2]]), delta=q[3], Rs=q[4], ms=q[5], Ri=q[6], vn=q[7],
                       vt=ti.Vector([q[8], q[9], q[10]]), wi=ti.Vector([q[11], q[12], q[13]]),
                       wrel=ti.Vector([q[14], q[15], q[16]]), Ii=q[17], dt=q[18], mi=self.iin[k, 0],
                       mj=self.iin[k, 1], is_wall=self.iin[k, 2], fn=0.0, kn=0.0, fn_off=0.0, a=0.0, touch=0,
                       ft=zero, torque=zero, bond=0)
            c, h = self.model.evaluate(c, self.hist[k])
            self.hist[k] = h
            o = ti.Vector([c.fn, c.kn, c.fn_off, c.a, ti.cast(c.touch, self.real), ti.cast(c.bond, self.real),
                           c.ft[0], c.ft[1], c.ft[2], c.torque[0], c.torque[1], c.torque[2]])
            for j in ti.static(range(len(BATCH_OUT))):
                self.out[k, j] = o[j]

    def step(self, rows, ints):
        dt = np.float64 if self.real == ti.f64 else np.float32
        self.inp.from_numpy(np.ascontiguousarray(rows, dtype=dt))
        self.iin.from_numpy(np.ascontiguousarray(ints, dtype=np.int32))
        self._k()
        return self.out.to_numpy().astype(np.float64)

    @property
    def history(self):
        return self.hist.to_numpy().astype(np.float64).reshape(self.K, self.H)
