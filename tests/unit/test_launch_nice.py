"""A service's ``[services.<name>.launch] nice`` applies on the wall clock, not on the simulation clock (where
every lockstep node holds the clock, docs/clock.md §2). Each case is a fresh process: a nice cannot be undone."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.integration.harness import ROOT

PROBE = "import os; from shared.runtime import Service; Service('camera', argv=['--deploy', {deploy!r}]); print(os.nice(0))"


@pytest.mark.parametrize(("clock", "nice"), [("wall", 10), ("sim", 0)])
def test_the_camera_is_niced_on_the_wall_clock_only(tmp_path, clock, nice):
    deploy = tmp_path / "deploy.toml"
    deploy.write_text(f'base = "{ROOT / "deploy/sim.toml"}"\n[run]\nclock = "{clock}"\n'
                      f'[services.camera.launch]\nnice = 10\n')
    done = subprocess.run([sys.executable, "-c", PROBE.format(deploy=str(deploy))], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    assert int(done.stdout.split()[-1]) == min(19, os.nice(0) + nice), done.stdout     # this process's, plus
