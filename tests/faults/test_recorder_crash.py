"""A SIGKILLed recorder: its files hold everything up to its last flush, its restart writes a new segment
and overwrites nothing, the launcher repairs the cut segment once the run has stopped (``tandem recover``,
the cut files kept beside), and on a cut run the tools say what to do in one line."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time

from mcap.reader import make_reader

from shared import codec
from shared.buslog import finished, read_bus_log, segments
from tandem.summary import rerun_cli, summarize
from tests.integration.harness import ROOT, launched, pid_of, wait_for

CLI = [sys.executable, "-m", "tandem"]


def test_a_killed_recorder_loses_at_most_a_second_and_its_run_recovers(tmp_path, fault_report):
    with launched(tmp_path, extra_args=["--duration", "60"]) as run:
        assert wait_for(lambda: run.recordings.exists() and any(run.recordings.iterdir()), 30), run.output()
        run_dir = run.run_dir()
        assert wait_for(lambda: (run_dir / "bus.mcap").exists() and (run_dir / "bus.mcap").stat().st_size > 200_000,
                        40), run.output()
        time.sleep(3.0)
        old = pid_of(run.proc.pid, "recorder")
        os.kill(old, signal.SIGKILL)
        killed_ns = time.time_ns()
        time.sleep(0.3)
        cut = (run_dir / "bus.mcap").read_bytes()                 # what the killed recorder left
        assert wait_for(lambda: (p := pid_of(run.proc.pid, "recorder")) is not None and p != old, 10), run.output()
        new = run_dir / "bus-001.mcap"                              # the new recorder writes on: then stop the run
        assert wait_for(lambda: new.exists() and new.stat().st_size > 100_000, 30), run.output()
        assert run.stop(90) == 0, run.output()
        output = run.output()
    assert [p.name for p in segments(run_dir)] == ["bus.mcap", "bus-001.mcap"]
    assert [p.name for p in segments(run_dir, "run.rrd")] == ["run.rrd", "run-001.rrd"]
    # the restart overwrote nothing (the cut file kept as it was), and the launcher repaired it at the end
    assert (run_dir / "bus.mcap.unfinished").read_bytes() == cut and (run_dir / "run.rrd.unfinished").exists()
    assert finished(run_dir / "bus.mcap") and finished(run_dir / "bus-001.mcap")
    assert "recovered: " in output and (run_dir / "summary.json").exists(), output[-2000:]

    # the run as the killed recorder left it (a launcher killed too): the tools say what is missing, in one line
    cut_run = tmp_path / "cut-run"
    shutil.copytree(run_dir, cut_run)
    for original in cut_run.glob("*.unfinished"):
        original.replace(original.with_suffix(""))
    assert not finished(cut_run / "bus.mcap")
    replayed = subprocess.run([*CLI, "replay", str(cut_run)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    lines = replayed.stderr.strip().splitlines()
    assert replayed.returncode == 2 and len(lines) == 1 and "unfinished" in lines[0] and "tandem recover" in lines[0]
    recovered = subprocess.run([*CLI, "recover", str(cut_run)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert recovered.returncode == 0, recovered.stderr
    assert (cut_run / "bus.mcap").read_bytes() == (run_dir / "bus.mcap").read_bytes()   # the same repair
    for rrd in segments(run_dir, "run.rrd"):
        verify = subprocess.run([rerun_cli(), "rrd", "verify", str(rrd)], capture_output=True, text=True)
        assert verify.returncode == 0, (rrd, verify.stderr[-500:])
    with open(run_dir / "bus.mcap", "rb") as fh:                  # a generic reader reads it whole
        stats = make_reader(fh).get_summary().statistics
    assert stats.message_count > 1000
    last_kept = max(log_time for _, _, log_time, _ in read_bus_log(run_dir / "bus.mcap"))
    assert killed_ns - last_kept <= 1.5e9, (killed_ns - last_kept) / 1e9   # flushed every second
    first_new = min(log_time for _, _, log_time, _ in read_bus_log(run_dir / "bus-001.mcap"))
    assert first_new - killed_ns <= 5e9, (first_new - killed_ns) / 1e9    # the new recorder took over

    s = summarize(run_dir)                                             # every tool reads both segments
    ticks = [codec.decode(p).stamp_ns for seg in segments(run_dir) for k, p, _, _ in read_bus_log(seg)
             if k.endswith("karel/wheels/ticks")]
    assert s["messages"]["ticks"] == len(ticks) and ticks[-1] > killed_ns
    fault_report("SIGKILL of the recorder", "≤ 1 s lost before the kill; a new segment, nothing overwritten; "
                 "the launcher repairs the cut segment at the end (`tandem recover`, the cut file kept)",
                 f"last message kept {(killed_ns - last_kept) / 1e9:.2f} s before the kill; the new segment's first "
                 f"{(first_new - killed_ns) / 1e9:.1f} s after it; recovered: `rerun rrd verify` passes, "
                 f"{stats.message_count} messages read")
