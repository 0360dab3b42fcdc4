"""The live tools' pieces that need no deployment: statistics, messages when nothing runs, keys, replay's port."""

from __future__ import annotations

import socket
import statistics
import subprocess
import sys

import pytest

from shared.bus import BusConfig
from shared.buslog import BusLogWriter
from shared.keys import KEYS
from tandem.cli import main
from tandem.introspect import stats_of
from tandem.launcher import free_port
from tandem.replay import hub_port
from tests.integration.harness import ROOT


def test_stats_of_arrivals_give_the_rate_the_period_spread_and_the_throughput():
    arrivals_ns = [0, 10_000_000, 30_000_000, 40_000_000, 90_000_000]
    sizes = [100, 200, 300, 400, 1000]
    st = stats_of(arrivals_ns, sizes, window_s=2.0)
    periods = [0.01, 0.02, 0.01, 0.05]
    assert st.count == 5
    assert st.period_mean_s == pytest.approx(statistics.fmean(periods))
    assert st.rate_hz == pytest.approx(4 / 0.09)
    assert (st.period_min_s, st.period_max_s) == pytest.approx((0.01, 0.05))
    assert st.period_std_s == pytest.approx(statistics.pstdev(periods))
    assert st.bytes_per_s == pytest.approx(2000 / 2.0)
    assert (st.size_mean, st.size_min, st.size_max) == (400, 100, 1000)


def test_one_message_has_a_size_but_no_rate():
    st = stats_of([5], [64], window_s=1.0)
    assert st.count == 1 and st.rate_hz is None and st.period_std_s is None
    assert st.bytes_per_s == 64 and st.size_max == 64


def _tandem(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tandem", *args], capture_output=True, text=True, timeout=60,
                          cwd=ROOT)


@pytest.mark.parametrize("tool", [["echo", "ticks"], ["list"], ["hz", "ticks", "--seconds", "1"],
                                  ["bw", "karel_pose", "--seconds", "1"], ["info", "ticks", "--seconds", "1"]])
def test_a_live_tool_with_nothing_running_says_so_in_one_line_and_exits_1(tool):
    port = free_port()                  # nobody listens there
    out = _tandem(*tool, "--port", str(port))
    assert out.returncode == 1, out
    assert out.stdout == ""
    assert out.stderr.splitlines() == [f"tandem: nothing is running on tcp/127.0.0.1:{port} "
                                       f"(start one with tandem launch, or pass --port)"]


def test_tandem_keys_lists_every_short_name_with_its_key_schema_and_meaning(capsys):
    assert main(["keys", "--namespace", "lab"]) == 0
    lines = capsys.readouterr().out.splitlines()
    for name, (path, schema, doc) in KEYS.items():
        row = [line for line in lines if line.split()[:1] == [name]]
        assert len(row) == 1, name
        assert row[0].split()[1:3] == [f"lab/{path}", schema] and row[0].endswith(doc)


def test_replay_hub_port_is_the_deployments_unless_given():
    assert hub_port({"bus": {"hub_port": 7555}}) == 7555
    assert hub_port({}) == BusConfig.hub_port
    assert hub_port({"bus": {"hub_port": 7555}}, 7600) == 7600
    assert hub_port({"bus": {"hub_port": 7555}}, 0) not in (0, 7555)     # 0: any free port


def _run_dir(tmp_path, hub: int):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.toml").write_text(f"[bus]\nhub_port = {hub}\n\n[services.recorder]\n")
    BusLogWriter(run / "bus.mcap").close()          # an empty, finished bus log
    return run


@pytest.mark.parametrize("by_option", [False, True])
def test_replay_on_a_taken_port_stops_in_one_line_naming_the_option(tmp_path, capsys, by_option):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        run = _run_dir(tmp_path, free_port() if by_option else port)
        rc = main(["replay", str(run), *(["--port", str(port)] if by_option else [])])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith(f"tandem: port {port} is taken") and "--port" in err[0], err


def test_launch_on_a_taken_port_stops_in_one_line(capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        rc = main(["launch", "deploy/sim.toml", "--port", str(port), "--duration", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith(f"tandem: port {port} is taken") and "--port" in err[0], err
