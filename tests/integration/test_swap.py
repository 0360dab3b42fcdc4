"""Live swap: drivers of a running deployment replaced, the rest of it running on (real processes, real Zenoh, the
motor board's firmware on a pseudo-terminal)."""

from __future__ import annotations

import json
import threading
import time

from rerun.chunk import RrdReader

from shared import codec, topics
from shared.buslog import BusLogWriter, read_run_log
from shared.keys import Keys
from shared.messages import LauncherEvent
from tandem.cli import main
from tests.contract.conftest import PtyDevice
from tests.integration.harness import client_session, launched, pid_of, wait_for

K = Keys()


class Stream:
    """Every message of a key as it arrives: (arrival ns, decoded message, payload)."""

    def __init__(self):
        self.got, self.lock = [], threading.Lock()

    def __call__(self, sample):
        payload = sample.payload.to_bytes()
        with self.lock:
            self.got.append((time.time_ns(), codec.decode(payload), payload))

    def count(self) -> int:
        with self.lock:
            return len(self.got)

    def since(self, n: int) -> list:
        with self.lock:
            return self.got[n:]


def ask_swap(session, service: str, backend: str, **settings) -> tuple[LauncherEvent | None, str]:
    """The launcher's answer to a swap: (the swapped event, "") or (None, the error reply's text)."""
    body = {"service": service, "backend": backend, "settings": settings}
    replies = list(session.get(K.of(topics.DRIVER_SWAP), payload=codec.encode("launcher.swap", body, time.time_ns()),
                               timeout=60.0))
    assert len(replies) == 1, replies
    reply = replies[0]
    if reply.ok is not None:
        return codec.decode_as(reply.ok.payload.to_bytes(), LauncherEvent), ""
    return None, reply.err.payload.to_string()


def test_the_drivers_swap_live_and_the_estimators_publish_on(tmp_path, capsys):
    board = PtyDevice(firmware="motor")
    overrides = {"services": {name: {"launch": {"enabled": False}} for name in ("ir", "mission")}}
    try:
        with launched(tmp_path, overrides, extra_args=["--profile", "ideal"]) as run:
            with client_session(run.port) as session:
                watched = (topics.KAREL_POSE, topics.IMAGE, topics.MARKER, topics.HUMANOID_KF_STATUS)
                poses, images, markers, hkf = streams = [Stream() for _ in watched]
                subs = [session.declare_subscriber(K.of(t), s) for t, s in zip(watched, streams)]
                assert wait_for(lambda: poses.count() > 20 and images.count() >= 20, 40), run.output()

                def flowing(stream: Stream, n: int = 25) -> bool:
                    """``n`` more messages come, each stamped after every one before (new data, on the live clock: a
                    replayed frame's recorded stamp is older than the frames before the swap)."""
                    newest = max(m.stamp_ns for _, m, _ in stream.since(0))
                    return wait_for(lambda: sum(m.stamp_ns > newest for _, m, _ in stream.since(0)) >= n, 20)

                # footage: the camera's frames as the recorder writes them, to replay later
                footage = tmp_path / "footage"
                footage.mkdir()
                log = BusLogWriter(footage / "bus.mcap")
                for t, msg, payload in images.since(0)[:30]:
                    log.write(K.of(topics.IMAGE), msg.schema, payload, t, msg.stamp_ns)
                log.close()
                recorded_frames = {m["data"] for _, m, _ in images.since(0)[:30]}

                # refused before anything stops: the key named, the old process untouched
                wheels = pid_of(run.proc.pid, "wheels")
                for service, backend, settings, said in [
                        ("wheels", "usb", {}, "services.wheels.backend: expected one of ['sim', 'hardware', 'replay'], "
                                              "got 'usb'"),
                        ("wheels", "hardware", {"hardware.prot": "/dev/x"}, "services.wheels.hardware: unknown key 'prot'"),
                        ("world", "sim", {}, "world: only a driver can be swapped (camera, wheels, ir)")]:
                    event, error = ask_swap(session, service, backend, **settings)
                    assert event is None and error.startswith(said), error
                assert pid_of(run.proc.pid, "wheels") == wheels

                # a board that is not there: the new process fails, the sim wheels come back
                nowhere = str(tmp_path / "ttyNOWHERE")
                event, error = ask_swap(session, "wheels", "hardware", **{"hardware.port": nowhere})
                assert event is None and error.startswith("wheels: the hardware backend did not start (wheel MCU on "
                                                          f"{nowhere}: cannot open the port") \
                    and "rolled back to sim" in error, error
                assert pid_of(run.proc.pid, "wheels") not in (None, wheels) and flowing(poses), run.output()

                # sim -> hardware (the motor board's firmware on a pty), with the command line; the EKF goes on
                board.received.clear()
                capsys.readouterr()
                rc = main(["swap", "wheels", "--backend", "hardware", "--set", f"hardware.port={board.port}",
                           "--port", str(run.port)])
                line = capsys.readouterr().out.strip()
                assert rc == 0 and "\n" not in line, (rc, line, run.output())
                assert line.startswith(f"wheels: sim -> hardware hardware.port={board.port} (pid "), line
                assert flowing(poses), run.output()
                assert any(line.startswith(b"S ") for line in board.lines()), board.lines()[:5]   # set points to the board

                # and back to the simulated wheels
                event, error = ask_swap(session, "wheels", "sim")
                assert event is not None and (event.previous, event.backend) == ("hardware", "sim"), error
                assert flowing(poses), run.output()

                # the camera on the footage: vision and the humanoid's filter go on, on the live clock
                event, error = ask_swap(session, "camera", "replay", **{"replay.recording": str(footage),
                                                                        "replay.loop": True})
                assert event is not None and event.event == "swapped", error
                n = images.count()
                assert flowing(markers) and flowing(poses), run.output()
                assert {m["data"] for _, m, _ in images.since(n)} <= recorded_frames      # the footage's own frames
                n = hkf.count()
                assert wait_for(lambda: any(m["fields"]["frame_age_s"] < 1.0 for _, m, _ in hkf.since(n)), 10)
                for s in subs:
                    s.undeclare()
            assert run.stop() == 0, run.output()
    finally:
        board.stop()

    # the recording marks each swap: the bus log, the Rerun recording; the launcher's summary has the backends
    run_dir = run.run_dir()
    events = [codec.decode(p) for key, p, _, _ in read_run_log(run_dir) if key == K.of(topics.LAUNCHER_EVENT)]
    assert [(e["event"], e["service"], e["backend"]) for e in events] == [
        ("swapping", "wheels", "hardware"), ("rolled back", "wheels", "hardware"),
        ("swapping", "wheels", "hardware"), ("swapped", "wheels", "hardware"),
        ("swapping", "wheels", "sim"), ("swapped", "wheels", "sim"),
        ("swapping", "camera", "replay"), ("swapped", "camera", "replay")]
    assert "/events/launcher" in {chunk.entity_path for chunk in RrdReader(run_dir / "run.rrd").stream()}
    services = json.loads((run_dir / "launcher.json").read_text())["services"]
    assert (services["wheels"]["backend"], services["wheels"]["swaps"]) == ("sim", 2)
    assert (services["camera"]["backend"], services["camera"]["swaps"]) == ("replay", 1)
    assert sorted(p.name for p in run_dir.glob("config.*-*.toml")) == [
        "config.camera-4.toml", "config.wheels-1.toml", "config.wheels-2.toml", "config.wheels-3.toml"]
