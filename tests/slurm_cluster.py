"""A one-node Slurm cluster on localhost for the Slurm executor tests: munged, slurmctld and slurmd started
by hand (no systemd) with a generated slurm.conf, state and logs in a temporary directory, no
accounting (submitit then reads job states from the queue only), no cgroups.

    with SlurmCluster(tmpdir) as cl:        # sets SLURM_CONF for this process and its children
        subprocess.run(["sbatch", ...])
"""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time

BINARIES = ("munged", "mungekey", "slurmctld", "slurmd", "sbatch", "squeue", "scancel", "sinfo")


def missing_binaries() -> list[str]:
    return [b for b in BINARIES if shutil.which(b) is None and not os.path.exists(f"/usr/sbin/{b}")]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _which(b):
    return shutil.which(b) or f"/usr/sbin/{b}"


class SlurmCluster:
    def __init__(self, root: str, *, cpus: int = 2):
        self.root = os.path.abspath(root)
        self.cpus = cpus
        self.procs = []
        self.env_old = {}

    def _write_conf(self):
        r = self.root
        mem = 1000
        try:
            with open("/proc/meminfo") as fh:
                mem = min(4000, int(fh.readline().split()[1]) // 1024 // 2)
        except OSError:
            pass
        conf = f"""ClusterName=taichidemtest
SlurmctldHost=localhost
SlurmUser=root
SlurmdUser=root
SlurmctldPort={_free_port()}
SlurmdPort={_free_port()}
AuthType=auth/munge
CredType=cred/munge
# cred_expire: a requeued job waits this long (default 120 s) before it may start again; its old
# credential is revoked until then, and a job started within that window is killed ('credential revoked')
AuthInfo=socket={self.socket},cred_expire=10
StateSaveLocation={r}/state
SlurmdSpoolDir={r}/spool
SlurmctldPidFile={r}/slurmctld.pid
SlurmdPidFile={r}/slurmd.pid
SlurmctldLogFile={r}/slurmctld.log
SlurmdLogFile={r}/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
SlurmctldTimeout=30
SlurmdTimeout=30
KillWait=15
MinJobAge=2
NodeName=localhost NodeHostname=localhost NodeAddr=127.0.0.1 CPUs={self.cpus} RealMemory={mem} State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
"""
        self.conf = os.path.join(r, "slurm.conf")
        with open(self.conf, "w") as fh:
            fh.write(conf)

    def start(self, timeout: float = 60.0):
        r = self.root
        for d in ("state", "spool", "munge"):
            os.makedirs(os.path.join(r, d), exist_ok=True)
        os.chmod(os.path.join(r, "munge"), 0o700)
        self.socket = os.path.join(r, "munge", "munge.socket")
        key = os.path.join(r, "munge", "munge.key")
        subprocess.run([_which("mungekey"), "-c", "-f", "-k", key], check=True, capture_output=True)
        os.chmod(key, 0o400)
        self._write_conf()
        subprocess.run([_which("munged"), "-f", f"--socket={self.socket}", f"--key-file={key}",
                        f"--log-file={r}/munge/munged.log", f"--pid-file={r}/munge/munged.pid",
                        f"--seed-file={r}/munge/munged.seed"], check=True, capture_output=True)
        self.env_old = {k: os.environ.get(k) for k in ("SLURM_CONF",)}
        os.environ["SLURM_CONF"] = self.conf
        env = dict(os.environ)
        subprocess.run([_which("slurmctld"), "-c", "-f", self.conf], check=True, capture_output=True, env=env)
        subprocess.run([_which("slurmd"), "-f", self.conf, "-N", "localhost"], check=True, capture_output=True,
                       env=env)
        t0 = time.time()
        while time.time() - t0 < timeout:
            out = subprocess.run(["sinfo", "-h", "-N", "-o", "%t"], capture_output=True, text=True, env=env)
            if out.returncode == 0 and out.stdout.strip() in ("idle", "mix", "alloc"):
                return self
            time.sleep(0.5)
        raise RuntimeError(f"the test Slurm cluster did not come up in {timeout:.0f} s: sinfo says "
                           f"{out.stdout.strip() or out.stderr.strip()!r}; logs in {r}")

    def _kill_pidfile(self, path):
        try:
            with open(path) as fh:
                pid = int(fh.read().strip())
        except (OSError, ValueError):
            return
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:
            return
        for _ in range(100):
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.1)
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass

    def stop(self):
        subprocess.run(["scancel", "--user=root"], capture_output=True)
        r = self.root
        self._kill_pidfile(f"{r}/slurmd.pid")
        self._kill_pidfile(f"{r}/slurmctld.pid")
        self._kill_pidfile(f"{r}/munge/munged.pid")
        for k, v in self.env_old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
