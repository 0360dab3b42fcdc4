"""A service's ``[services.<name>.launch] nice`` applies on the wall clock, not on the simulation clock (where
every lockstep node holds the clock, docs/clock.md §2), and only after its start (``shared.runtime.START_S``):
a restarted service comes back at full priority. Each case is a fresh process: a nice cannot be undone."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.integration.harness import ROOT

# the priority and CPUs at once, then of every thread (the main one and one started before the change) after the
# start
PROBE = """
import os, threading, time
from shared import runtime
from shared.runtime import Service
started = threading.Event()
worker = threading.Thread(target=lambda: (started.set(), time.sleep(60)), daemon=True)
worker.start(); started.wait()
Service('camera', argv=['--deploy', {deploy!r}])
at_start = os.nice(0), len(os.sched_getaffinity(0))
time.sleep(runtime.START_S + 1.0)
tasks = [int(t) for t in os.listdir('/proc/self/task')]
print(*at_start, *sorted({{os.getpriority(os.PRIO_PROCESS, t) for t in tasks}}), '|',
      *sorted({{','.join(map(str, sorted(os.sched_getaffinity(t)))) for t in tasks}}))
"""

CPUS = sorted(os.sched_getaffinity(0))


@pytest.mark.parametrize(("clock", "nice", "cpus"), [("wall", 10, CPUS[-1:]), ("sim", 0, CPUS)])
def test_the_camera_is_niced_and_kept_to_its_cpus_on_the_wall_clock_only_after_its_start(tmp_path, clock, nice,
                                                                                        cpus):
    deploy = tmp_path / "deploy.toml"
    deploy.write_text(f'base = "{ROOT / "deploy/sim.toml"}"\n[run]\nclock = "{clock}"\n'
                      f'[services.camera.launch]\nnice = 10\ncpus = [-1, 99]\n')
    done = subprocess.run([sys.executable, "-c", PROBE.format(deploy=str(deploy))], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    base = os.nice(0)                                   # this process's: the probe's starts from it
    before, after = done.stdout.split("|")
    at_start, n_cpus, *threads = (int(v) for v in before.split())
    assert (at_start, n_cpus) == (base, len(CPUS)), done.stdout     # its start at full priority, on every CPU
    assert threads == [min(19, base + nice)], done.stdout            # then every thread it has, lowered
    assert after.split() == [",".join(map(str, cpus))], done.stdout   # and on the last CPU (99: there is none)
    assert clock == "sim" or "this host has" in done.stderr         # the missing CPU is said


SETTLE = """
import gc, sys
from shared.runtime import SWITCH_INTERVAL_S, settle_for_latency
table = [[i] for i in range(50_000)]              # a start-up heap: the node's tables
before = gc.get_freeze_count()
settle_for_latency()
print(before, gc.get_freeze_count(), sys.getswitchinterval() == SWITCH_INTERVAL_S)
"""


def test_a_settled_service_has_its_start_up_heap_frozen_and_a_short_switch_interval():
    done = subprocess.run([sys.executable, "-c", SETTLE], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    before, frozen, short = done.stdout.split()
    assert int(before) == 0 and int(frozen) > 50_000      # the tables are out of the collector's generations
    assert short == "True"
