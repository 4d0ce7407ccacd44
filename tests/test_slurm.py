"""The Slurm executor against a real one-node Slurm cluster on localhost (Debian's slurm-wlm and munge,
started by the fixture, stopped afterwards; .ci/run installs them)."""
from __future__ import annotations

import json
import os
import re
import glob
import subprocess
import time

import pytest

from slurm_cluster import SlurmCluster, missing_binaries
from test_sweep import write_study

pytestmark = [pytest.mark.slow, pytest.mark.external]

_missing = missing_binaries()
if _missing:
    pytest.skip(f"Slurm/munge binaries missing ({', '.join(_missing)}): apt-get install slurm-wlm munge",
                allow_module_level=True)
pytest.importorskip("submitit", reason="the slurm executor needs submitit (pip install 'taichidem[sweep]')")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    cl = SlurmCluster(str(tmp_path_factory.mktemp("slurm")), cpus=2)
    cl.start()
    yield cl
    cl.stop()


def _diagnose(cluster, jid, case_dir, log) -> str:
    """What a failed requeue left behind: the case log, the job's submitit log and the controller's lines
    about the job."""
    out = ["--- case log.txt (end)", log[-2500:]]
    base = jid.split("_")[0]
    for f in sorted(glob.glob(os.path.join(case_dir, "..", ".submitit", f"{base}*", "*_log.*"))):
        out += [f"--- {f} (end)", open(f, errors="replace").read()[-2500:]]
    try:
        lines = open(os.path.join(cluster.root, "slurmctld.log"), errors="replace").read().splitlines()
        out += ["--- slurmctld.log lines of the job"] + [x for x in lines if f"JobId={base}" in x][-30:]
    except OSError:
        pass
    return "\n".join(out)


def _wait_for(pred, timeout, what):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if pred():
            return
        time.sleep(0.5)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def test_six_case_sweep_on_slurm_skips_finished_and_resumes_a_cancelled_case(cluster, tmp_path):
    from taichidem.sweep import collect, load_sweep, submit_slurm, wait_slurm
    from taichidem.sweep.case import latest_checkpoint
    from taichidem.sweep.executors import squeue_ids
    p = write_study(tmp_path, """
        [sweep]
        name = "slurm6"
        out = "runs"
        realisations = 3
        checkpoint_every = 100
        [grid]
        "materials.steel.friction" = [0.1, 0.8]
        [executor.slurm]
        time = "10 min"
        cpus_per_task = 1
    """, steps=300)
    sw = load_sweep(p)
    msgs = []
    rep, jobs = submit_slurm(sw, echo=msgs.append)
    assert len(jobs) == 6 and len({j.job_id.split("_")[0] for _, j in jobs}) == 1      # one job array
    rep = wait_slurm(jobs, timeout=400, echo=msgs.append)
    assert sorted(rep.done) == sorted(c.id for c in sw.cases), msgs
    for c in sw.cases:
        s = json.load(open(os.path.join(c.dir, "summary.json")))
        assert s["metrics"]["step"] == 300 and s["threads"] == 1              # cpus_per_task
    # submitted again: nothing to submit
    rep2, jobs2 = submit_slurm(load_sweep(p), echo=msgs.append)
    assert not jobs2 and sorted(rep2.skipped) == sorted(c.id for c in sw.cases)
    res = collect(sw.out)
    assert len(res["rows"]) == 6 and {pt["n"] for pt in res["points"]} == {3}
    assert {r["point"]["materials.steel.friction"] for r in res["rows"]} == {0.1, 0.8}

    # a longer case, cancelled with scancel after its first checkpoint, resumes from it when submitted again
    p3 = write_study(tmp_path, """
        [sweep]
        name = "slurm6"
        out = "runs"
        checkpoint_every = 200
        [[cases]]
        "materials.steel.friction" = 0.4
        [executor.slurm]
        time = "10 min"
    """, steps=15000, name="long.toml")
    sw3 = load_sweep(p3)
    (c3,) = sw3.cases
    _, jobs3 = submit_slurm(sw3, echo=msgs.append)
    (job_id,) = [j.job_id for _, j in jobs3]
    _wait_for(lambda: latest_checkpoint(c3.dir) is not None, 300, "the first checkpoint of the long case")
    subprocess.run(["scancel", job_id.split("_")[0]], check=True)
    _wait_for(lambda: not squeue_ids([job_id]), 120, "the cancelled job to leave the queue")
    assert not os.path.exists(os.path.join(c3.dir, "summary.json"))
    ck = latest_checkpoint(c3.dir)
    step_ck = int(re.search(r"checkpoint_(\d+)", ck).group(1))
    assert 0 < step_ck < 15000
    rep4, jobs4 = submit_slurm(load_sweep(p3), echo=msgs.append)
    assert len(jobs4) == 1
    rep4 = wait_slurm(jobs4, timeout=400, echo=msgs.append)
    assert rep4.done == [c3.id], open(os.path.join(c3.dir, "log.txt")).read()[-3000:]
    s = json.load(open(os.path.join(c3.dir, "summary.json")))
    assert s["resumed_from"] is not None and s["metrics"]["step"] == 15000
    log = open(os.path.join(c3.dir, "log.txt")).read()
    m = re.findall(r"resumed from \S+ at step (\d+)", log)
    assert m and int(m[-1]) >= step_ck

    # the time-limit warning (submitit's signal, USR2) checkpoints the case and requeues the task, which
    # resumes from that checkpoint and finishes in the same submission
    p5 = write_study(tmp_path, """
        [sweep]
        name = "slurm6"
        out = "runs"
        checkpoint_every = 200
        [[cases]]
        "materials.steel.friction" = 0.6
        [executor.slurm]
        time = "10 min"
    """, steps=15000, name="requeue.toml")
    sw5 = load_sweep(p5)
    (c5,) = sw5.cases
    _, jobs5 = submit_slurm(sw5, echo=msgs.append)
    _wait_for(lambda: latest_checkpoint(c5.dir) is not None, 300, "the first checkpoint of the requeued case")
    jid = jobs5[0][1].job_id
    jobs5[0][1]._interrupt(timeout=True)

    # Slurm makes a requeued job eligible again only after the cluster's credential lifetime (cred_expire,
    # 10 s in the test cluster's slurm.conf); forcing an earlier start gets the job killed for a revoked
    # credential, so the test waits as a user would
    rep5 = wait_slurm(jobs5, timeout=400, echo=msgs.append)
    log = open(os.path.join(c5.dir, "log.txt")).read()
    assert rep5.done == [c5.id], _diagnose(cluster, jid, c5.dir, log)
    assert "SIGTERM received" in log and re.search(r"resumed from \S+ at step [1-9]\d*", log), log[-3000:]
    assert json.load(open(os.path.join(c5.dir, "summary.json")))["metrics"]["step"] == 15000
