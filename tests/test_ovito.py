"""The exports opened in OVITO as users open them: the ``ovito`` Python module (pip, the ``viewers``
extra; CI installs it) imports the VTP/PVD series of ``taichidem export --format vtp`` and the LIGGGHTS
dump of ``--format dump`` with ``ovito.io.import_file`` and format auto-detection. Every frame must
hold exactly the run's particles, with the radius, id, velocity, force and angular velocity mapped to
OVITO's standard properties (Radius, Particle Identifier, Velocity, Force, Angular Velocity), and the
frame count and times of the run. Skipped only when ``ovito`` is not installed. OVITO runs in a
subprocess (its Qt libraries stay out of the test process)."""
import importlib.util
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from taichidem.io import export_dump, export_vtp, open_run

from test_io import _write

pytestmark = pytest.mark.skipif(importlib.util.find_spec("ovito") is None,
                                reason="ovito not installed (pip install ovito, or the project's [viewers] extra)")

_PROBE = r"""
import json, sys
from ovito.io import import_file
for fn in sys.argv[1:]:
    p = import_file(fn)
    frames = []
    for k in range(p.num_frames):
        d = p.compute(k)
        P = d.particles
        meshes = [o for o in d.objects if type(o).__name__ == "SurfaceMesh"]
        frames.append({"time": d.attributes.get("Time"), "timestep": d.attributes.get("Timestep"),
                       "props": {name: P[name][...].tolist() for name in P.keys()} if P is not None else None,
                       "meshes": [{"vertices": m.vertices["Position"][...].tolist(), "n_faces": m.faces.count}
                                  for m in meshes]})
    print("FILE " + json.dumps({"file": fn, "frames": frames}), flush=True)
"""


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    d = tmp_path_factory.mktemp("ovito")
    p = str(d / "run.h5")
    _write(p, n_frames=4, precision="f64")   # 50 particles, insertion and removal at step 30; float64 throughout
    export_vtp(p, d / "vtp")
    export_dump(p, d / "dump", single_file=True)
    export_dump(p, d / "dumps")
    (d / "probe.py").write_text(_PROBE)
    files = [str(d / "vtp" / "particles.pvd"), str(d / "vtp" / "particles_000003.vtp"),
             str(d / "dump" / "dump.liggghts"), str(d / "dumps" / "dump_*.liggghts"),
             str(d / "vtp" / "wall_blade.pvd")]
    res = subprocess.run([sys.executable, str(d / "probe.py"), *files], capture_output=True, text=True,
                         timeout=300, cwd=str(d))
    assert res.returncode == 0, res.stderr[-3000:]
    got = {}
    for ln in res.stdout.splitlines():
        if ln.startswith("FILE "):
            o = json.loads(ln[5:])
            got[os.path.relpath(o["file"], d)] = o["frames"]
    return p, got


def _check_frame(fr, props, *, exact):
    # the dump prints 10 significant digits (%.9e): relative error <= 5e-10; the VTP is binary float64: exact
    close = (lambda a, b: np.array_equal(a, b)) if exact else (lambda a, b: np.allclose(a, b, rtol=1e-9, atol=0))
    assert len(props["Position"]) == len(fr["id"])
    assert np.array_equal(props["Particle Identifier"], fr["id"])
    assert close(props["Position"], fr["position"])
    # OVITO keeps Radius in single precision: relative rounding <= 2**-24 = 6e-8
    assert np.allclose(props["Radius"], fr["radius"], rtol=1e-7, atol=0)
    for prop, field in (("Velocity", "velocity"), ("Force", "force"), ("Angular Velocity", "angular_velocity")):
        assert close(props[prop], fr[field]), prop


def test_pvd_series(out):
    p, got = out
    frames = got[os.path.join("vtp", "particles.pvd")]
    with open_run(p) as r:
        assert len(frames) == r.n_frames == 5
        assert [len(f["props"]["Position"]) for f in frames] == list(r.counts) == [50, 50, 50, 51, 51]
        assert np.allclose([f["time"] for f in frames], r.times, rtol=1e-12, atol=0)
        for k, f in enumerate(frames):
            _check_frame(r.frame(k), f["props"], exact=True)
            assert np.array_equal(f["props"]["Mass"], r.frame(k)["mass"])
            assert np.array_equal(f["props"]["material"], r.frame(k)["material"])


def test_single_vtp(out):
    p, got = out
    frames = got[os.path.join("vtp", "particles_000003.vtp")]
    assert len(frames) == 1
    with open_run(p) as r:
        _check_frame(r.frame(3), frames[0]["props"], exact=True)


def test_dump(out):
    p, got = out
    for key in (os.path.join("dump", "dump.liggghts"), os.path.join("dumps", "dump_*.liggghts")):
        frames = got[key]
        with open_run(p) as r:
            assert len(frames) == r.n_frames == 5
            assert [f["timestep"] for f in frames] == [int(s) for s in r.steps]
            for k, f in enumerate(frames):
                fr = r.frame(k)
                _check_frame(fr, f["props"], exact=False)
                # LIGGGHTS atom type = material index + 1
                assert np.array_equal(f["props"]["Particle Type"], fr["material"] + 1)


def test_wall_series(out):
    p, got = out
    frames = got[os.path.join("vtp", "wall_blade.pvd")]
    with open_run(p) as r:
        blade = {w.name: w for w in r.walls}["blade"]
        assert len(frames) == r.n_frames == 5            # one frame per step (walls.pvd's parts would add frames)
        assert np.allclose([f["time"] for f in frames], r.times, rtol=1e-12, atol=0)
        for k, f in enumerate(frames):
            assert f["props"] is None and len(f["meshes"]) == 1
            m = f["meshes"][0]
            assert m["n_faces"] == len(blade.faces) == 1
            # the export writes float64 of the run's float64 world vertices: exact
            assert np.array_equal(m["vertices"], blade.world_vertices(k))
