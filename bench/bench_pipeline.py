"""End-to-end figures of the running system: latency from source stamp to receipt, CPU per service.

Launches ``deploy/sim.toml`` with scenario 1 (every service its own process)
for ``--seconds``, listens from this separate process, and prints:

* the pose latency of the system itself: from a camera frame reaching the bus
  to the humanoid pose of that frame reaching this process, and from a wheel
  sample reaching the bus to Karel's pose of that sample (the control pose),
  p50/p99/max; and from each message's source stamp to its receipt (which adds
  the camera's own latency, ``latency_offset_ms`` before the frame's arrival);
* each service's CPU share (user + system time over the window, from /proc)
  and memory (resident set), and their totals;
* the recording's size per second (bus.mcap and run.rrd of the whole run).

    .venv/bin/python bench/bench_pipeline.py [--seconds 120] [--deploy deploy/sim.toml] [--json FILE]

``--tree DIR`` runs the deployment of another checkout (its deploy file,
scenario and services) and measures it the same way, for a before and after:

    git worktree add ../before d46a339
    .venv/bin/python bench/bench_pipeline.py --tree ../before --launcher shared.cli
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from shared import codec  # noqa: E402
from shared.bus import Bus, BusConfig  # noqa: E402
from shared.config import dump_toml, read_toml  # noqa: E402
from shared.runtime import process_cpu_s  # noqa: E402
from tandem.launcher import free_port  # noqa: E402
from tests.integration.harness import children_of, wait_for  # noqa: E402


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return 0.0


def percentiles(values: list[float]) -> dict[str, float]:
    a = np.array(values)
    return {"n": int(len(a)), "p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max())} if len(a) else {"n": 0}


def hop_latency(src: list, dst: list) -> list[float]:
    """ms from receiving a source message to receiving the output stamped like it (first of each stamp)."""
    seen: dict[int, int] = {}
    for stamp, recv in src:
        seen.setdefault(stamp, recv)
    return [(recv - seen[stamp]) * 1e-6 for stamp, recv in dst if stamp in seen]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=120.0)   # long enough to average a mission's phases
    ap.add_argument("--scenario", default="deploy/scenarios/scenario1.toml")
    ap.add_argument("--deploy", default="deploy/sim.toml")
    ap.add_argument("--json", default=None, help="also write the figures here")
    ap.add_argument("--tree", type=Path, default=ROOT, help="the checkout whose deployment runs (default: this one)")
    ap.add_argument("--launcher", default="tandem", help="the module whose `launch` runs it: tandem, or shared.cli before 4435400")
    args = ap.parse_args()
    tree = args.tree.resolve()
    port = free_port()
    out = tempfile.mkdtemp(prefix="tandem-bench-")
    deploy = Path(out) / "deploy.toml"
    data = read_toml(tree / args.deploy)
    data.setdefault("run", {})["recordings_dir"] = out
    deploy.write_text(dump_toml(data))
    proc = subprocess.Popen([sys.executable, "-m", args.launcher, "launch", str(deploy), "--scenario", args.scenario,
                             "--port", str(port), "--duration", str(args.seconds + 30)], cwd=tree,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        with Bus(BusConfig(connect=[f"tcp/127.0.0.1:{port}"]), "bench") as bus:
            k = bus.keys
            names = ("image", "marker", "humanoid_pose", "ticks", "karel_pose", "lines")
            inboxes = {name: bus.subscribe(getattr(k, name), raw=True, depth=100000) for name in names}
            assert wait_for(lambda: inboxes["humanoid_pose"].received > 10, 60), "no humanoid pose within 60 s"
            for inbox in inboxes.values():
                inbox.drain()
            procs = {cmd.split("-m services.")[1].split()[0]: pid for pid, cmd in children_of(proc.pid).items()
                     if "-m services." in cmd}
            cpu0 = {n: process_cpu_s(p) for n, p in procs.items()}
            t0 = time.monotonic()
            time.sleep(args.seconds)
            wall = time.monotonic() - t0
            cpu = {n: (process_cpu_s(p) - cpu0[n]) / wall for n, p in procs.items()}
            mem = {n: rss_mb(p) for n, p in procs.items()}
            got = {name: [(codec.decode(p).stamp_ns, recv) for _, p, recv in inbox.drain()]
                   for name, inbox in inboxes.items()}
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        proc.wait(60)
    recording = recording_rates(next(d for d in Path(out).iterdir() if d.is_dir()))
    figures = {
        "window_s": wall, "deploy": args.deploy, "scenario": args.scenario, "commit": commit_of(tree),
        # the system's own latency: from the frame (wheel sample) reaching the bus to the pose reaching us
        "humanoid_pose": percentiles(hop_latency(got["image"], got["humanoid_pose"])),
        "karel_control_pose": percentiles(hop_latency(got["ticks"], got["karel_pose"])),
        "vision_marker": percentiles(hop_latency(got["image"], got["marker"])),
        # from the source stamp (which the camera's latency offset puts before the frame's arrival)
        "stamp_to_receipt": {name: percentiles([(recv - stamp) * 1e-6 for stamp, recv in got[name]])
                             for name in ("humanoid_pose", "karel_pose", "image", "ticks")},
        "rates_hz": {name: len(v) / wall for name, v in got.items()},
        "cpu": {"total_cores": sum(cpu.values()), "per_service": cpu},
        "memory_mb": {"total": sum(mem.values()), "per_service": mem},
        "recording": recording,
    }
    print(f"window {wall:.0f} s of {args.scenario} on {args.deploy}, every service its own process")
    for name in ("humanoid_pose", "karel_control_pose", "vision_marker"):
        f = figures[name]
        if f["n"]:
            print(f"  {name:20s} (after its input reached the bus) p50 {f['p50_ms']:6.1f} ms  p99 {f['p99_ms']:6.1f} ms"
                  f"  max {f['max_ms']:6.1f} ms  ({f['n']} samples)")
    for name, f in figures["stamp_to_receipt"].items():
        if f["n"]:
            print(f"  {name:20s} stamp to receipt p50 {f['p50_ms']:6.1f} ms  p99 {f['p99_ms']:6.1f} ms")
    print(f"  CPU {figures['cpu']['total_cores']:.2f} cores in all, memory {figures['memory_mb']['total']:.0f} MB; per service:")
    for n, c in sorted(cpu.items(), key=lambda x: -x[1]):
        print(f"    {n:12s} {100 * c:5.1f}% of a core  {mem[n]:6.0f} MB")
    print(f"  recording: bus.mcap {recording['bus_mcap_mbps']:.2f} MB/s, run.rrd {recording['run_rrd_mbps']:.2f} MB/s "
          f"over the {recording['seconds']:.0f} s it spans")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))


def commit_of(tree: Path) -> str | None:
    """The measured checkout's commit (short), or None outside git."""
    done = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return done.stdout.strip() or None


def recording_rates(run_dir: Path) -> dict:
    """The run's recording sizes per second of the time its bus log spans."""
    with open(run_dir / "bus.mcap", "rb") as fh:
        stats = make_reader(fh).get_summary().statistics
    seconds = (stats.message_end_time - stats.message_start_time) * 1e-9
    return {"seconds": seconds, "bus_mcap_mbps": (run_dir / "bus.mcap").stat().st_size / seconds / 1e6,
            "run_rrd_mbps": (run_dir / "run.rrd").stat().st_size / seconds / 1e6}


if __name__ == "__main__":
    main()
