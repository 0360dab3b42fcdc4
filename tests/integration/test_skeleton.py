"""The walking skeleton as real processes on a real Zenoh session on loopback."""

import json
import subprocess
import sys
import threading
import time

import numpy as np
from rerun.chunk import RrdReader

from shared import codec
from shared.config import read_toml
from shared.keys import Keys
from tests.integration.harness import ROOT, children_of, client_session, launched, pid_alive, pid_of, wait_for

K = Keys()


class Counter:
    def __init__(self):
        self.stamps, self.bad, self.lock = [], 0, threading.Lock()

    def __call__(self, sample):
        try:
            msg = codec.decode(sample.payload.to_bytes())
        except Exception:
            self.bad += 1
            return
        with self.lock:
            self.stamps.append(msg.stamp_ns)

    def rate_over(self, seconds: float) -> float:
        with self.lock:
            n0 = len(self.stamps)
        time.sleep(seconds)
        with self.lock:
            return (len(self.stamps) - n0) / seconds


def test_launch_flow_restart_and_clean_stop(tmp_path):
    with launched(tmp_path) as run:
        with client_session(run.port) as session:
            ticks, poses = Counter(), Counter()
            alive = set()
            subs = [session.declare_subscriber(K.ticks, ticks), session.declare_subscriber(K.karel_pose, poses),
                    session.liveliness().declare_subscriber(K.alive_all, history=True,
                                                           handler=lambda s: alive.add(str(s.key_expr)))]
            assert wait_for(lambda: len(ticks.stamps) > 20 and len(poses.stamps) > 20, 30), run.output()
            tick_rate, pose_rate = ticks.rate_over(3.0), poses.rate_over(2.0)
            hz = read_toml(run.deploy)["services"]["wheels"]["rate_hz"]      # one pose per wheel sample
            assert 0.8 * hz <= tick_rate <= 1.2 * hz, (tick_rate, hz)
            assert 0.8 * hz <= pose_rate <= 1.2 * hz, (pose_rate, hz)
            assert ticks.bad == 0 and poses.bad == 0
            stamps = np.array(ticks.stamps)
            assert np.all(np.diff(stamps) > 0), "ticks carry increasing source stamps"
            assert {K.alive(s) for s in ("world", "wheels", "karel_ekf", "recorder", "mission")} <= alive

            # SIGKILL the wheel driver: the launcher restarts it and ticks resume
            old = pid_of(run.proc.pid, "wheels")
            assert old is not None
            import os
            import signal
            os.kill(old, signal.SIGKILL)
            assert wait_for(lambda: (p := pid_of(run.proc.pid, "wheels")) is not None and p != old, 15), run.output()
            n = len(ticks.stamps)
            assert wait_for(lambda: len(ticks.stamps) > n + 25, 20), "ticks did not resume after the restart"
            for s in subs:
                s.undeclare()

        # introspection, as a user would run it
        cli = [sys.executable, "-m", "tandem"]
        listed = subprocess.run([*cli, "list", "--port", str(run.port)], capture_output=True, text=True,
                                timeout=30, cwd=ROOT)
        rows = {line.split()[0]: line.split()[1:4] for line in listed.stdout.splitlines()[1:-1]}
        assert {"world", "wheels", "karel_ekf", "recorder", "mission"} <= set(rows), listed
        assert rows["wheels"][0] in ("running", "starting") and rows["wheels"][2] == "1", listed   # its restart
        assert rows["world"][0] == "running" and rows["world"][2] == "0", listed
        echoed = subprocess.run([*cli, "echo", "ticks", "--count", "2", "--json", "--deploy", str(run.deploy)],
                                capture_output=True, text=True, timeout=30, cwd=ROOT)
        lines = [json.loads(line) for line in echoed.stdout.splitlines()]
        assert len(lines) == 2 and all(m["schema"] == "karel.ticks" and "right" in m["body"] for m in lines), echoed

        children = children_of(run.proc.pid)
        pids = list(children)
        running = {cmd.split("-m services.")[1].split()[0] for cmd in children.values()}
        assert running == {"world", "wheels", "karel_ekf", "mission", "recorder", "camera", "vision", "ir",
                           "humanoid_kf"}, running        # planner and executor run only with a scenario
        assert run.stop() == 0, run.output()
        assert not any(pid_alive(p) for p in pids), "a service outlived the launcher"
        out = run.output()
        assert "wheels exited with -9; restart 1/5" in out

        run_dir = run.run_dir()
        assert (run_dir / "config.toml").exists()
        summary = json.loads((run_dir / "launcher.json").read_text())
        assert summary["services"]["wheels"]["restarts"] == 1
        assert summary["services"]["world"]["restarts"] == 0
        entities = {chunk.entity_path for chunk in RrdReader(run_dir / "run.rrd").stream()}
        assert "/map/karel/ekf" in entities and "/map/karel/truth" in entities, sorted(entities)


def test_quiet_launch_prints_only_the_report_and_always_writes_the_summary(tmp_path):
    with launched(tmp_path, extra_args=["--duration", "6", "--quiet"]) as run:
        assert run.proc.wait(90) == 0, run.output()
    logs = run.log_path.read_text(errors="replace")
    assert " INFO " not in logs, logs[-2000:]                      # the services and the launcher: warnings only
    printed = run.stdout().splitlines()
    run_dir = run.run_dir().resolve()
    assert [line.split(":")[0] for line in printed] == ["run folder", "view it", "no display"], printed
    assert printed[0].startswith(f"run folder: {run_dir}")
    summary = json.loads((run_dir / "summary.json").read_text())  # written without --summary
    assert summary["run"] == run_dir.name and summary["messages"]["ticks"] > 0


def test_a_service_with_a_config_error_is_not_restarted_and_stops_the_run_in_one_line(tmp_path, fault_report):
    overrides = {"services": {"wheels": {"backend": "hardware", "hardware": {"port": "/dev/tandem-no-such-board"}}}}
    t0 = time.monotonic()
    with launched(tmp_path, overrides, extra_args=["--duration", "120"]) as run:
        rc = run.proc.wait(90)
    took = time.monotonic() - t0
    errors = [line for line in run.log_path.read_text(errors="replace").splitlines() if line.startswith("tandem:")]
    assert rc == 1 and took < 60, (rc, took)                     # not idle until --duration
    assert len(errors) == 1 and errors[0].startswith("tandem: wheels: ") and "/dev/tandem-no-such-board" in errors[0] \
        and errors[0].endswith("(not restarted: the deployment stopped)"), errors
    wheels = json.loads((run.run_dir() / "launcher.json").read_text())["services"]["wheels"]
    assert wheels["gave_up"] and wheels["restarts"] == 0 and wheels["exit_codes"] == [2], wheels
    fault_report("A service exits with a config error (a wheel board that is not there)",
                 "not restarted; the run stops with its one-line error, exit code 1",
                 f"stopped {took:.0f} s after the launch, 0 restarts: `{errors[0]}`")


def test_a_service_that_keeps_crashing_stops_the_run_after_its_restarts(tmp_path, fault_report):
    overrides = {"services": {"crashing": {"launch": {"module": "tests.integration.crashing", "max_restarts": 2,
                                                      "restart_delay_s": 0.1}}}}
    t0 = time.monotonic()
    with launched(tmp_path, overrides, extra_args=["--duration", "120"]) as run:
        rc = run.proc.wait(90)
    took = time.monotonic() - t0
    errors = [line for line in run.log_path.read_text(errors="replace").splitlines() if line.startswith("tandem:")]
    assert rc == 1 and took < 60, (rc, took)
    assert errors == ["tandem: crashing failed 3 times (last exit code 1; its log is above): the deployment stopped"], \
        errors
    crashing = json.loads((run.run_dir() / "launcher.json").read_text())["services"]["crashing"]
    assert crashing["gave_up"] and crashing["restarts"] == 2 and crashing["exit_codes"] == [1, 1, 1], crashing
    fault_report("A service that keeps crashing", "restarted `max_restarts` times, then the run stops with the reason",
                 f"stopped {took:.0f} s after the launch after 2 restarts, exit code 1, one line")
