"""A service's ``[services.<name>.launch] nice`` applies on the wall clock, not on the simulation clock (where
every lockstep node holds the clock, docs/clock.md §2), and only after its start (``shared.runtime.START_S``):
a restarted service comes back at full priority. Each case is a fresh process: a nice cannot be undone."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.integration.harness import ROOT

# the priority at once, then of every thread (the main one and one started before the change) after the start
PROBE = """
import os, threading, time
from shared import runtime
from shared.runtime import Service
started = threading.Event()
worker = threading.Thread(target=lambda: (started.set(), time.sleep(60)), daemon=True)
worker.start(); started.wait()
Service('camera', argv=['--deploy', {deploy!r}])
at_start = os.nice(0)
time.sleep(runtime.START_S + 1.0)
print(at_start, *sorted({{os.getpriority(os.PRIO_PROCESS, int(t)) for t in os.listdir('/proc/self/task')}}))
"""


@pytest.mark.parametrize(("clock", "nice"), [("wall", 10), ("sim", 0)])
def test_the_camera_is_niced_on_the_wall_clock_only_after_its_start(tmp_path, clock, nice):
    deploy = tmp_path / "deploy.toml"
    deploy.write_text(f'base = "{ROOT / "deploy/sim.toml"}"\n[run]\nclock = "{clock}"\n'
                      f'[services.camera.launch]\nnice = 10\n')
    done = subprocess.run([sys.executable, "-c", PROBE.format(deploy=str(deploy))], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    base = os.nice(0)                                   # this process's: the probe's starts from it
    at_start, *threads = (int(v) for v in done.stdout.split())
    assert at_start == base, done.stdout                # its start at full priority
    assert threads == [min(19, base + nice)], done.stdout     # then every thread it has, lowered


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
