"""The run file opened in ParaView as users open it: ``pvpython`` (Debian's ``paraview`` and
``python3-paraview`` packages, installed by .ci/run) reads ``run.h5.xdmf`` through ``OpenDataFile``
(File > Open picks ParaView's default XDMF reader, Xdmf3ReaderS) and through the legacy "XDMF Reader".
Every time step must show exactly the run's particles (count, positions, radius, id, the point
arrays) and the walls (the moving blade at that frame's pose), with nothing on stderr that VTK
reports as an error or warning. Skipped only when ``pvpython`` is not installed."""
import json
import os
import shutil
import subprocess

import numpy as np
import pytest

from taichidem.io import open_run

from test_io import _write

PVPYTHON = shutil.which("pvpython")
pytestmark = [pytest.mark.external,
              pytest.mark.skipif(PVPYTHON is None, reason="pvpython not installed (apt-get install paraview python3-paraview)")]

# pvpython script: read the sidecar with one reader, print one JSON line per time step
_PROBE = r"""
import json, sys
from paraview.simple import OpenDataFile, XDMFReader
from paraview import servermanager as sm
fn, which = sys.argv[1], sys.argv[2]
if which == "default":
    r = OpenDataFile(fn)
else:
    r = XDMFReader(FileNames=[fn])
    r.PointArrayStatus = r.GetProperty("PointArrayInfo")[::2]
r.UpdatePipelineInformation()
print("READER " + r.GetXMLName(), flush=True)
for t in r.TimestepValues:
    r.UpdatePipeline(t)
    d = sm.Fetch(r)
    it = d.NewIterator()
    it.InitTraversal()
    blocks = []
    while not it.IsDoneWithTraversal():
        b = it.GetCurrentDataObject()
        md = it.GetCurrentMetaData()
        pd = b.GetPointData()
        arrays = {}
        for i in range(pd.GetNumberOfArrays()):
            a = pd.GetArray(i)
            arrays[a.GetName()] = [a.GetTuple(j) for j in range(a.GetNumberOfTuples())]
        blocks.append({"name": md.Get(d.NAME()) if md is not None and md.Has(d.NAME()) else None,
                       "points": [b.GetPoint(j) for j in range(b.GetNumberOfPoints())],
                       "cell_types": sorted({b.GetCellType(j) for j in range(b.GetNumberOfCells())}),
                       "n_cells": b.GetNumberOfCells(), "arrays": arrays})
        it.GoToNextItem()
    print("STEP " + json.dumps({"time": t, "blocks": blocks}), flush=True)
"""

VTK_VERTEX, VTK_POLY_VERTEX, VTK_TRIANGLE = 1, 2, 5


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("pv")
    p = str(d / "run.h5")
    _write(p, n_frames=4)          # 50 particles, insertion and removal at step 30 (counts 50, 50, 50, 51, 51)
    (d / "probe.py").write_text(_PROBE)
    return p


def _probe(run, which):
    # run from another directory: the sidecar and its virtual datasets must name files relative to themselves
    cwd = os.path.dirname(os.path.dirname(run))
    out = subprocess.run([PVPYTHON, "--force-offscreen-rendering", os.path.join(os.path.dirname(run), "probe.py"),
                          run + ".xdmf", which], capture_output=True, text=True, timeout=300, cwd=cwd)
    assert out.returncode == 0, out.stderr[-3000:]
    reader = [ln[7:] for ln in out.stdout.splitlines() if ln.startswith("READER ")]
    steps = [json.loads(ln[5:]) for ln in out.stdout.splitlines() if ln.startswith("STEP ")]
    # VTK reports problems as "ERROR: In ...", "Warning: In ..." or "ERR" lines (Xdmf2)
    bad = [ln for ln in (out.stdout + out.stderr).splitlines()
           if "ERR" in ln or "Warning" in ln or "Skipping unrecognized" in ln]
    return reader, steps, bad


def _check(run, steps, by_name):
    with open_run(run) as r:
        assert len(steps) == r.n_frames == 5
        assert np.allclose([s["time"] for s in steps], r.times, rtol=1e-12, atol=0)
        blade, floor = {w.name: w for w in r.walls}["blade"], {w.name: w for w in r.walls}["floor"]
        for k, s in enumerate(steps):
            fr = r.frame(k)
            blocks = s["blocks"]
            assert len(blocks) == 3           # particles and two walls
            if by_name:   # the legacy reader names the blocks after the grids ("[k]" appended past frame 0)
                names = [b["name"].split("[")[0] for b in blocks]
                assert names == ["particles", "wall_blade", "wall_floor"]
            parts, wb, wf = blocks          # grid order of the sidecar
            n = int(r.counts[k])
            assert len(parts["points"]) == n == len(fr["id"])
            # one one-point cell per particle, so that ParaView's representations draw them (Xdmf3 makes
            # one-point poly-vertices, the legacy reader vertices)
            assert parts["n_cells"] == n and parts["cell_types"] in ([VTK_VERTEX], [VTK_POLY_VERTEX])
            # values pass through float32 (the run's precision) unchanged: exact
            assert np.array_equal(np.array(parts["points"]), fr["position"].astype(np.float64))
            a = parts["arrays"]
            assert set(a) == {"velocity", "angular_velocity", "force", "radius", "id", "material"}
            assert np.array_equal(np.array(a["radius"])[:, 0], fr["radius"].astype(np.float64))
            assert np.array_equal(np.array(a["id"])[:, 0], fr["id"])
            assert np.array_equal(np.array(a["material"])[:, 0], fr["material"])
            for name in ("velocity", "angular_velocity", "force"):
                assert np.array_equal(np.array(a[name]), fr[name].astype(np.float64))
            for blk, w in ((wb, blade), (wf, floor)):
                assert blk["cell_types"] == [VTK_TRIANGLE] and blk["n_cells"] == len(w.faces)
                # vertices stored in float32 [m]: rounding at |x| <= 2 mm is <= 2e-3 * 2**-24 = 1.2e-10 m
                assert np.allclose(blk["points"], w.world_vertices(k), rtol=0, atol=1e-9)
        # the blade moves 10 um per frame: the probe saw it move
        assert not np.allclose(steps[0]["blocks"][1]["points"], steps[-1]["blocks"][1]["points"])


def test_open_data_file_default_reader(run):
    reader, steps, bad = _probe(run, "default")
    assert reader == ["Xdmf3ReaderS"]     # what File > Open picks for .xdmf
    assert bad == []
    _check(run, steps, by_name=False)     # Xdmf3ReaderS merges a spatial collection into unnamed pieces


def test_legacy_xdmf_reader(run):
    reader, steps, bad = _probe(run, "legacy")
    assert reader == ["XdmfReader"]
    assert bad == []
    _check(run, steps, by_name=True)
