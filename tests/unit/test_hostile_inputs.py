"""Every service node, every input, every field: the schema's edge values never raise out of a handler.

The deployed nodes of deploy/sim.toml (scenario tests/data/short.toml, planner and executor included) run on
the LocalBus at wall-clock stamps with every message through the codec (``wire=True``: what a node
publishes must decode too). After a warm-up, each node's inputs (subscriptions, the queries it serves,
the replies it gets) receive the hostile payloads of tests/hostile.py, built from the schemas: what the
schema refuses must be refused at decode, the rest (far past and just-future stamps among them) is handed
to the handler, which must not raise. Then the deployment runs on and every node must still publish.
The recorder (raw input, the real bus only) takes every payload of every key on its own.
"""

from __future__ import annotations

import collections
import time
import traceback

import numpy as np
import pytest
import rerun as rr

from experiments.deployed import build, deployment
from services.recorder.config import RecorderConfig
from services.recorder.core import RerunLogger
from services.recorder.node import RecorderNode
from shared import codec, topics
from shared.keys import Keys
from shared.localbus import LocalBus
from shared.maps import floor_area
from shared.messages import SCHEMAS, Msg
from shared.models import Models
from shared.runner import MAX_FUTURE_NS
from tests.hostile import classify, hostile_payloads, synthetic_body, wire_body
from tests.integration.harness import ROOT

NAMES = ["world", "wheels", "camera", "vision", "karel_ekf", "humanoid_kf", "ir", "planner", "executor"]
#: what each node must still publish after the barrage
MUST_PUBLISH = {"world": ["truth_karel", "truth_humanoid"], "wheels": ["ticks"], "camera": ["image"],
                "vision": ["lines", "marker"], "karel_ekf": ["karel_pose", "karel_pose_odom"],
                "humanoid_kf": ["humanoid_pose", "humanoid_kf_status"], "planner": ["plan"],
                "executor": ["wheel_cmd_executor", "executor_status"], "ir": []}


def inputs_of(node) -> list[tuple[str, type[Msg], object]]:
    """(name, message type, handler) of every way a message reaches the node."""
    return ([(i.topic.name, i.topic.type, i.handler) for i in node.inputs]
            + [(s.query.name, s.query.request, s.handler) for s in node.served]
            + [(c.query.name + ".reply", c.query.reply, c.on_reply) for c in node.clients])


class Barrage:
    def __init__(self):
        dep = deployment(ROOT / "deploy/sim.toml", seed=3, scenario=str(ROOT / "tests/data/short.toml"),
                         services={"planner": {"max_seconds": 0.3}})
        self.bus = bus = LocalBus(t0_ns=time.time_ns(), wire=True, raise_errors=True)
        self.nodes = {n: bus.add(build(n, dep)) for n in NAMES}
        self.errors: list[tuple[str, str]] = []           # (what, traceback)
        self.codec_mismatch: list[str] = []
        self.fates = collections.Counter()
        self.fields_hit: dict[tuple[str, str], set[str]] = collections.defaultdict(set)
        seen: dict[str, Msg] = {}
        for t in topics.ALL:
            if isinstance(t, topics.Topic):
                bus.tap(t, lambda m, t=t: seen.__setitem__(t.name, m))
        self._run("warm-up", bus.run_for, 3.0)
        self.warm_errors = list(self.errors)
        for name, node in self.nodes.items():
            for what, cls, handler in inputs_of(node):
                base = wire_body(seen[what]) if what in seen else synthetic_body(cls.SCHEMA)
                for label, data, fate in hostile_payloads(cls, base, bus.now_ns):
                    self.fields_hit[(name, what)].add(label.split(" ")[0])
                    got = classify(cls, data)
                    if got != ("bad" if fate == "bad" else "ok"):
                        self.codec_mismatch.append(f"{name}/{what} {label}: {fate} expected, codec says {got}")
                    if got == "bad":
                        self.fates["refused"] += 1
                        continue
                    msg = codec.decode_as(data, cls)
                    if msg.stamp_ns > bus.now_ns + MAX_FUTURE_NS:          # the runner's door
                        self.fates["future"] += 1
                        continue
                    self.fates["handled"] += 1
                    self._run(f"{name}/{what}: {label}", handler, msg)
                self._run(f"{name}/{what}: the run after", bus.run_for, 0.1)
        self.sent = {n: {p.topic.name: p.sent for p in node.ports} for n, node in self.nodes.items()}
        self._run("the run after everything", bus.run_for, 3.0)
        self.after = {n: {p.topic.name: p.sent - self.sent[n][p.topic.name] for p in node.ports}
                      for n, node in self.nodes.items()}

    def _run(self, what: str, fn, *args) -> None:
        try:
            fn(*args)
            self.bus.run_until(self.bus.now_ns)          # what the handler published is delivered now
        except Exception:
            self.errors.append((what, traceback.format_exc(limit=-6)))


@pytest.fixture(scope="module")
def barrage() -> Barrage:
    return Barrage()


def test_every_field_of_every_input_of_every_node_was_sent_its_edge_values(barrage):
    assert not barrage.warm_errors
    for name, node in barrage.nodes.items():
        for what, cls, _ in inputs_of(node):
            assert set(SCHEMAS[cls.SCHEMA]) | {"stamp"} <= barrage.fields_hit[(name, what)], (name, what)
    assert barrage.fates["handled"] > 800 and barrage.fates["refused"] > 400 and barrage.fates["future"] > 20
    print(f"[edges] {dict(barrage.fates)}")


def test_what_the_schema_refuses_is_refused_at_decode_and_the_rest_decodes(barrage):
    assert not barrage.codec_mismatch, "\n".join(barrage.codec_mismatch[:20])


def test_no_schema_valid_message_raises_out_of_a_handler(barrage, fault_report):
    assert not barrage.errors, "\n\n".join(f"{what}\n{tb}" for what, tb in barrage.errors[:5])
    assert all(node.counters.get("handler_errors", 0) == 0 for node in barrage.nodes.values())
    fault_report(f"every field's edge values to every input of every node, in process ({len(barrage.nodes)} nodes)",
                 "no schema-valid message raises out of a handler",
                 f"{sum(barrage.fates.values())} messages ({barrage.fates['handled']} handled, "
                 f"{barrage.fates['refused']} refused at decode, {barrage.fates['future']} future): 0 handler errors")


def test_every_node_still_publishes_valid_output_after_the_barrage(barrage):
    """Everything published goes through the codec (wire mode): a NaN or a pose beyond the schema's bound
    would have raised in its publisher's handler."""
    for name, ports in MUST_PUBLISH.items():
        for port in ports:
            assert barrage.after[name][port] > 0, (name, port, barrage.after[name])
    karel = barrage.nodes["karel_ekf"].ekf.mu
    assert np.all(np.isfinite(karel)) and np.all(np.abs(karel[:2]) < 100.0), karel


def test_the_recorder_keeps_or_counts_every_hostile_payload_of_every_key(tmp_path):
    models = Models()
    rec = rr.RecordingStream("tandem-test", recording_id="hostile")
    rec.save(tmp_path / "run.rrd")
    keys = Keys()
    node = RecorderNode(RecorderConfig(), tmp_path, lambda: (rec, RerunLogger(rec, keys, models, floor_area(models), 50)))
    node.start()
    now = time.time_ns()
    sent = bad = 0
    for t in topics.ALL:
        cls = t.type if isinstance(t, topics.Topic) else t.request
        key = keys.of(topics.status_of("vision") if t is topics.SERVICE_STATUS else t)
        for _, data, _fate in hostile_payloads(cls, synthetic_body(cls.SCHEMA), now):
            node.on_payload(key, data, now)          # a handler that raised would fail the test here
            sent += 1
            bad += classify_any(data) == "bad"
    node.flush()
    node.stop()
    assert node.buslog.count == sent                  # every payload is in the bus log, as it came
    assert node.counters.get("undecodable", 0) == bad
    assert node.counters.get("rerun_errors", 0) == 0, node.counters


def classify_any(data: bytes) -> str:
    """Whether a payload decodes as any schema (the recorder decodes without expecting one)."""
    try:
        codec.decode(data)
    except codec.DecodeError:
        return "bad"
    return "ok"
