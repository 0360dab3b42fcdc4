"""End-to-end figures of the running system: latency from source stamp to receipt, CPU per service.

Launches ``deploy/sim.toml`` with scenario 1 (every service its own process)
for ``--seconds``, listens from this separate process, and prints:

* latency from a message's source stamp (a camera frame's truth instant for
  the humanoid pose; a wheel sample's instant for Karel's pose) to its receipt
  here, p50/p99/max;
* each service's CPU share (user + system time over the window, from /proc).

    .venv/bin/python bench/bench_pipeline.py [--seconds 40]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from shared.bus import Bus, BusConfig  # noqa: E402
from tandem.launcher import free_port  # noqa: E402
from tests.integration.harness import children_of, wait_for  # noqa: E402

TICK_S = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK_S


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--scenario", default="deploy/scenarios/scenario1.toml")
    args = ap.parse_args()
    port = free_port()
    out = tempfile.mkdtemp(prefix="tandem-bench-")
    deploy = Path(out) / "deploy.toml"
    deploy.write_text((ROOT / "deploy/sim.toml").read_text().replace('recordings_dir = "recordings"',
                                                                      f'recordings_dir = "{out}"'))
    proc = subprocess.Popen([sys.executable, "-m", "tandem", "launch", str(deploy), "--scenario", args.scenario,
                             "--port", str(port), "--duration", str(args.seconds + 30)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        with Bus(BusConfig(connect=[f"tcp/127.0.0.1:{port}"]), "bench") as bus:
            k = bus.keys
            inboxes = {name: bus.subscribe(getattr(k, name), raw=True, depth=100000)
                       for name in ("humanoid_pose", "karel_pose", "lines", "marker")}
            assert wait_for(lambda: inboxes["humanoid_pose"].received > 10, 60), "no humanoid pose within 60 s"
            for inbox in inboxes.values():
                inbox.drain()
            procs = {cmd.split("-m services.")[1].split()[0]: pid for pid, cmd in children_of(proc.pid).items()
                     if "-m services." in cmd}
            cpu0 = {n: cpu_seconds(p) for n, p in procs.items()}
            t0 = time.monotonic()
            time.sleep(args.seconds)
            wall = time.monotonic() - t0
            cpu = {n: (cpu_seconds(p) - cpu0[n]) / wall for n, p in procs.items()}
            from shared import codec
            print(f"window {wall:.0f} s of scenario {args.scenario}, every service its own process")
            for name, inbox in inboxes.items():
                lat = np.array([(recv - codec.decode(p).stamp_ns) * 1e-6 for _, p, recv in inbox.drain()])
                if len(lat):
                    print(f"  {name:14s} {len(lat) / wall:6.1f} msg/s  stamp-to-receipt latency p50 "
                          f"{np.percentile(lat, 50):6.1f} ms  p99 {np.percentile(lat, 99):6.1f} ms  max {lat.max():6.1f} ms")
            print("  CPU share per service (one core = 100%):")
            for n, c in sorted(cpu.items(), key=lambda x: -x[1]):
                print(f"    {n:12s} {100 * c:5.1f}%")
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        proc.wait(60)


if __name__ == "__main__":
    main()
