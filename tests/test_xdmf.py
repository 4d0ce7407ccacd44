"""The XDMF sidecar's layout, checked without ParaView (tests/test_paraview.py opens it in ParaView):
every data item is a plain HDF dataset whose declared Dimensions and number type are the dataset's
own, the per-frame virtual datasets of the companion file hold exactly frame k of the run, a frame
without particles has no particle grid, and a run moved to another directory still reads."""
import os
import shutil
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from taichidem.io import open_run, write_xdmf
from taichidem.io.xdmf import frames_path

from test_io import _write


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    p = str(tmp_path_factory.mktemp("xdmf") / "run.h5")
    _write(p, n_frames=4)            # counts 50, 50, 50, 51, 51; a moving blade and a static floor
    return p


def _items(xdmf):
    """(grid name, frame index, element tag, attribute name, DataItem) for every data item."""
    root = ET.parse(xdmf).getroot()
    assert root.get("Version") == "3.0"
    frames = root.find("Domain/Grid").findall("Grid")
    out = []
    for k, fr in enumerate(frames):
        for g in fr.findall("Grid"):
            for el in g:
                for it in el.iter("DataItem"):
                    out.append((g.get("Name"), k, el.tag, el.get("Name"), it))
    return frames, out


def _read(xdmf, item):
    fname, ds = item.text.strip().split(":")
    with h5py.File(os.path.join(os.path.dirname(xdmf), fname), "r") as f:
        return f[ds][...], f[ds].dtype


def test_plain_items_match_their_datasets(run):
    x = run + ".xdmf"
    frames, items = _items(x)
    assert len(frames) == 5
    for grid, k, tag, name, it in items:
        assert it.get("Format") == "HDF" and it.get("ItemType") in (None, "Uniform")   # no HyperSlab, no Function
        data, dtype = _read(x, it)
        assert tuple(int(s) for s in it.get("Dimensions").split()) == data.shape
        assert int(it.get("Precision")) == dtype.itemsize
        assert it.get("NumberType") == {"f": "Float", "i": "Int", "u": "UInt"}[dtype.kind]


def test_frame_views_are_the_run_frames(run):
    x = run + ".xdmf"
    _, items = _items(x)
    with open_run(run) as r:
        blade = {w.name: w for w in r.walls}["blade"]
        seen = set()
        for grid, k, tag, name, it in items:
            data, _ = _read(x, it)
            fr = r.frame(k)
            if grid == "particles":
                field = {"Geometry": "position", "Topology": None}.get(tag, name)
                if field is None:                  # vertex connectivity 0..n-1
                    assert np.array_equal(data, np.arange(r.counts[k]))
                else:
                    assert np.array_equal(data, fr[field]), (k, field)
                seen.add(field)
            elif grid == "wall_blade" and tag == "Geometry":
                # world vertices are stored in float32 [m]: rounding at |x| <= 2 mm is <= 1.2e-10 m
                assert np.allclose(data, blade.world_vertices(k), rtol=0, atol=1e-9)
        assert seen == {None, "position", "velocity", "angular_velocity", "force", "radius", "id", "material"}
    with h5py.File(frames_path(x), "r") as v:
        assert v["frames/3/position"].is_virtual     # a view on the run file, not a copy


def test_frame_without_particles_has_no_particle_grid(run, tmp_path):
    p = str(tmp_path / "run.h5")
    shutil.copy(run, p)
    with h5py.File(p, "r+") as f:
        f["particles/all/count/value"][2] = 0
    write_xdmf(p)
    frames, items = _items(p + ".xdmf")
    names = [[g.get("Name") for g in fr.findall("Grid")] for fr in frames]
    assert names[2] == ["wall_blade", "wall_floor"]
    assert all(n == ["particles", "wall_blade", "wall_floor"] for i, n in enumerate(names) if i != 2)


def test_moved_directory_reads(run, tmp_path, monkeypatch):
    d = tmp_path / "moved"
    d.mkdir()
    for suffix in ("", ".xdmf", ".xdmf.h5"):
        shutil.copy(run + suffix, str(d / "run.h5") + suffix)
    monkeypatch.chdir(tmp_path)   # the virtual datasets name run.h5 relative to the companion file, not the cwd
    with h5py.File(str(d / "run.h5.xdmf.h5"), "r") as v, open_run(str(d / "run.h5")) as r:
        assert np.array_equal(v["frames/4/position"][...], r.frame(4)["position"])


def test_full_disk_leaves_no_temporary_file(run, tmp_path, monkeypatch):
    import builtins
    import errno
    from taichidem.io import xdmf as mod
    p = str(tmp_path / "run.h5")
    shutil.copy(run, p)
    write_xdmf(p)
    before = {s: open(p + s, "rb").read() for s in (".xdmf", ".xdmf.h5")}

    def full(path, mode="r", *a, **kw):        # the first write of the companion image hits ENOSPC
        if "w" in mode:
            raise OSError(errno.ENOSPC, "No space left on device", path)
        return builtins.open(path, mode, *a, **kw)
    monkeypatch.setattr(mod, "open", full, raising=False)
    with pytest.raises(OSError) as e:
        write_xdmf(p)
    assert e.value.errno == errno.ENOSPC
    assert sorted(os.listdir(tmp_path)) == ["run.h5", "run.h5.xdmf", "run.h5.xdmf.h5"]   # no .tmp left
    assert {s: open(p + s, "rb").read() for s in (".xdmf", ".xdmf.h5")} == before        # old sidecar intact
