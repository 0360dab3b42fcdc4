"""The actuator drivers' command mux (shared/mux.py) on the simulated clock: priority teleop > executor >
mission, preemption, fall back, per-source timeouts, the stop at the timeout exactly, unconfigured sources."""

from __future__ import annotations

import pytest

from services.ir.commander import Transmitter as IrLink
from services.ir.config import IrConfig
from services.ir.node import IrNode
from services.wheels.config import WheelsConfig
from services.wheels.node import WheelsNode
from shared import topics
from shared.config import from_dict
from shared.errors import ConfigError
from shared.ir_codes import command_for_code
from shared.keys import Keys
from shared.localbus import LocalBus
from shared.messages import IrCmd, WheelCmd

MS = 1_000_000


class Backend:
    """A wheel backend that remembers every set point, and when."""

    def __init__(self, bus: LocalBus):
        self.bus, self.sent = bus, []

    def set_speeds(self, right, left):
        self.sent.append((self.bus.now_ns, right, left))

    def poll(self, now_ns):
        return []

    def close(self):
        pass


def wheels(**cfg):
    bus = LocalBus()
    backend = Backend(bus)
    node = bus.add(WheelsNode(WheelsConfig(**cfg), 4096, lambda n: backend))
    bus.run_for(0.0)
    return bus, node, backend


def stream(bus: LocalBus, source: str, start_ns: int, end_ns: int, speed: float, period_ms: int = 50) -> int:
    """``source`` commands ``speed`` every ``period_ms`` from ``start_ns`` to before ``end_ns``; the last one's time."""
    t = start_ns
    last = t
    while t < end_ns:
        bus.at(t, bus.publish, topics.WHEEL_CMDS[source], WheelCmd(stamp_ns=t, right_radps=speed, left_radps=speed))
        last, t = t, t + period_ms * MS
    return last


def changes(sent):
    """The instants the applied set point changed, with the new one's speed."""
    out, prev = [], None
    for t, right, _ in sent:
        if right != prev:
            out.append((t, right))
            prev = right
    return out


def test_the_highest_priority_fresh_source_drives_and_the_others_are_counted_not_applied():
    bus, node, backend = wheels()
    t0 = bus.now_ns + 3 * MS
    stream(bus, "mission", t0, t0 + 2000 * MS, 1.0)
    stream(bus, "executor", t0 + 500 * MS, t0 + 2000 * MS, 2.0, period_ms=40)
    bus.run_until(t0 + 1900 * MS)
    assert changes(backend.sent) == [(t0, 1.0), (t0 + 500 * MS, 2.0)]       # the executor takes over at once
    assert node.mux.active == "executor"
    health = node.health()
    assert health["active_source"] == "executor"
    assert health["sources"]["mission"]["shadowed"] >= 27 and health["sources"]["executor"]["shadowed"] == 0
    assert health["sources"]["executor"]["applied"] == health["sources"]["executor"]["received"] == 36


def test_teleop_preempts_at_once_and_control_returns_after_its_timeout_exactly():
    bus, node, backend = wheels(source_timeout_ms={"teleop": 300.0})
    t0 = bus.now_ns + 7 * MS
    stream(bus, "executor", t0, t0 + 3000 * MS, 2.0)
    last_teleop = stream(bus, "teleop", t0 + 1000 * MS + 1, t0 + 1600 * MS, -1.0, period_ms=100)
    bus.run_until(t0 + 2900 * MS)
    assert changes(backend.sent) == [(t0, 2.0), (t0 + 1000 * MS + 1, -1.0), (last_teleop + 300 * MS, 2.0)]
    assert node.mux.active == "executor" and node.counters.get("watchdog_stops", 0) == 0


def test_a_quiet_source_falls_back_to_the_next_fresh_one_at_its_timeout_then_the_wheels_stop_exactly():
    bus, node, backend = wheels(source_timeout_ms={"executor": 450.0, "mission": 400.0})
    t0 = bus.now_ns + 3 * MS
    last_exec = stream(bus, "executor", t0, t0 + 1000 * MS, 2.0, period_ms=37)
    last_mission = stream(bus, "mission", t0, t0 + 1300 * MS, 1.0, period_ms=53)
    bus.run_until(t0 + 3000 * MS)
    # the mission's newest command at the executor's timeout; no source fresh at the mission's timeout: stop
    assert changes(backend.sent) == [(t0, 2.0), (last_exec + 450 * MS, 1.0), (last_mission + 400 * MS, 0.0)]
    assert node.counters["watchdog_stops"] == 1 and node.mux.active is None
    assert node.health()["source_stops"] == 1


def test_the_stop_is_at_the_last_command_plus_the_timeout_to_the_nanosecond_and_not_repeated():
    bus, node, backend = wheels(cmd_timeout_ms=450.0, rate_hz=50.0)
    t0 = bus.now_ns + 3 * MS + 17                        # off the 20 ms poll grid
    last = stream(bus, "executor", t0, t0 + 411 * MS, 2.0, period_ms=137)
    bus.run_until(t0 + 5000 * MS)
    stops = [t for t, r, _ in backend.sent if r == 0.0]
    assert stops == [last + 450 * MS]
    # silence, then a command again: driving resumes at once and stops again its timeout later
    again = bus.now_ns + 1 * MS
    stream(bus, "mission", again, again + 1, 1.5)
    bus.run_until(again + 1000 * MS)
    assert changes(backend.sent)[-2:] == [(again, 1.5), (again + 450 * MS, 0.0)]


def test_a_command_on_an_unconfigured_source_is_counted_and_ignored():
    bus, node, backend = wheels(sources=("executor",))
    t0 = bus.now_ns + 1 * MS
    stream(bus, "teleop", t0, t0 + 500 * MS, 9.0)
    stream(bus, "mission", t0, t0 + 500 * MS, 9.0)
    bus.run_until(t0 + 1000 * MS)
    assert backend.sent == [] and node.mux.active is None
    assert node.health()["unconfigured_sources"] == {"teleop": 10, "mission": 10}
    assert node.counters["unconfigured_commands"] == 20


def test_a_non_finite_set_point_is_rejected_and_does_not_refresh_its_source():
    bus, node, backend = wheels()
    t0 = bus.now_ns + 1 * MS
    bus.at(t0, bus.publish, topics.WHEEL_CMD_EXECUTOR, WheelCmd(stamp_ns=t0, right_radps=1.0, left_radps=1.0))
    bus.at(t0 + 300 * MS, bus.publish, topics.WHEEL_CMD_EXECUTOR,
           WheelCmd(stamp_ns=t0, right_radps=float("nan"), left_radps=1.0))
    bus.run_until(t0 + 1000 * MS)
    assert changes(backend.sent) == [(t0, 1.0), (t0 + 450 * MS, 0.0)]
    assert node.health()["sources"]["executor"]["rejected"] == 1


@pytest.mark.parametrize("section, pattern", [
    ({"sources": ["executor", "joystick"]}, "unknown command source 'joystick' .known: teleop, executor, mission."),
    ({"sources": ["mission", "executor"]}, "priority order"),
    ({"sources": []}, "at least one"),
    ({"source_timeout_ms": {"teleop": 600.0}}, "must be > 0 and <= 500 ms"),
    ({"sources": ["executor"], "source_timeout_ms": {"teleop": 300.0}}, "not in sources"),
    ({"source_timeout_ms": {"autopilot": 300.0}}, "unknown command source 'autopilot'"),
    ({"cmd_timeout_ms": 800.0}, "cmd_timeout_ms: must be > 0 and <= 500"),
])
def test_the_sources_are_validated_with_a_one_line_error(section, pattern):
    for cls in (WheelsConfig, IrConfig):
        data = dict(section)
        if cls is IrConfig and "cmd_timeout_ms" in data:
            data["stale_ms"] = data.pop("cmd_timeout_ms")
            pattern = pattern.replace("cmd_timeout_ms", "stale_ms")
        with pytest.raises(ConfigError, match=pattern) as err:
            from_dict(cls, data, "deploy/x.toml: services.driver")
        assert "\n" not in str(err.value) and str(err.value).startswith("deploy/x.toml: services.driver")


def test_the_serial_wheels_watchdog_must_not_cut_a_fresh_source():
    with pytest.raises(ConfigError, match="backstop"):
        from_dict(WheelsConfig, {"backend": "hardware", "hardware": {"cmd_timeout_ms": 300.0}}, "x: services.wheels")
    assert from_dict(WheelsConfig, {"backend": "hardware"}, "x: services.wheels").hardware.cmd_timeout_ms == 450.0


# -- the IR driver ---------------------------------------------------------------------------------------


class Transmitter(IrLink):
    def __init__(self, bus: LocalBus):
        self.bus, self.sent = bus, []

    def send(self, code: int) -> bool:
        self.sent.append((self.bus.now_ns, command_for_code(code).value))
        return True


def ir(**cfg):
    bus = LocalBus()
    tx = Transmitter(bus)
    node = bus.add(IrNode(IrConfig(**cfg), lambda n: tx))
    bus.run_for(0.5)                                      # the start-up stop, a gap ago
    return bus, node, tx


def commands(bus, source: str, start_ns: int, end_ns: int, command: str, period_ms: int = 50) -> int:
    t = last = start_ns
    while t < end_ns:
        bus.at(t, bus.publish, topics.IR_CMDS[source], IrCmd(stamp_ns=t, command=command))
        last, t = t, t + period_ms * MS
    return last


def test_ir_stops_the_humanoid_at_the_timeout_exactly_though_refreshes_and_repeats_would_hold_it_back():
    # a repeat and a refresh would each go out within min_gap of the stop instant: they are held back
    bus, node, tx = ir(min_gap_ms=200.0, stale_ms=450.0, repeats=1, refresh_ms=200.0)
    t0 = bus.now_ns + 3 * MS
    last = commands(bus, "executor", t0, t0 + 1010 * MS, "forward", period_ms=101)
    bus.run_until(t0 + 3000 * MS)
    stops = [t for t, c in tx.sent if c == "stop" and t > t0]
    assert stops[0] == last + 450 * MS                   # the instant, not the next tick nor a gap later
    sends = [t for t, c in tx.sent if c == "forward"]
    assert sends[0] - t0 < 200 * MS and all(b - a >= 200 * MS for a, b in zip(sends, sends[1:]))
    assert len(sends) >= 4                               # the code, its repeat, refreshes
    assert max(sends) <= last + 250 * MS - 1 * MS        # nothing within the gap (and a hair) of the stop
    assert node.commander.stats.stale_stops == 1 and node.health()["active_source"] is None


def test_ir_teleop_preempts_the_executor_and_the_executor_gets_control_back():
    bus, node, tx = ir(min_gap_ms=200.0, refresh_ms=0.0, source_timeout_ms={"teleop": 300.0})
    t0 = bus.now_ns + 3 * MS
    commands(bus, "executor", t0, t0 + 3000 * MS, "forward")
    last_teleop = commands(bus, "teleop", t0 + 1000 * MS, t0 + 1500 * MS, "turn_left", period_ms=100)
    bus.run_until(t0 + 2500 * MS)
    after = [(t, c) for t, c in tx.sent if t >= t0]
    assert after[:3] == [(t0, "forward"), (t0 + 1000 * MS, "turn_left"), (last_teleop + 300 * MS, "forward")]
    assert node.health()["sources"]["executor"]["shadowed"] == 13     # 1050 ms to 1650 ms


def test_ir_an_unknown_command_is_counted_and_does_not_keep_the_humanoid_walking():
    bus, node, tx = ir()
    t0 = bus.now_ns + 3 * MS
    bus.at(t0, bus.publish, topics.IR_CMD_EXECUTOR, IrCmd(stamp_ns=t0, command="forward"))
    bus.at(t0 + 300 * MS, bus.publish, topics.IR_CMD_EXECUTOR, IrCmd(stamp_ns=t0, command="moonwalk"))
    bus.run_until(t0 + 1000 * MS)
    assert [(t, c) for t, c in tx.sent if t >= t0] == [(t0, "forward"), (t0 + 450 * MS, "stop")]
    assert node.counters["unknown_commands"] == 1 and node.health()["sources"]["executor"]["rejected"] == 1


def test_the_bus_tools_name_every_source_of_a_command_at_once():
    keys = Keys()
    assert keys.resolve("wheel_cmd") == "tandem/karel/wheels/cmd/*" and keys.resolve("ir_cmd") == "tandem/humanoid/ir/cmd/*"
    assert [keys.of(t) for t in topics.WHEEL_CMDS.values()] == [f"tandem/karel/wheels/cmd/{s}" for s in topics.COMMAND_SOURCES]
    assert keys.name_of("tandem/humanoid/ir/cmd/teleop") == "ir_cmd_teleop"
