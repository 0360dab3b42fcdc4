"""A launched service ends when its launcher dies, even by SIGKILL (no cleanup of its own)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CHILD = ("import signal, sys, time\n"
         "from shared.runtime import die_with_launcher\n"
         "signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))\n"
         "die_with_launcher()\n"
         "print('ready', flush=True)\n"
         "time.sleep(60)\n")
LAUNCHER = ("import os, subprocess, sys, time\n"
            "env = {**os.environ, 'TANDEM_LAUNCHER_PID': str(os.getpid())}\n"
            "p = subprocess.Popen([sys.executable, '-c', sys.argv[1]], env=env, start_new_session=True)\n"
            "print(p.pid, flush=True)\n"
            "time.sleep(60)\n")


def _gone(pid: int, within_s: float) -> bool:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        try:
            state = Path(f"/proc/{pid}/status").read_text().split("State:")[1].split()[0]
        except (FileNotFoundError, IndexError):
            return True
        if state == "Z":
            return True
        time.sleep(0.05)
    return False


def test_a_child_dies_with_its_killed_launcher():
    launcher = subprocess.Popen([sys.executable, "-c", LAUNCHER, CHILD], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    child = None
    try:
        child = int(launcher.stdout.readline())
        assert launcher.stdout.readline().strip() == "ready"
        assert not _gone(child, 0.3)                      # alive while the launcher lives
        launcher.kill()                                   # SIGKILL: the launcher cleans nothing up
        launcher.wait()
        assert _gone(child, 5.0)
    finally:
        launcher.kill()
        if child is not None and not _gone(child, 0.0):
            os.kill(child, signal.SIGKILL)


def test_a_service_started_by_hand_is_left_alone():
    env = {k: v for k, v in os.environ.items() if k != "TANDEM_LAUNCHER_PID"}
    p = subprocess.Popen([sys.executable, "-c", CHILD], cwd=ROOT, stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert p.stdout.readline().strip() == "ready"
        assert p.poll() is None
    finally:
        p.kill()
        p.wait()


def test_a_child_whose_launcher_already_died_stops_at_once():
    env = {**os.environ, "TANDEM_LAUNCHER_PID": "1"}         # not our parent: the launcher is gone
    p = subprocess.run([sys.executable, "-c", CHILD], cwd=ROOT, capture_output=True, text=True, env=env, timeout=30)
    assert p.returncode == 0 and "ready" not in p.stdout


HANGING = ("import time\n"
           "import shared.runtime as runtime\n"
           "runtime.STOP_GRACE_S = 1.0\n"
           "svc = runtime.Service('world', None, ['--deploy', 'deploy/sim.toml'])\n"
           "print('ready', flush=True)\n"
           "while True:\n"
           "    time.sleep(1)            # a shutdown that never ends (a session close hanging on a dead hub)\n")


def test_a_service_whose_shutdown_hangs_is_gone_shortly_after_the_grace():
    child = subprocess.Popen([sys.executable, "-c", HANGING], cwd=ROOT, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        child.send_signal(signal.SIGTERM)
        rc = child.wait(10)
    finally:
        if child.poll() is None:
            child.kill()
    assert rc == 1
    assert "still stopping 1 s after the signal: exiting" in child.stderr.read()
