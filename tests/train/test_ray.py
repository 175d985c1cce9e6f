"""The recipe's sweep on hydra's Ray launcher against a local Ray cluster this module starts itself (2 seeds x 2
cycles; docs/cluster.md).

Needs the ``ray`` extra (``pip install -e ".[ray]"``); skips without it. The cluster listens on 127.0.0.1 only, sends
no usage statistics, runs no dashboard, lives in its own temporary folder and is stopped (every process of it, by
pid) when the module ends.
"""
from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TINY = ["experiment=small", "task=FetchPush", "method=hgg", "episodes=4", "updates_per_episode=2", "warmup_steps=100",
        "eval_episodes=4", "batch_size=32", "buffer_episodes=40", "hidden=32", "threads=1", "cycles=2"]

pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# Ports Ray's head binds by default whatever --port says (dashboard, client server, dashboard agent's HTTP): ray
# start refuses a worker-port block that holds one ("... trying to use a port number 52365 that is used by other
# components").
RAY_FIXED_PORTS = (8265, 10001, 52365)
WORKER_PORTS = 200


def _head_port() -> int:
    """A free port for the head whose worker block (the next ``WORKER_PORTS`` ports) holds none of Ray's fixed ones."""
    while True:
        port = _free_port()
        if not any(port <= p <= port + WORKER_PORTS for p in RAY_FIXED_PORTS) and port + WORKER_PORTS < 65536:
            return port


def _cluster_pids(temp_dir: str) -> list[int]:
    """Processes whose command line names this cluster's temporary folder (Ray's own processes name it)."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes()
            except OSError:
                continue
            if temp_dir.encode() in cmd and int(d.name) != os.getpid():
                pids.append(int(d.name))
    return pids


def _listening(pids: list[int]) -> set[str]:
    """The local addresses (hex, as /proc/net/tcp* gives them) of the TCP sockets these processes listen on."""
    inodes = set()
    for pid in pids:
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                link = os.readlink(fd)
                if link.startswith("socket:["):
                    inodes.add(link[8:-1])
        except OSError:
            continue
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for row in Path(table).read_text().splitlines()[1:]:
            f = row.split()
            if f[3] == "0A" and f[9] in inodes:          # state LISTEN, owned by one of them
                out.add(f[1].split(":")[0])
    return out


LOOPBACK = {"0100007F", "0000000000000000FFFF00000100007F", "00000000000000000000000001000000"}

_TOKEN = secrets.token_hex(32)   # Ray >= 2.5x authenticates with a token by default: this cluster's own


def ray_env(**extra: str) -> dict[str, str]:
    """The environment of the cluster and its drivers: no usage statistics, this cluster's token, this checkout
    importable, EGL."""
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}   # none of the caller's cluster settings
    # RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0: Ray's single-machine mode, in which the node's address is 127.0.0.1 and
    # every server listens there (with the default, Ray picks the host's outward address and listens on all)
    return {**env, "RAY_USAGE_STATS_ENABLED": "0", "RAY_DISABLE_DOCKER_CPU_WARNING": "1", "RAY_AUTH_TOKEN": _TOKEN,
            "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
            "RAY_ENABLE_UV_RUN_RUNTIME_ENV": "0", "PYTHONPATH": path, "MUJOCO_GL": "egl", "LP_NUM_THREADS": "0",
            "PYTHONUNBUFFERED": "1", **extra}


@pytest.fixture(scope="module")
def ray_cluster():
    """A one-node Ray cluster on 127.0.0.1 with 2 CPUs: yields ``(address, work_dir)``; ``work_dir`` is the head's and
    its workers' current directory. Stopped with SIGTERM to ``ray start --block``'s process group; what is still
    alive 5 s later is killed by pid (Ray's own graceful stop of an idle one-node cluster takes about 30 s, most of
    it waiting on the raylet and the GCS server), and no process of the cluster may be left."""
    pytest.importorskip("ray")
    pytest.importorskip("hydra_plugins.hydra_ray_launcher")
    temp_dir = tempfile.mkdtemp(prefix="ray")           # short: Ray's Unix sockets live under it (108-byte limit)
    work = Path(temp_dir) / "work"
    work.mkdir()
    port = _head_port()
    address = f"127.0.0.1:{port}"
    ray = shutil.which("ray", path=os.path.dirname(sys.executable)) or shutil.which("ray")
    cmd = [ray, "start", "--head", "--block", f"--port={port}", "--node-ip-address=127.0.0.1", "--num-cpus=2",
           "--num-gpus=0", "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={temp_dir}",
           "--object-store-memory=100000000", f"--min-worker-port={port + 1}",
           f"--max-worker-port={port + WORKER_PORTS}"]
    log = open(Path(temp_dir) / "ray-start.log", "w")
    head = subprocess.Popen(cmd, cwd=work, env=ray_env(), stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while True:
            if head.poll() is not None:
                pytest.fail(f"ray start exited with {head.returncode}:\n{Path(log.name).read_text()[-3000:]}")
            p = subprocess.run([ray, "status", f"--address={address}"], env=ray_env(), capture_output=True, text=True,
                               timeout=60)
            if p.returncode == 0 and "CPU" in p.stdout:
                break
            if time.monotonic() > deadline:
                pytest.fail(f"the Ray head did not come up in 120 s:\n{Path(log.name).read_text()[-3000:]}")
            time.sleep(1)
        listening = _listening(_cluster_pids(temp_dir))
        assert listening and listening <= LOOPBACK, f"Ray listens beyond 127.0.0.1: {listening - LOOPBACK}"
        yield address, work
    finally:
        if head.poll() is None:
            os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pass
        for pid in _cluster_pids(temp_dir):              # the head among them (its --temp-dir): this cluster's only
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        head.wait()
        deadline = time.monotonic() + 30
        while (left := _cluster_pids(temp_dir)) and time.monotonic() < deadline:
            time.sleep(0.2)
        log.close()
        shutil.rmtree(temp_dir, ignore_errors=True)
        assert not left, f"Ray processes outlived SIGKILL: {left}"


def test_sweep_on_ray_launcher(ray_cluster, tmp_path):
    """``--multirun hydra/launcher=ray`` of 2 seeds against the running cluster: both runs complete, each in its own
    run_dir, and hydra's own files go where the recipe's sweep config puts them (runs/.multirun/<time>/<job>)."""
    address, work = ray_cluster
    runs = tmp_path / "runs"
    cmd = [sys.executable, str(ROOT / "recipes" / "train.py"), "--multirun", "hydra/launcher=ray",
           f"hydra.launcher.ray.init.address={address}",
           # the launcher sets a default object store size, which ray.init refuses when it joins a running cluster
           "+hydra.launcher.ray.init.object_store_memory=null",
           *TINY, "seed=0,1", f"run_dir={runs}/" + "${seed}"]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=ray_env(), timeout=900, cwd=work)
    seconds = time.perf_counter() - t0
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-4000:]
    assert "Ray Launcher is launching 2 jobs" in p.stdout + p.stderr
    for seed in (0, 1):
        run = runs / str(seed)
        result = json.loads((run / "result.json").read_text())
        assert (result["seed"], result["cycle"], result["method"]) == (seed, 2, "hgg")
        success = (run / "log" / "scalars" / "test" / "success.csv").read_text().split()
        assert [int(r.split(",")[0]) for r in success] == [1, 2]
        assert json.loads((run / "config.json").read_text())["seed"] == seed
    sweeps = list((work / "runs" / ".multirun").iterdir())      # hydra's own outputs: the recipe's hydra.sweep.dir
    assert len(sweeps) == 1 and (sweeps[0] / "multirun.yaml").exists()
    assert sorted(d.name for d in sweeps[0].iterdir() if d.is_dir()) == ["0", "1"]
    print(f"ray sweep: 2 runs x 2 cycles in {seconds:.1f} s")
