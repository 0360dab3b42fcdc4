"""Hostile payloads over Zenoh to a launched deployment: a fuzz over every key, past and future stamps, the
schema's edge values. Real processes (deploy/sim.toml with the mission disabled: nothing drives the robots).

Every test counts on deltas of the services' own counters (``service/<name>/status``, asked by query)
and ends with the same checks: no service restarted (pids, the launcher's restarts) and no handler
raised (``handler_errors`` 0 everywhere). The tests run in file order on one deployment: the fuzz
first (it checks that nothing moved), the edge values last (some of them are valid wheel commands).
"""

from __future__ import annotations

import collections
import math
import os
import threading
import time

import msgpack
import numpy as np
import pytest
import zenoh

from shared import codec, topics
from shared.messages import MESSAGES
from shared.runner import MAX_FUTURE_NS
from tests.faults.busclient import K, services, status
from tests.hostile import HOUR_NS, YEAR_NS, classify, fuzz_payloads, hostile_payloads, payload, synthetic_body
from tests.integration.harness import client_session, launched, wait_for

QUIET = {"services": {"mission": {"launch": {"enabled": False}}}}      # nothing drives the robots
FUZZ_N = int(os.environ.get("TANDEM_FUZZ_N", "4000"))      # make test; the soak sends 100 000
SERVICES = ["recorder", "vision", "karel_ekf", "humanoid_kf", "world", "camera", "wheels", "ir"]


class Deployment:
    def __init__(self, run, session: zenoh.Session):
        self.run, self.session = run, session
        self.payloads: dict[str, list[bytes]] = collections.defaultdict(list)    # schema -> real payloads
        self.latest: dict[str, object] = {}                                    # topic name -> message
        self.lock = threading.Lock()
        self._subs = [session.declare_subscriber(K.everything, self._on)]
        self._pubs: dict[str, zenoh.Publisher] = {}

    def _on(self, sample) -> None:
        data = sample.payload.to_bytes()
        name = K.name_of(str(sample.key_expr))
        try:
            msg = codec.decode(data)
        except codec.DecodeError:
            return
        with self.lock:
            if len(self.payloads[msg.schema]) < 20:
                self.payloads[msg.schema].append(data)
            if name is not None:
                self.latest[name] = (time.monotonic(), msg)

    def valid(self) -> dict[str, list[bytes]]:
        """Real payloads of every schema seen, a synthetic one for the others."""
        with self.lock:
            out = {s: list(p) for s, p in self.payloads.items() if p}
        for schema in MESSAGES:
            out.setdefault(schema, [payload(schema, synthetic_body(schema), time.time_ns())])
        return out

    def put(self, key: str, data: bytes) -> None:
        if key not in self._pubs:
            self._pubs[key] = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                                             allowed_destination=zenoh.Locality.REMOTE)
        self._pubs[key].put(data)

    def statuses(self) -> dict[str, dict]:
        return {name: status(self.session, name) or {} for name in SERVICES}

    def pids(self) -> dict[str, int]:
        return {n: s["pid"] for n, s in services(self.session).items()}

    def truth(self, name: str):
        with self.lock:
            return self.latest[name][1]["pose"].copy()

    def close(self) -> None:
        for p in self._pubs.values():
            p.undeclare()
        for s in self._subs:
            s.undeclare()


@pytest.fixture(scope="module")
def dep(tmp_path_factory):
    with launched(tmp_path_factory.mktemp("hostile"), QUIET) as run:
        with client_session(run.port) as session:
            d = Deployment(run, session)
            try:
                assert wait_for(lambda: all(status(session, n, 2.0) for n in SERVICES), 60), run.output()
                assert wait_for(lambda: "karel_pose" in d.latest and "truth_karel" in d.latest, 30), run.output()
                time.sleep(1.0)
                d.pids0 = d.pids()
                yield d
            finally:
                d.close()


def subscribers(statuses: dict[str, dict]) -> dict[str, list[str]]:
    """topic name -> the services with an inbox of it."""
    out = collections.defaultdict(list)
    for name, fields in statuses.items():
        for inbox in fields.get("inboxes", {}):
            out[inbox].append(name)
    return out


def deltas(before: dict[str, dict], after: dict[str, dict], counter: str) -> dict[tuple[str, str], int]:
    return {(s, i): c.get(counter, 0) - before[s].get("inboxes", {}).get(i, {}).get(counter, 0)
            for s, f in after.items() for i, c in f.get("inboxes", {}).items()}


def assert_healthy(d: Deployment, statuses: dict[str, dict]) -> None:
    assert {n: f.get("handler_errors", 0) for n, f in statuses.items() if f.get("handler_errors")} == {}
    now = services(d.session)
    assert {n: s["pid"] for n, s in now.items()} == d.pids0, now
    assert all(s["restarts"] == 0 and s["state"] == "running" for s in now.values()), now


def settle(d: Deployment, done, timeout_s: float = 30.0) -> dict[str, dict]:
    """The statuses once ``done(statuses)`` holds (they are published once a second), or the last ones."""
    last: dict[str, dict] = {}

    def check() -> bool:
        nonlocal last
        last = d.statuses()
        return done(last)
    wait_for(check, timeout_s, step=1.0)
    return last


def keys_to_fuzz() -> list[tuple[str, type]]:
    """Every topic key (a service status as the key of a service that does not exist) and queryable."""
    out = []
    for t in topics.ALL:
        if isinstance(t, topics.Topic):
            key = K.status_of("nobody") if t is topics.SERVICE_STATUS else K.of(t)
            out.append((key, t.name, t.type))
    return out


def fuzz(d: Deployment, n: int, rate_hz: float):
    """Send ``n`` refused payloads spread over every topic key; (per topic name: refused sent, refused by the
    recorder's decoder, valid ones left out, kinds, send seconds)."""
    valid = d.valid()
    keys = keys_to_fuzz()
    per_key = math.ceil(1.2 * n / len(keys))         # some come out valid and are left out
    sent, bad_any, skipped, kinds = collections.Counter(), 0, 0, collections.Counter()
    plan = []
    for i, (key, name, cls) in enumerate(keys):
        own = {cls.SCHEMA: valid[cls.SCHEMA], **valid}
        for kind, data in fuzz_payloads(own, per_key, seed=i):
            if classify(cls, data) == "ok":            # a valid message would be handled, not dropped: left out
                skipped += 1
                continue
            plan.append((key, name, kind, data))
    rng = np.random.default_rng(1)
    order = rng.permutation(len(plan))[:n]
    for idx in order:
        _, name, kind, data = plan[idx]
        sent[name] += 1
        kinds[kind] += 1
        try:
            codec.decode(data)
        except codec.DecodeError:
            bad_any += 1                               # what the recorder (no expected schema) cannot decode
    t0 = time.monotonic()
    for j, idx in enumerate(order):
        d.put(plan[idx][0], plan[idx][3])
        if rate_hz and (ahead := (j + 1) / rate_hz - (time.monotonic() - t0)) > 0:
            time.sleep(ahead)
    return sent, bad_any, skipped, kinds, time.monotonic() - t0


def run_fuzz(d: Deployment, n: int, rate_hz: float, report, settle_s: float = 60.0) -> None:
    before = d.statuses()
    karel0, humanoid0 = d.truth("truth_karel"), d.truth("truth_humanoid")
    sent, bad_any, skipped, kinds, seconds = fuzz(d, n, rate_hz)
    subs = subscribers(before)
    want = {(s, name): sent[name] for name in sent for s in subs.get(name, [])}
    t_sent = time.monotonic()

    def counted(st) -> bool:
        got = deltas(before, st, "dropped_bad")
        rec = st["recorder"].get("undecodable", 0) - before["recorder"].get("undecodable", 0)
        lost = sum(v for (svc, _), v in deltas(before, st, "dropped_overflow").items() if svc == "recorder")
        return all(got.get(k, 0) >= v for k, v in want.items()) and rec + lost >= bad_any
    after = settle(d, counted, settle_s)
    t_counted = time.monotonic() - t_sent
    got = deltas(before, after, "dropped_bad")
    rec = after["recorder"].get("undecodable", 0) - before["recorder"].get("undecodable", 0)
    overflow = sum(deltas(before, after, "dropped_overflow").values())
    rec_overflow = sum(v for (svc, _), v in deltas(before, after, "dropped_overflow").items() if svc == "recorder")
    print(f"[fuzz] {sum(sent.values())} refused payloads over {len(sent)} keys in {seconds:.1f} s "
          f"({sum(sent.values()) / seconds:.0f}/s), all counted {t_counted:.1f} s after the last; kinds "
          f"{dict(kinds)}; {skipped} generated ones decoded as valid and were left out; recorder undecodable "
          f"+{rec}, overflow +{overflow}")
    if {k: got.get(k, 0) for k in want} != want:       # say whether they arrived at all (a link, or the counting)
        received = deltas(before, after, "received")
        short = {k: (want[k], got.get(k, 0), received.get(k, 0)) for k in want if got.get(k, 0) != want[k]}
        silent = sorted(n for n in SERVICES if not after.get(n))
        pytest.fail(f"(service, input): (sent, counted bad, received) {short}; no status answered from {silent}; "
                    f"links of the test's session {len(list(d.session.info.peers_zid()))} peers")
    assert all(v == 0 for k, v in got.items() if k not in want), got      # and nothing else
    # the recorder kept and counted each, or (a flood beyond its pace on a loaded host) dropped it, counted
    assert rec <= bad_any <= rec + rec_overflow, (rec, rec_overflow, bad_any)
    assert np.array_equal(d.truth("truth_karel"), karel0), (karel0, d.truth("truth_karel"))   # nothing moved
    assert np.array_equal(d.truth("truth_humanoid"), humanoid0)
    assert_healthy(d, after)
    report(f"{sum(sent.values())} malformed payloads over {len(sent)} keys",
           "each refused at the door and counted; nothing moves; no service restarts",
           f"{sum(sent.values()) / seconds:.0f} payloads/s; every one counted ({t_counted:.1f} s after the last); "
           f"the robots' truth unchanged; the recorder kept {rec / max(bad_any, 1):.0%} of those it cannot decode "
           f"and counted the rest as overflow; 0 handler errors, 0 restarts")


def test_a_fuzz_over_every_key_is_counted_payload_by_payload_and_moves_nothing(dep, fault_report):
    run_fuzz(dep, FUZZ_N, rate_hz=1500.0, report=fault_report)


@pytest.mark.soak
def test_a_100000_payload_fuzz_over_every_key(dep, fault_report):
    run_fuzz(dep, 100_000, rate_hz=400.0, report=fault_report, settle_s=300.0)   # about the recorder's pace on a loaded host


def restamped(data: bytes, stamp_ns: int) -> bytes:
    raw = msgpack.unpackb(data, raw=False)
    return msgpack.packb({**raw, "stamp_ns": stamp_ns}, use_bin_type=True)


def test_truth_ticks_and_markers_stamped_a_year_ahead_and_an_hour_behind(dep, fault_report):
    d = dep
    poses: list[tuple[float, int, np.ndarray]] = []
    sub = d.session.declare_subscriber(K.karel_pose, lambda s: poses.append(
        (time.monotonic(), (m := codec.decode(s.payload.to_bytes())).stamp_ns, m["pose"])))
    before = d.statuses()
    valid = d.valid()
    burst = {"truth_karel": "sim.truth", "truth_humanoid": "sim.truth", "ticks": "karel.ticks",
             "marker": "humanoid.marker"}
    n = 200
    for _i in range(n):
        now = time.time_ns()
        for name, schema in burst.items():
            base = valid[schema][-1]
            d.put(K.of(topics.BY_NAME[name]), restamped(base, now + YEAR_NS))
            d.put(K.of(topics.BY_NAME[name]), restamped(base, now - HOUR_NS))
        time.sleep(0.01)
    t_burst = time.monotonic()
    subs = subscribers(before)
    want_future = {(s, name): n for name in burst for s in subs[name] if s != "recorder"}

    def counted(st) -> bool:
        got = deltas(before, st, "dropped_future")
        old = st["karel_ekf"].get("dropped_old_ticks", 0) - before["karel_ekf"].get("dropped_old_ticks", 0)
        lost = (st["humanoid_kf"].get("frames_without_karel_pose", 0)
                - before["humanoid_kf"].get("frames_without_karel_pose", 0))
        return all(got.get(k, 0) >= v for k, v in want_future.items()) and old >= n and lost >= n
    after = settle(d, counted, 30.0)
    time.sleep(3.0)
    sub.undeclare()
    got = deltas(before, after, "dropped_future")
    assert {k: got.get(k, 0) for k in want_future} == want_future          # the future ones, at the door
    old = after["karel_ekf"].get("dropped_old_ticks", 0) - before["karel_ekf"].get("dropped_old_ticks", 0)
    late = {k: after["karel_ekf"].get(k, 0) - before["karel_ekf"].get(k, 0) for k in ("dropped_jumps",)}
    print(f"[stamps] {n} each of truth_karel, truth_humanoid, ticks, marker a year ahead and an hour behind: "
          f"dropped_future {({f'{s}/{i}': v for (s, i), v in got.items() if v})}, karel_ekf dropped_old_ticks "
          f"+{old} {late}")
    assert old == n                                                      # the past ticks, by the EKF node
    # the past markers: no pose of Karel that old to compose with (each counted; live frames may add a few)
    assert (after["humanoid_kf"].get("frames_without_karel_pose", 0)
            - before["humanoid_kf"].get("frames_without_karel_pose", 0)) >= n
    assert late["dropped_jumps"] == 0
    later = [p for p in poses if p[0] > t_burst + 1.0]
    assert len(later) > 50, len(poses)                                   # the EKF goes on publishing
    truth = d.truth("truth_karel")
    err = max(math.hypot(*(p[2][:2] - truth[:2])) for p in later)
    print(f"[stamps] Karel's EKF after the burst: {len(later)} poses, error at most {err:.3f} m")
    assert err < 0.05
    assert all(abs(s - time.time_ns()) < 60 * 10**9 for _, s, _ in later)   # stamped now, not a year off
    assert_healthy(d, after)
    fault_report(f"{n} truths, ticks and markers each stamped a year ahead and an hour behind",
                 "future stamps refused at the door, past ones by the estimators; Karel's pose goes on",
                 f"all {sum(got.values())} future deliveries and {old} past ticks counted; Karel's EKF within "
                 f"{err * 100:.1f} cm of the truth after the burst, stamped now")


def test_schema_edge_values_over_zenoh_are_refused_at_the_door_or_handled(dep, fault_report):
    """A subset of the unit test's hostile messages (tests/unit/test_hostile_inputs.py), to every input key of
    the running services: refused ones counted as dropped_bad, future ones as dropped_future, none raises."""
    d = dep
    before = d.statuses()
    subs = subscribers(before)
    valid = d.valid()
    want_bad, want_future, sent = collections.Counter(), collections.Counter(), 0
    for name, services_of in sorted(subs.items()):
        t = topics.BY_NAME.get(name)
        if not isinstance(t, topics.Topic):
            continue                                  # the recorder's raw input
        base = msgpack.unpackb(valid[t.type.SCHEMA][-1], raw=False)["body"]       # a real one, if seen
        now = time.time_ns()                 # "beyond the future window" is 1 s beyond it: sent within 1 s
        for _, data, _ in hostile_payloads(t.type, base, now):
            fate = classify(t.type, data)                  # the codec's door (its agreement with the schema:
            if fate == "ok" and codec.decode(data).stamp_ns > now + MAX_FUTURE_NS:   # the unit test)
                fate = "future"
            d.put(K.of(t), data)
            sent += 1
            for s in services_of:
                if s != "recorder":
                    (want_bad if fate == "bad" else want_future if fate == "future" else collections.Counter())[
                        (s, name)] += 1
            time.sleep(0.002)

    def counted(st) -> bool:
        bad, fut = deltas(before, st, "dropped_bad"), deltas(before, st, "dropped_future")
        return all(bad.get(k, 0) >= v for k, v in want_bad.items()) and all(
            fut.get(k, 0) >= v for k, v in want_future.items())
    after = settle(d, counted, 30.0)
    bad, fut = deltas(before, after, "dropped_bad"), deltas(before, after, "dropped_future")
    print(f"[edges over zenoh] {sent} payloads; refused {sum(want_bad.values())} and future "
          f"{sum(want_future.values())} deliveries expected")
    assert {k: bad.get(k, 0) for k in want_bad} == dict(want_bad)
    assert {k: fut.get(k, 0) for k in want_future} == dict(want_future)
    time.sleep(1.5)                                   # what the handlers did shows in the next status
    assert_healthy(d, d.statuses())
    fault_report(f"every field's edge values ({sent} schema-shaped payloads) to every running service",
                 "out-of-range values refused at the door and counted; none raises in a handler",
                 f"{sum(want_bad.values())} refusals and {sum(want_future.values())} future stamps counted, "
                 f"exactly; 0 handler errors, 0 restarts")
