"""Reliability of the run files and of `taichidem run` (issue 28, the file part): truncated, foreign and
corrupt run files fail fast with one line; repair salvages a truncated tail or says it cannot; a second
Ctrl-C inside a block writes no checkpoint; a full disk stops the run with one line, the last good
checkpoint intact; checkpoint retention counts the checkpoints of earlier sessions; bad export/plot
arguments are one-line exit-2 errors. Real run files from short CLI runs (subprocess)."""
import errno
import os
import shutil
import subprocess
import sys
import tempfile
import time

import h5py
import numpy as np
import pytest

from taichidem.io import OutputError, RunFileError, open_run, read_checkpoint, repair, save_checkpoint
from helpers import BOX_STUDY_HEAD

CONFIG = BOX_STUDY_HEAD + """gravity = [0.0, 0.0, -5e4]
[run]
steps = 300
[output.hdf5]
path = "out/run.h5"
every_steps = 20
[output.checkpoint]
directory = "out/ckpt"
every_steps = 100
keep = 5
"""


def _cmd():
    exe = shutil.which("taichidem")
    return [exe] if exe else [sys.executable, "-m", "taichidem.app.cli"]


def _cli(args, cwd, timeout=240):
    t0 = time.monotonic()
    p = subprocess.run(_cmd() + args, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    return p, time.monotonic() - t0


def _err_lines(p):
    """stderr without Taichi's banner lines and the progress lines ("HH:MM:SS run: ...")."""
    import re
    prog = re.compile(r"^\d\d:\d\d:\d\d \w+: ")
    return [ln for ln in p.stderr.splitlines() if ln.strip() and not ln.startswith("[Taichi]")
            and not prog.match(ln)]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A complete run (16 frames, checkpoints at 100, 200, 300)."""
    d = tmp_path_factory.mktemp("made")
    (d / "study.toml").write_text(CONFIG)
    p, _ = _cli(["run", "study.toml", "--plain"], d)
    assert p.returncode == 0, p.stdout + p.stderr
    return d


def _cut(src, dst, size):
    with open(src, "rb") as fh:
        data = fh.read(size)
    with open(dst, "wb") as fh:
        fh.write(data)
    old = time.time() - 60                    # not a live writer's file
    os.utime(dst, (old, old))
    return dst


# ---------------------------------------------------------------------------------------------- reading
def test_truncated_file_fails_fast_everywhere(made, tmp_path):
    full = os.path.getsize(made / "out/run.h5")
    bad = _cut(made / "out/run.h5", tmp_path / "run.h5", 65536)
    want = f"run.h5: truncated (stored end of file {full} B, actual 65536 B)"
    t0 = time.monotonic()
    with pytest.raises(RunFileError) as e:
        open_run(bad)
    assert time.monotonic() - t0 < 2.0
    assert str(e.value).endswith(want) and "\n" not in str(e.value)
    for sub in (["info", "run.h5"], ["export", "run.h5", "--format", "dump", "--out", "d"],
                ["plot", "run.h5", "--out", "p"], ["view", "run.h5", "--port", "18931"]):
        if sub[0] == "view":
            pytest.importorskip("viser")
        p, el = _cli(sub, tmp_path, timeout=120)
        assert p.returncode == 2, p.stdout + p.stderr
        lines = _err_lines(p)
        assert len(lines) == 1 and lines[0].endswith(want), p.stderr
        assert el < 60                          # was > 300 s (the SWMR reader retried every read)


def test_foreign_and_corrupt_files(made, tmp_path):
    (tmp_path / "notes.h5").write_text("not HDF5 at all\n")
    (tmp_path / "empty.h5").write_bytes(b"")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = np.arange(3)
    shutil.copy(made / "out/ckpt/checkpoint_000000000300.h5", tmp_path / "ckpt.h5")
    # corrupt: garbage over the metadata after the superblock
    data = bytearray((made / "out/run.h5").read_bytes())
    data[200:6000] = os.urandom(5800)
    (tmp_path / "corrupt.h5").write_bytes(bytes(data))
    expect = {"notes.h5": "not an HDF5 file (no HDF5 signature)", "empty.h5": "not an HDF5 file (empty)",
              "other.h5": "not a taichidem run file (no /particles/all)",
              "ckpt.h5": "a taichidem checkpoint, not a run file", "corrupt.h5": "corrupt ("}
    for name, msg in expect.items():
        t0 = time.monotonic()
        with pytest.raises(RunFileError) as e:
            open_run(tmp_path / name)
        assert time.monotonic() - t0 < 5.0, name
        assert msg in str(e.value) and str(e.value).startswith(str(tmp_path / name)), (name, str(e.value))
    p, el = _cli(["info", "corrupt.h5"], tmp_path, timeout=120)
    assert p.returncode == 2 and len(_err_lines(p)) == 1 and "corrupt" in p.stderr, p.stderr
    p, _ = _cli(["repair", "notes.h5"], tmp_path, timeout=120)
    assert p.returncode == 2 and len(_err_lines(p)) == 1 and "not an HDF5 file" in p.stderr, p.stderr
    assert (tmp_path / "notes.h5").exists() and not (tmp_path / "notes.h5.bak").exists()


def test_repair_salvages_a_truncated_tail_or_says_it_cannot(made, tmp_path):
    src = made / "out/run.h5"
    n = open_run(src).n_frames
    _cut(src, tmp_path / "tail.h5", os.path.getsize(src) - 500)
    p, _ = _cli(["repair", "tail.h5", "--out", "fixed.h5"], tmp_path, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    assert f"salvaged tail.h5 (truncated) -> fixed.h5: {n} complete frames" in p.stdout
    with open_run(tmp_path / "fixed.h5") as r:
        assert r.n_frames == n and r.frame(-1)["step"] == 300
    with h5py.File(tmp_path / "fixed.h5", "r") as f:        # a plain file any tool opens
        assert int(f["particles/all/n_frames"][()]) == n
    # cut deep: the frame index is gone -- plain refusal, nothing written, the input left as it was
    _cut(src, tmp_path / "deep.h5", 65536)
    p, _ = _cli(["repair", "deep.h5", "--out", "fixed2.h5"], tmp_path, timeout=120)
    assert p.returncode == 2 and len(_err_lines(p)) == 1 and "deep.h5: cannot salvage" in p.stderr, p.stderr
    assert not (tmp_path / "fixed2.h5").exists() and not list(tmp_path.glob("*-tmp"))
    assert os.path.getsize(tmp_path / "deep.h5") == 65536
    with pytest.raises(RunFileError, match="cannot salvage"):
        repair(tmp_path / "deep.h5")
    assert not (tmp_path / "deep.h5.bak").exists()


def test_export_and_plot_argument_errors_are_one_line(made):
    d = made
    for args, msg in ((["export", "out/run.h5", "--format", "dump", "--out", "x", "--frames", "99"], "out of range"),
                      (["export", "out/run.h5", "--format", "vtp", "--out", "x", "--frames", "a,b"],
                       "is not a frame index"),
                      (["plot", "out/run.h5", "--out", "x", "--cell", "100"], "needs an explicit unit"),
                      (["plot", "out/run.h5", "--out", "x", "--cell", "-1 um"], "positive length"),
                      (["plot", "out/run.h5", "--out", "x", "--frame", "99"], "out of range")):
        p, _ = _cli(args, d, timeout=120)
        lines = _err_lines(p)
        assert p.returncode == 2 and len(lines) == 1 and msg in lines[0], (args, p.stderr)
        assert "Traceback" not in p.stderr


# ---------------------------------------------------------------------------------------------- running
_ABORT = r"""
import os, signal, sys
import taichidem.simulation as S
orig, fired = S.Simulation._rebuild, []
def rebuild(self, *a, **k):
    if self.step >= 150 and not fired:               # the first rebuild after the checkpoint at step 100
        fired.append(self.step)
        os.kill(os.getpid(), signal.SIGINT)          # first Ctrl-C: stop after this block
        os.kill(os.getpid(), signal.SIGINT)          # second: KeyboardInterrupt here, inside the block
    return orig(self, *a, **k)
S.Simulation._rebuild = rebuild
from taichidem.app.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_second_interrupt_inside_a_block_writes_no_checkpoint(tmp_path):
    """A KeyboardInterrupt raised (by the second SIGINT's handler) inside a neighbour-list rebuild, i.e.
    in the middle of a block: no checkpoint for that step; the last good one is named and resumes."""
    (tmp_path / "study.toml").write_text(CONFIG.replace("steps = 300", "steps = 100000"))
    (tmp_path / "abort.py").write_text(_ABORT)
    p = subprocess.run([sys.executable, "abort.py", "run", "study.toml", "--plain"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=240)
    assert p.returncode == 130, p.stdout + p.stderr
    assert "no checkpoint was written" in p.stderr and "Traceback" not in p.stderr, p.stderr
    ck = sorted(os.listdir(tmp_path / "out/ckpt"))
    assert ck == ["checkpoint_000000000100.h5"], ck   # no checkpoint labelled with the aborted step
    assert "last good checkpoint: " in p.stderr and "checkpoint_000000000100.h5 (step 100)" in p.stderr
    assert "interrupted at step" not in p.stdout
    with open_run(tmp_path / "out/run.h5") as r:      # the run file ends at its last complete frame
        assert r.n_frames >= 6 and all(s % 20 == 0 for s in r.steps)
    # resume from the named checkpoint: retention (keep=2) counts the checkpoint already there
    p = subprocess.run(_cmd() + ["run", "study.toml", "--plain", "--resume", "out/ckpt/checkpoint_000000000100.h5",
                                 "--set", "run.steps=400", "--set", "output.checkpoint.keep=2"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stdout + p.stderr
    assert sorted(os.listdir(tmp_path / "out/ckpt")) == ["checkpoint_000000000300.h5", "checkpoint_000000000400.h5"]
    with open_run(tmp_path / "out/run.h5") as r:
        assert r.steps[-1] == 400 and np.all(np.diff(r.steps) == 20)


class _State:
    """A stand-in with a state_dict (no engine) for checkpoint writes."""

    def __init__(self, nbytes, step=1):
        self.step, self.time, self.dt, self.capacity = step, step * 1e-6, 1e-6, 1
        self.x = np.random.default_rng(0).random(nbytes // 8)

    def state_dict(self):
        return {"x": self.x}


@pytest.fixture
def tiny_disk():
    """A 3 MiB tmpfs (root only)."""
    d = tempfile.mkdtemp(prefix="td_full_")
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3M", "tmpfs", d], capture_output=True, text=True)
    if p.returncode != 0:
        os.rmdir(d)
        pytest.skip(f"cannot mount a tmpfs to fill up (needs root): {p.stderr.strip()}")
    try:
        yield d
    finally:
        subprocess.run(["umount", d], capture_output=True)
        os.rmdir(d)


def test_full_disk_checkpoint_keeps_the_previous_one(tiny_disk):
    path = os.path.join(tiny_disk, "ckpt.h5")
    save_checkpoint(_State(1000, step=1), path)
    with pytest.raises(OutputError) as e:
        save_checkpoint(_State(4 << 20, step=2), path)   # does not fit: real ENOSPC from the tmpfs
    assert e.value.errno == errno.ENOSPC and "No space left on device" in str(e.value)
    assert read_checkpoint(path)[1]["step"] == 1           # the earlier file under that name is intact
    assert os.listdir(tiny_disk) == ["ckpt.h5"]            # no temporary file left


def test_full_disk_stops_the_run_with_one_line(tiny_disk, tmp_path):
    """A run filling a 3 MiB tmpfs: one line, exit 2, the last good checkpoint intact, and the run file
    closed cleanly with its complete frames (it used to end in h5py tracebacks and a segfault)."""
    (tmp_path / "study.toml").write_text(CONFIG.replace("steps = 300", "steps = 2000")
                                         .replace("every_steps = 20", "every_steps = 4"))
    p, _ = _cli(["run", "study.toml", "--plain", "--out", tiny_disk], tmp_path)
    lines = _err_lines(p)
    assert p.returncode == 2, p.stdout + p.stderr
    assert len(lines) == 1 and "No space left on device" in lines[0], p.stderr
    assert lines[0].startswith("taichidem run: error: ") and "last good checkpoint: " in lines[0]
    ck = sorted(f for f in os.listdir(os.path.join(tiny_disk, "out/ckpt")))
    assert ck and all(f.endswith(".h5") for f in ck), ck   # no .tmp left
    st, meta = read_checkpoint(os.path.join(tiny_disk, "out/ckpt", ck[-1]))
    assert meta["step"] % 100 == 0 and f"(step {meta['step']})" in lines[0]
    with h5py.File(os.path.join(tiny_disk, "out/run.h5"), "r") as f:   # plain open: closed cleanly
        nf = int(f["particles/all/n_frames"][()])
    assert nf > 10
    assert not [f for f in os.listdir(os.path.join(tiny_disk, "out")) if f.endswith(".reserve")]
