"""A SIGKILLed launcher: every service ends with it, the recorder closes its files, the port is free again."""

from __future__ import annotations

import os
import signal
import subprocess
import time

from mcap.reader import make_reader

from shared.buslog import finished, segments
from tandem.summary import rerun_cli
from tests.integration.harness import children_of, launched, pid_alive, wait_for


def test_a_killed_launcher_takes_its_services_with_it_and_leaves_whole_recordings(tmp_path, fault_report):
    with launched(tmp_path, extra_args=["--duration", "60"]) as run:
        assert wait_for(lambda: run.recordings.exists() and any(run.recordings.iterdir()), 30), run.output()
        run_dir = run.run_dir()
        assert wait_for(lambda: (run_dir / "bus.mcap").exists() and (run_dir / "bus.mcap").stat().st_size > 200_000,
                        40), run.output()
        time.sleep(2.0)                  # two more of the recorder's 1 s flushes: a few hundred messages in the log
        children = children_of(run.proc.pid)
        assert len(children) >= 8, children
        os.kill(run.proc.pid, signal.SIGKILL)
        killed = time.monotonic()
        run.proc.wait(10)
        assert wait_for(lambda: not any(pid_alive(p) for p in children), 10), \
            {p: n for p, n in children.items() if pid_alive(p)}
        gone_s = time.monotonic() - killed
    assert [p.name for p in segments(run_dir)] == ["bus.mcap"]           # nothing restarted: no new segment
    assert finished(run_dir / "bus.mcap")                                 # closed by the recorder, not cut
    with open(run_dir / "bus.mcap", "rb") as fh:
        messages = make_reader(fh).get_summary().statistics.message_count
    assert messages > 300
    verify = subprocess.run([rerun_cli(), "rrd", "verify", str(run_dir / "run.rrd")], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr[-500:]
    fault_report("SIGKILL of the launcher", "every service ends with it; the recordings are whole",
                 f"all {len(children)} services gone {gone_s:.1f} s after the kill; bus.mcap finished "
                 f"({messages} messages), run.rrd verified")
