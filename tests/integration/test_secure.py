"""The secured deployment (deploy/multihost/sim.toml) as real processes on loopback: a router with mutual
TLS, user/password and a default-deny access-control list, every service a client of it.

One run shows: the streams flow at their normal rates through the router; a client without a certificate,
with another authority's, with a wrong password, and plain TCP to the router's port, are refused; an authenticated identity without command rights
(``guest``) publishes wheel commands and Karel does not move, while a commander (``teleop``) moves it
with the same commands; the services and the launcher listen on no port; the live tools work through
the router; and after the router is killed
and started again on the same port, the data resume within 3 s with no service restarted.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh

from shared import codec
from shared.config import read_toml
from shared.keys import Keys
from shared.messages import WheelCmd
from tandem.certs import make_certs
from tests.integration.harness import (
    ROOT,
    children_of,
    listening_ports,
    pid_alive,
    secured_run,
    secured_session,
    wait_for,
)

K = Keys()
INTRUDER = {"right_radps": 7.25, "left_radps": -7.25}     # a spin nobody else commands
WHEEL_CMD = f"{K.namespace}/karel/wheels/cmd"               # as the access-control list spells it


class Stamps:
    """Arrival times of one key's samples (a callback that returns at once)."""

    def __init__(self):
        self.arrivals: list[float] = []
        self.bodies: list[dict] = []
        self.seqs: list[int] = []
        self.lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        msg = codec.decode(sample.payload.to_bytes())
        with self.lock:
            self.arrivals.append(time.monotonic())
            self.bodies.append(msg.body)
            self.seqs.append(msg.seq)

    def rate_over(self, seconds: float) -> tuple[float, float]:
        """The rate received over ``seconds``, and the share of what the publisher sent meanwhile (by the
        header's sequence numbers) that arrived."""
        n0 = len(self.arrivals)
        time.sleep(seconds)
        with self.lock:
            seqs = self.seqs[n0:]
        sent = max(seqs) - min(seqs) + 1 if seqs else 0
        return len(seqs) / seconds, len(set(seqs)) / sent if sent else 0.0

    def first_after(self, t: float) -> float | None:
        with self.lock:
            return next((a for a in self.arrivals if a > t), None)

    def latest(self) -> dict | None:
        with self.lock:
            return self.bodies[-1] if self.bodies else None


def commands(session: zenoh.Session, body: dict, seconds: float, keys: list[str], rate_hz: float = 20.0) -> None:
    """Publish ``body`` on each of ``keys`` at ``rate_hz``."""
    pubs = [session.declare_publisher(key) for key in keys]
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        for pub in pubs:
            pub.put(codec.encode(WheelCmd.SCHEMA, body, time.time_ns()))
        time.sleep(1.0 / rate_hz)
    for pub in pubs:
        pub.undeclare()


def pose_of(truth: dict | None) -> np.ndarray:
    assert truth is not None
    return np.asarray(truth["pose"], dtype=float)


def test_secured_deployment(tmp_path, fault_report):
    # nothing else drives Karel: the mission loop is off, so any motion is a command that got through
    with secured_run(tmp_path, {"services": {"mission": {"launch": {"enabled": False}}}}) as (run, router, ep, creds):
        with secured_session(ep, creds, "tools") as watcher:
            poses, images, truth, drive, launcher = Stamps(), Stamps(), Stamps(), Stamps(), Stamps()
            subs = [watcher.declare_subscriber(K.karel_pose, poses), watcher.declare_subscriber(K.image, images),
                    watcher.declare_subscriber(K.truth_karel, truth),
                    watcher.declare_subscriber(K.sim_karel_drive, drive),
                    watcher.declare_subscriber(K.status_of("launcher"), launcher)]
            assert wait_for(lambda: len(poses.arrivals) > 20 and len(images.arrivals) > 5, 45), run.output()

            # the streams at their normal rates through the router
            deploy = read_toml(run.deploy)
            # the streams at their normal rates through the router, and nothing the publishers sent lost on the
            # way (the camera's own rate falls on a loaded host, with or without the router: its rendering is
            # niced; the bus must deliver every frame it makes)
            (pose_rate, pose_got), (image_rate, image_got) = poses.rate_over(3.0), images.rate_over(3.0)
            print(f"secured: karel/pose {pose_rate:.1f} Hz ({pose_got:.1%} of those sent), "
                  f"camera image {image_rate:.1f} Hz ({image_got:.1%})")
            wheels_hz, camera_hz = deploy["services"]["wheels"]["rate_hz"], deploy["services"]["camera"]["rate_hz"]
            assert 0.8 * wheels_hz <= pose_rate <= 1.2 * wheels_hz, (pose_rate, wheels_hz)
            assert 0.5 * camera_hz <= image_rate <= 1.2 * camera_hz, (image_rate, camera_hz)
            assert pose_got >= 0.98 and image_got >= 0.98, (pose_got, image_got)

            # no certificate, or plain TCP to the router's TLS port: refused
            bare = zenoh.Config()
            for key, value in (("mode", "client"), ("connect/endpoints", [ep]), ("scouting/gossip/enabled", False),
                               ("scouting/multicast/enabled", False),
                               ("transport/link/tls/root_ca_certificate", str(creds / "ca.pem"))):
                bare.insert_json5(key, json.dumps(value))
            with pytest.raises(zenoh.ZError):
                zenoh.open(bare)
            bare.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{router.port}"]))
            with pytest.raises(zenoh.ZError):
                zenoh.open(bare)
            # a certificate of another authority, or the right certificate with a wrong password: refused
            make_certs(tmp_path / "other")
            with pytest.raises(zenoh.ZError):
                secured_session(ep, tmp_path / "other", "executor")
            wrong = tmp_path / "wrong"
            shutil.copytree(creds, wrong)
            (wrong / "executor.password").write_text("not-the-password\n")
            with pytest.raises(zenoh.ZError):
                secured_session(ep, wrong, "executor")

            # an identity of the CA without command rights, on the plain command key and on per-source ones:
            # Karel does not move, its speeds are never applied
            before = pose_of(truth.latest())
            with secured_session(ep, creds, "guest") as guest:
                commands(guest, INTRUDER, 2.0, [WHEEL_CMD, *(f"{WHEEL_CMD}/{s}" for s in ("executor", "teleop"))])
            time.sleep(0.5)
            after = pose_of(truth.latest())
            assert np.abs(after - before).max() < 1e-6, (before, after)
            assert all(b != INTRUDER for b in drive.bodies), "the guest's speeds reached the wheels"

            # a commander's identity with the same commands: Karel moves (the list tells them apart)
            with secured_session(ep, creds, "teleop") as teleop:
                commands(teleop, INTRUDER, 1.5, [WHEEL_CMD, f"{WHEEL_CMD}/teleop"])
            assert wait_for(lambda: np.abs(pose_of(truth.latest()) - after).max() > 0.1, 5), "teleop did not move Karel"
            assert any(b == INTRUDER for b in drive.bodies)

            # the services and the launcher listen on nothing: no second, plaintext way in
            pids = children_of(run.proc.pid)
            names = {cmd.split(" -m services.")[1].split()[0] for cmd in pids.values()}
            assert names == {"recorder", "vision", "karel_ekf", "humanoid_kf", "world", "camera", "wheels", "ir"}
            listening = {pid: listening_ports(pid) for pid in [run.proc.pid, *pids]}
            assert not any(listening.values()), {pids.get(p, "launcher"): v for p, v in listening.items() if v}

            # the live tools reach the services through the router, as the identity "tools"
            listed = subprocess.run([sys.executable, "-m", "tandem", "list", "--deploy", str(run.deploy)],
                                    capture_output=True, text=True, timeout=30, cwd=ROOT)
            rows = {line.split()[0]: line.split()[1] for line in listed.stdout.splitlines()[1:-1]}
            assert listed.returncode == 0 and set(rows) >= names and rows["wheels"] == "running", listed

            # the router killed and started again on the same port: the data resume, no service restarts
            status_before = launcher.latest()
            assert status_before is not None
            router.kill()
            time.sleep(2.0)                     # an outage of 2 s: the clients' reconnection has backed off
            ready = router.start()
            assert wait_for(lambda: poses.first_after(ready) is not None, 10), "karel/pose did not resume"
            resume_s = poses.first_after(ready) - ready
            print(f"router restart: karel/pose resumed {resume_s:.2f} s after the router was ready "
                  f"({poses.first_after(ready) - router.started:.2f} s after its process started)")
            assert resume_s <= 3.0, resume_s
            assert wait_for(lambda: images.first_after(ready) is not None, 5), "the camera did not resume"
            assert children_of(run.proc.pid) == pids and all(map(pid_alive, pids))
            n = len(launcher.arrivals)
            assert wait_for(lambda: len(launcher.arrivals) > n, 5)
            services = launcher.latest()["fields"]["services"]
            assert all(s["restarts"] == 0 and s["state"] == "running" for s in services.values()), services
            fault_report("an intruder on the secured deployment: no certificate, another CA, a wrong password, "
                         "plain TCP, a certified guest commanding the wheels",
                         "refused, or heard and not obeyed; no plaintext port on any service",
                         f"every connection refused; the guest's speeds never applied (Karel moved "
                         f"{np.abs(after - before).max():.0e} m); 0 listening ports; the streams at "
                         f"{pose_got:.0%}/{image_got:.0%} of what was sent")
            fault_report("SIGKILL of the secured router, down 2 s", "data resume ≤ 3 s after it is back",
                         f"karel/pose resumed {resume_s:.2f} s after the router was ready; no restart")
            for s in subs:
                s.undeclare()
        assert run.stop() == 0, run.output()
