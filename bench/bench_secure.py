"""What the secured deployment costs: the same streams, peer to peer vs through the TLS router.

Runs ``deploy/sim.toml`` (peer to peer on loopback, the mission loop) and
then ``deploy/multihost/sim.toml`` (every process a client of ``tandem
router`` over mutual TLS with user/password and the access-control list) for
``--seconds`` each, listens from this process, and prints for each: the rate
of Karel's pose and of the camera images, the pose's latency from its source
stamp (the wheel sample) to its receipt here (p50/p99), and the router's CPU
share in the secured run. On one host Zenoh hands payloads of 3 KB and more
(the images) over in shared memory, so TLS carries only their references; a
third run turns shared memory off, as between hosts, where every byte goes
through TLS. Then the router is killed and started again and the time until
Karel's pose arrives again is printed.

    .venv/bin/python bench/bench_secure.py [--seconds 15]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shared import codec  # noqa: E402
from shared.keys import Keys  # noqa: E402
from shared.runtime import process_cpu_s  # noqa: E402
from tests.integration.harness import client_session, launched, secured_run, secured_session, wait_for  # noqa: E402

K = Keys()


class Arrivals:
    def __init__(self):
        self.lock, self.t, self.latency_ms = threading.Lock(), [], []

    def __call__(self, sample) -> None:
        now_ns = time.time_ns()
        msg = codec.decode(sample.payload.to_bytes())
        with self.lock:
            self.t.append(time.monotonic())
            self.latency_ms.append((now_ns - msg.stamp_ns) / 1e6)


def measure(session, seconds: float, router_pid: int | None = None) -> dict:
    poses, images = Arrivals(), Arrivals()
    subs = [session.declare_subscriber(K.karel_pose, poses), session.declare_subscriber(K.image, images)]
    assert wait_for(lambda: len(poses.t) > 50 and len(images.t) > 10, 60), "no data"
    n_pose, n_img, cpu0, t0 = len(poses.t), len(images.t), process_cpu_s(router_pid) if router_pid else 0.0, time.monotonic()
    time.sleep(seconds)
    dt = time.monotonic() - t0
    out = {"pose_hz": (len(poses.t) - n_pose) / dt, "image_hz": (len(images.t) - n_img) / dt,
           "latency_p50_ms": float(np.percentile(poses.latency_ms[n_pose:], 50)),
           "latency_p99_ms": float(np.percentile(poses.latency_ms[n_pose:], 99))}
    if router_pid:
        out["router_cpu_pct"] = 100.0 * (process_cpu_s(router_pid) - cpu0) / dt
    for s in subs:
        s.undeclare()
    out["_poses"] = poses
    return out


def line(name: str, m: dict) -> str:
    text = (f"{name}: karel/pose {m['pose_hz']:5.1f} Hz, image {m['image_hz']:4.1f} Hz, pose latency from its "
            f"stamp p50 {m['latency_p50_ms']:.2f} ms, p99 {m['latency_p99_ms']:.2f} ms")
    return text + (f", router CPU {m['router_cpu_pct']:.0f} %" if "router_cpu_pct" in m else "")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=15.0, help="measuring window of each deployment")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        peer_dir, secured_dir = Path(tmp) / "peer", Path(tmp) / "secured"
        peer_dir.mkdir()
        secured_dir.mkdir()
        with launched(peer_dir) as run:
            with client_session(run.port) as session:
                peer = measure(session, args.seconds)
            run.stop()
        print(line("peer", peer), flush=True)
        no_shm_dir = Path(tmp) / "no-shm"
        no_shm_dir.mkdir()
        no_shm = no_shm_dir / "no-shm.json5"
        no_shm.write_text('{ transport: { shared_memory: { enabled: false } } }\n')
        with secured_run(no_shm_dir, {"bus": {"zenoh_config_file": str(no_shm)}}) as (run, router, endpoint, creds):
            with secured_session(endpoint, creds, "tools") as session:
                print(line("secured, no shared memory", measure(session, args.seconds, router.proc.pid)), flush=True)
            run.stop()
        with secured_run(secured_dir) as (run, router, endpoint, creds):
            with secured_session(endpoint, creds, "tools") as session:
                secured = measure(session, args.seconds, router.proc.pid)
                print(line("secured", secured), flush=True)
                poses = Arrivals()
                sub = session.declare_subscriber(K.karel_pose, poses)
                for outage_s in (0.5, 3.0):
                    router.kill()
                    time.sleep(outage_s)
                    ready = router.start()
                    wait_for(lambda ready=ready: any(t > ready for t in poses.t), 15)
                    first = next((t for t in poses.t if t > ready), None)
                    print(f"router down {outage_s:.1f} s: karel/pose again "
                          f"{'never' if first is None else f'{first - ready:.2f} s'} after it was ready", flush=True)
                    time.sleep(2.0)
                sub.undeclare()
            run.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
