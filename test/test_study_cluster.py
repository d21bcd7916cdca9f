"""docs/studies.md's loopback-only cluster recipe, run as written (free ports instead of 8786/8787, a tiny spec).

Starts the scheduler and the workers of the recipe, runs a study on them with ``--scheduler``,
and checks that every socket any of those processes listens on is on 127.0.0.1, and that the
summary prints the dashboard link and the worker count.
"""

from __future__ import annotations

import os
import re
import shlex
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from core_fixtures import REPO_ROOT

psutil = pytest.importorskip("psutil")
pytest.importorskip("distributed")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _recipe() -> list[str]:
    text = (REPO_ROOT / "docs" / "studies.md").read_text()
    block = next(b for b in re.findall(r"```bash\n(.*?)```", text, re.S) if "dask scheduler" in b)
    return [ln for ln in block.splitlines() if ln.strip()]


def _wait_listening(port: int, proc: subprocess.Popen, timeout: float) -> bool:
    """Until something accepts a connection on 127.0.0.1:``port`` (False: timeout, or ``proc`` exited)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=1.0):
                return True
        except OSError:
            time.sleep(0.05)
    return False


def _listening(procs) -> list[tuple[str, int, int]]:
    out = []
    for p in procs:
        try:
            family = [p] + p.children(recursive=True)
        except psutil.NoSuchProcess:
            continue
        for q in family:
            try:
                out += [
                    (c.laddr.ip, c.laddr.port, q.pid)
                    for c in q.net_connections(kind="inet")
                    if c.status == psutil.CONN_LISTEN
                ]
            except psutil.NoSuchProcess:
                pass
    return out


def test_readme_cluster_recipe_listens_on_loopback_only(tmp_path):
    import yaml

    lines = _recipe()
    assert len(lines) == 3 and lines[0].endswith("&") and lines[1].endswith("&")
    port, dash = _free_port(), _free_port()
    subst = {"8786": str(port), "8787": str(dash)}
    bin_dir = Path(sys.executable).parent
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}
    procs = []
    spec = tmp_path / "spec.yaml"
    spec.write_text(
        yaml.safe_dump(
            {
                "name": "recipe",
                "config": str(REPO_ROOT / "config" / "paper.yaml"),
                "goals": {"grid": {"dx": [-0.01, 0.0], "dy": [0.0, 0.01]}},
                "durations": [1.0],
                "dt": 0.05,
            }
        )
    )
    try:
        for line in lines[:2]:
            words = shlex.split(re.sub(r"\b(8786|8787)\b", lambda m: subst[m.group(1)], line.rstrip("& ")))
            assignments = dict(w.split("=", 1) for w in words if re.match(r"^[A-Z_]+=", w))
            cmd = [w for w in words if not re.match(r"^[A-Z_]+=", w)]
            procs.append(
                subprocess.Popen(
                    cmd,
                    env={**env, **assignments},
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    start_new_session=True,
                )
            )
            if len(procs) == 1:  # the workers connect to a listening scheduler (they would retry anyway)
                assert _wait_listening(port, procs[0], 60.0), "the scheduler did not listen within 60 s"
        words = shlex.split(lines[2].replace("8786", str(port)))
        assert words[:2] == ["coop-dynamics", "study"]
        words[2], words[4] = str(spec), str(tmp_path / "out")
        deadline = time.monotonic() + 120
        from distributed import Client

        while time.monotonic() < deadline:  # the workers registered
            try:
                with Client(f"tcp://127.0.0.1:{port}", timeout="5s") as c:
                    if len(c.scheduler_info()["workers"]) == 2:
                        break
            except OSError:
                pass
            time.sleep(0.5)
        listening = _listening([psutil.Process(p.pid) for p in procs])
        proc = subprocess.run(
            [sys.executable, "-m", "coop_dynamics", *words[1:], "--quiet", "--no-figures"],
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            timeout=300,
            env=env,
        )
        assert proc.returncode == 0, proc.stderr
        assert "4 tasks computed" in proc.stdout and "2 workers now" in proc.stdout
        assert f"dashboard: http://127.0.0.1:{dash}/status" in proc.stdout
        assert len(listening) >= 1 + 1 + 2 * 3  # scheduler and its dashboard; each worker, its nanny, a dashboard
        assert {ip for ip, _, _ in listening} == {"127.0.0.1"}, listening
        assert (port in {p for _, p, _ in listening}) and (dash in {p for _, p, _ in listening})
    finally:
        for p in procs:
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
