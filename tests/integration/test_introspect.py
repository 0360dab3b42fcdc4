"""The live tools as a user runs them: against a publisher at known rates, and against a real deployment."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time

import pytest
import zenoh

from shared import codec
from shared.config import read_toml
from shared.keys import Keys
from shared.runtime import Deployment
from tests.integration.harness import ROOT, children_of, client_session, free_port, launched, wait_for

K = Keys()
TICKS_HZ, TICKS_B = 40.0, 120
IMAGE_HZ, IMAGE_B = 8.0, 20_000


def tandem(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tandem", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def table(stdout: str) -> dict[str, list[str]]:
    """The rows of a tool's table by their first column (cells are two or more spaces apart)."""
    lines = [re.split(r"\s{2,}", line.strip()) for line in stdout.splitlines() if line.strip()]
    return {cells[0]: cells[1:] for cells in lines}


@pytest.fixture
def publisher():
    """A Zenoh peer on a loopback port publishing ticks and images at known rates and sizes."""
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "tests.integration.publisher", str(port),
                             f"{K.ticks}:{TICKS_HZ}:{TICKS_B}", f"{K.image}:{IMAGE_HZ}:{IMAGE_B}"],
                            cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        yield port
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


def test_hz_measures_each_keys_rate_and_period(publisher):
    out = tandem("hz", "ticks", "karel/camera/image", "--seconds", "3", "--port", str(publisher))
    assert out.returncode == 0, out
    rows = table(out.stdout)
    assert rows["key"] == ["msgs", "rate Hz", "mean ms", "min ms", "max ms", "std ms"]
    for key, hz in ((K.ticks, TICKS_HZ), (K.image, IMAGE_HZ)):
        msgs, rate, mean, low, high, std = (float(c) for c in rows[key])
        assert 0.85 * hz <= rate <= 1.15 * hz, (key, rate)
        assert 0.8 * 3 * hz <= msgs <= 1.1 * 3 * hz, (key, msgs)
        assert mean == pytest.approx(1000 / rate, rel=0.01)
        assert low <= mean <= high and 0 <= std <= high - low


def test_bw_measures_each_keys_throughput_and_message_sizes(publisher):
    out = tandem("bw", "ticks", "image", "--seconds", "3", "--port", str(publisher))
    assert out.returncode == 0, out
    rows = table(out.stdout)
    for key, hz, size in ((K.ticks, TICKS_HZ, TICKS_B), (K.image, IMAGE_HZ, IMAGE_B)):
        msgs, per_s, mean, low, high = (float(c) for c in rows[key])
        assert 0.85 * hz * size <= per_s <= 1.15 * hz * size, (key, per_s)
        assert mean == low == high == size


def test_a_key_nobody_publishes_is_one_line_and_exit_3(publisher):
    out = tandem("echo", "karel_pose", "--wait", "1", "--port", str(publisher))
    assert out.returncode == 3 and out.stdout == "", out
    assert out.stderr.splitlines() == [f"tandem: nothing published on {K.karel_pose} within 1 s "
                                       f"(tandem list shows what runs, tandem keys the keys)"]
    out = tandem("hz", "ticks", "plan", "--seconds", "1", "--port", str(publisher))
    assert out.returncode == 3, out
    assert float(table(out.stdout)[K.ticks][0]) > 0 and table(out.stdout)[K.plan][0] == "0"
    assert out.stderr.splitlines() == [f"tandem: nothing published on {K.plan} within 1 s (tandem list shows what runs)"]


# -- a real deployment ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def deployment(tmp_path_factory):
    with launched(tmp_path_factory.mktemp("introspect")) as run:
        dep = Deployment.load(run.deploy)
        wanted = {n for n in dep.services if dep.launch_policy(n).enabled and dep.launch_policy(n).when != "scenario"}
        with client_session(run.port) as session:
            def all_running() -> bool:       # each has sent a periodic status (counters, not "starting")
                replies = session.get(K.status_of("*"), target=zenoh.QueryTarget.ALL, timeout=1.0)
                states = {str(r.ok.key_expr).split("/")[-2]: codec.decode(r.ok.payload.to_bytes()).body["state"]
                          for r in replies if r.ok is not None}
                return all(states.get(n) == "running" for n in wanted | {"launcher"})
            assert wait_for(all_running, 60, step=0.5), run.output()
        yield run
        assert run.stop() == 0, run.output()


def test_list_shows_every_service_with_its_state_pid_restarts_overruns_and_drops(deployment):
    t0 = time.monotonic()
    out = tandem("list", "--port", str(deployment.port))
    wall = time.monotonic() - t0
    print(f"\n[bench] tandem list: {wall:.2f} s wall, as a user runs it (process start included); "
          f"tool's own line: {out.stdout.splitlines()[-1]}")
    assert out.returncode == 0, out
    rows = table(out.stdout)
    assert rows["service"] == ["state", "pid", "restarts", "overruns", "drops", "status age"]
    children = {cmd.split("-m services.")[1].split()[0]: pid for pid, cmd in children_of(deployment.proc.pid).items()}
    assert set(children) <= set(rows), (children, out.stdout)
    for name, pid in children.items():
        state, shown_pid, restarts, overruns, drops, age = rows[name]
        assert (state, shown_pid, restarts) == ("running", str(pid), "0"), (name, rows[name])
        assert int(overruns) >= 0 and int(drops) >= 0
        assert float(age.removesuffix(" s")) < 3.0              # a status of the last second or so
    assert rows["launcher"][:2] == ["running", str(deployment.proc.pid)]


def test_info_names_the_keys_schema_publishers_subscribers_and_rate(deployment):
    out = tandem("info", "karel_pose", "--seconds", "2", "--port", str(deployment.port))
    assert out.returncode == 0, out
    info = dict(re.split(r"\s{2,}", line, maxsplit=1) for line in out.stdout.splitlines()[:-1])
    assert info["key"] == f"{K.karel_pose}  (karel_pose)"
    assert info["schema"].startswith("pose2d: pose array[3], cov array[3,3]")
    assert info["publishers"] == "karel_ekf"
    assert "recorder" in info["subscribers"].split(", ")          # it records everything
    hz = read_toml(deployment.deploy)["services"]["wheels"]["rate_hz"]   # one pose per wheel sample
    rate = float(info["rate"].split()[0])
    assert 0.8 * hz <= rate <= 1.2 * hz, info["rate"]


def test_echo_takes_a_name_a_path_or_a_full_key(deployment):
    for form in ("ticks", "karel/wheels/ticks", K.ticks):
        out = tandem("echo", form, "--count", "1", "--json", "--port", str(deployment.port))
        assert out.returncode == 0, out
        msg = json.loads(out.stdout)
        assert msg["key"] == K.ticks and msg["schema"] == "karel.ticks" and "right" in msg["body"], msg
