"""The secured deployment's pieces without processes: ``[bus]`` validation, a deploy file's ``base``,
``tandem certs``, and the router's access-control list checked against what every service's node
declares (deploy/multihost/router.json5 evaluated as Zenoh does: default deny, allow if any rule of a
policy whose subject is the identity includes the key)."""

from __future__ import annotations

import json
import os
import time

import pytest
import zenoh
from cryptography import x509
from cryptography.x509.oid import NameOID

from experiments.deployed import build, deployment
from shared import topics
from shared.bus import Bus, BusConfig, BusUnreachable
from shared.config import dump_toml, from_dict
from shared.errors import ConfigError
from shared.keys import Keys
from shared.runtime import Deployment, read_deploy
from tandem.certs import identities, make_certs
from tandem.launcher import Launcher
from tests.integration.harness import ROOT, free_port

K = Keys()
SECURE = ROOT / "deploy" / "multihost" / "sim.toml"
COMMANDERS = ("executor", "mission", "teleop")
# the command keys as the access-control list spells them: the plain one, and one per source below it
WHEEL_CMD, IR_CMD = f"{K.namespace}/karel/wheels/cmd", f"{K.namespace}/humanoid/ir/cmd"
DRIVERS = {"camera": [K.image], "wheels": [K.ticks, K.sim_karel_drive], "ir": [K.ir_sent, K.sim_humanoid_drive],
           "world": [K.truth_karel, K.truth_humanoid]}


def bus_config(**kw) -> BusConfig:
    return from_dict(BusConfig, kw, "deploy.toml: bus")


@pytest.mark.parametrize("kw, says", [
    ({"mode": "client"}, "needs the router's endpoint in connect"),
    ({"mode": "peer", "credentials_dir": "c"}, "mode must be \"client\""),
    ({"mode": "client", "listen": ["tcp/127.0.0.1:0"], "connect": ["tls/localhost:7448"], "credentials_dir": "c"},
     "listen must be []"),
    ({"mode": "client", "listen": [], "connect": ["tcp/localhost:7448"], "credentials_dir": "c"},
     "must be tls/HOST:PORT"),
    ({"mode": "client", "listen": [], "connect": ["tls/localhost:7448"], "credentials_dir": "c",
      "multicast_scouting": True}, "multicast_scouting must be false"),
    ({"mode": "client", "connect": ["tcp/localhost:7448"], "connect_timeout_ms": -5}, "connect_timeout_ms"),
])
def test_a_wrong_bus_section_is_one_line(kw, says):
    with pytest.raises(ConfigError) as err:
        bus_config(**kw)
    assert says in str(err.value) and "\n" not in str(err.value) and str(err.value).startswith("deploy.toml: bus")


def test_a_secured_session_presents_its_identity_and_gossips_nothing(tmp_path):
    make_certs(tmp_path)
    cfg = bus_config(mode="client", listen=[], connect=["tls/localhost:7448"], credentials_dir=str(tmp_path))
    z = cfg.zenoh_config("wheels")
    get = lambda key: json.loads(z.get_json(key))    # noqa: E731
    assert get("scouting/gossip/enabled") is False and get("scouting/multicast/enabled") is False
    assert get("transport/link/tls/connect_certificate") == str(tmp_path / "wheels.pem")
    assert get("transport/link/tls/enable_mtls") is True
    assert get("transport/auth/usrpwd/user") == "wheels"
    assert get("transport/auth/usrpwd/password") == (tmp_path / "wheels.password").read_text().strip()
    assert get("listen/endpoints") == {"router": ["tcp/[::]:7447"], "peer": ["tcp/[::]:0"]}   # untouched: a
    # client never listens (test_secure shows it from /proc)
    with pytest.raises(ConfigError, match="no .*nobody.pem for identity 'nobody'.*tandem certs --out"):
        cfg.zenoh_config("nobody")


def test_client_mode_through_a_plain_router_works(tmp_path):
    """The README's client mode (a router in connect, no launcher hub) opens and carries data."""
    port = free_port()
    router = zenoh.Config()
    for key, value in (("mode", "router"), ("listen/endpoints", [f"tcp/127.0.0.1:{port}"]),
                       ("scouting/multicast/enabled", False)):
        router.insert_json5(key, json.dumps(value))
    cfg = bus_config(mode="client", listen=[], connect=[f"tcp/127.0.0.1:{port}"])
    with zenoh.open(router), Bus(cfg, "a") as a, Bus(cfg, "b") as b:
        inbox = b.subscribe(K.ticks, raw=True)
        assert a.session is not None
        pub = a.session.declare_publisher(K.ticks)
        deadline = time.monotonic() + 5
        while not inbox.received and time.monotonic() < deadline:
            pub.put(b"x")
            time.sleep(0.05)
        pub.undeclare()
        assert inbox.received
    with pytest.raises(BusUnreachable, match="no router reachable"):          # and no router: one line
        with Bus(bus_config(mode="client", listen=[], connect=[f"tcp/127.0.0.1:{port}"], connect_timeout_ms=0), "a"):
            pass


def test_a_deploy_file_on_a_base(tmp_path):
    data = read_deploy(SECURE)
    assert data["bus"]["mode"] == "client" and data["bus"]["namespace"] == "tandem"     # own key, base's key
    assert data["services"] == read_deploy(ROOT / "deploy" / "sim.toml")["services"]
    (tmp_path / "a.toml").write_text('base = "b.toml"\n')
    (tmp_path / "b.toml").write_text('base = "a.toml"\n')
    with pytest.raises(ConfigError, match="includes itself"):
        read_deploy(tmp_path / "a.toml")


def test_the_launcher_checks_every_identity_and_has_no_hub_in_client_mode(tmp_path):
    (tmp_path / "d.toml").write_text(f'base = "{SECURE}"\n[bus]\ncredentials_dir = "{tmp_path / "none"}"\n')
    with pytest.raises(ConfigError, match="d.toml: bus.credentials_dir: no .*ca.pem for identity 'launcher'"):
        Launcher(tmp_path / "d.toml")
    make_certs(tmp_path / "none")
    (tmp_path / "none" / "wheels.key").rename(tmp_path / "wheels.key")
    with pytest.raises(ConfigError, match="no .*wheels.key for identity 'wheels'"):
        Launcher(tmp_path / "d.toml")
    (tmp_path / "wheels.key").rename(tmp_path / "none" / "wheels.key")
    launcher = Launcher(tmp_path / "d.toml", run_id="x")
    assert launcher.resolved()["run"]["hub"] == "" and launcher.endpoint == "tls/localhost:7448"
    with pytest.raises(ConfigError, match="no hub in client mode"):
        Launcher(tmp_path / "d.toml", port=7447)


def test_a_secured_run_replays_on_a_loopback_hub(tmp_path):
    from tandem.replay import replay_deploy

    (tmp_path / "config.toml").write_text(dump_toml(read_deploy(SECURE)))
    bus = from_dict(BusConfig, replay_deploy(tmp_path, str(tmp_path))["bus"], "bus")
    assert bus.mode == "peer" and not bus.secured and not bus.connect and bus.listen == ["tcp/127.0.0.1:0"]


def test_certs_are_made_once_and_verify(tmp_path):
    first = make_certs(tmp_path)
    assert not first.kept and {"ca.pem", "router.pem", "guest.pem", "users.txt"} <= set(first.written)
    again = make_certs(tmp_path)
    assert not again.written and set(again.kept) == set(first.written)
    ca = x509.load_pem_x509_certificate((tmp_path / "ca.pem").read_bytes())
    for name in ["router", *identities()]:
        cert = x509.load_pem_x509_certificate((tmp_path / f"{name}.pem").read_bytes())
        cert.verify_directly_issued_by(ca)
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        assert os.stat(tmp_path / f"{name}.key").st_mode & 0o077 == 0
    router = x509.load_pem_x509_certificate((tmp_path / "router.pem").read_bytes())
    sans = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {str(v) for v in sans.get_values_for_type(x509.DNSName)} == {"localhost"}
    assert {str(v) for v in sans.get_values_for_type(x509.IPAddress)} == {"127.0.0.1"}
    users = dict(line.split(":", 1) for line in (tmp_path / "users.txt").read_text().split())
    assert set(users) == set(identities())
    assert all(users[n] == (tmp_path / f"{n}.password").read_text().strip() for n in users)
    assert {"teleop", "guest", "launcher", "tools", "wheels", "executor"} <= set(users)
    # a certificate of another authority, or a new router name, is made again; the rest is kept
    other = make_certs(tmp_path / "other")
    assert other.written
    (tmp_path / "guest.pem").write_bytes((tmp_path / "other" / "guest.pem").read_bytes())
    redo = make_certs(tmp_path, router_hosts=["karel.local"])
    assert set(redo.written) == {"guest.pem", "guest.key", "router.pem", "router.key"}


# -- the access-control list -------------------------------------------------------------------------


def acl() -> dict:
    cfg = zenoh.Config.from_file(str(ROOT / "deploy" / "multihost" / "router.json5"))
    return json.loads(cfg.get_json("access_control"))


def allowed(identity: str, message: str, key: str, flow: str = "ingress") -> bool:
    """Does the router let ``identity`` (certificate common name and user name) send ``message`` on ``key``?"""
    a = acl_cache()
    assert a["enabled"] and a["default_permission"] == "deny"
    rules = {r["id"]: r for r in a["rules"]}
    subjects = {s["id"]: s for s in a["subjects"]}

    def is_subject(s: dict) -> bool:
        return all(identity in (s.get(attr) or [identity]) for attr in ("cert_common_names", "usernames"))

    for policy in a["policies"]:
        if not any(is_subject(subjects[s]) for s in policy["subjects"]):
            continue
        for r in (rules[i] for i in policy["rules"]):
            assert r["permission"] == "allow"
            if message in r["messages"] and flow in r["flows"] and any(
                    zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in r["key_exprs"]):
                return True
    return False


_ACL: dict = {}


def acl_cache() -> dict:
    if not _ACL:
        _ACL.update(acl())
    return _ACL


def test_every_service_may_do_what_its_node_declares():
    dep = deployment(Deployment.load(SECURE), scenario=str(ROOT / "deploy/scenarios/scenario1.toml"))
    for name in dep.services:
        node = build(name, dep)
        status = K.status_of(name)
        for key in [K.of(p.topic) for p in node.ports] + [status]:
            assert allowed(name, "put", key), (name, key)
        for key in [K.of(i.topic) for i in node.inputs] + [f"{K.namespace}/{r.path}" for r in node.raw_inputs]:
            assert allowed(name, "declare_subscriber", key), (name, key)
        for key in [K.of(s.query) for s in node.served] + [status]:
            assert allowed(name, "declare_queryable", key) and allowed(name, "reply", key), (name, key)
        for key in [K.of(c.query) for c in node.clients]:
            assert allowed(name, "query", key), (name, key)
        assert allowed(name, "liveliness_token", K.alive(name))
        # and the router hands it what it subscribed to, and the queries it serves
        assert allowed(name, "put", K.karel_pose, flow="egress") and allowed(name, "query", status, flow="egress")


def test_only_the_commanders_command_and_only_the_drivers_sense():
    for identity in identities():
        for key in (WHEEL_CMD, IR_CMD):
            assert allowed(identity, "put", key) == (identity in COMMANDERS), (identity, key)
        for source in COMMANDERS:         # a per-source key: its own source only
            for key in (f"{WHEEL_CMD}/{source}", f"{IR_CMD}/{source}"):
                assert allowed(identity, "put", key) == (identity == source), (identity, key)
        for driver, keys in DRIVERS.items():
            for key in keys:
                assert allowed(identity, "put", key) == (identity == driver), (identity, key)
        assert not allowed(identity, "delete", WHEEL_CMD)
    # the tools and the guest watch (subscribe, liveliness, ask a status) and do nothing else
    for identity in ("tools", "guest"):
        assert allowed(identity, "declare_subscriber", K.everything)
        assert allowed(identity, "liveliness_query", K.alive_all)
        assert allowed(identity, "query", K.status_of("wheels"))
        assert not allowed(identity, "put", K.status_of("wheels"))
        assert not allowed(identity, "put", K.karel_pose)
        assert not allowed(identity, "query", K.plan_request)
        assert not allowed(identity, "declare_queryable", K.plan_request)
    assert allowed("executor", "query", K.plan_request) and allowed("teleop", "query", K.plan_request)
    assert allowed("executor", "query", f"{K.plan_request}/executor")
    assert not allowed("planner", "put", WHEEL_CMD) and not allowed("karel_ekf", "put", K.humanoid_pose)
    assert not allowed("guest", "put", "elsewhere/karel/wheels/cmd") and not allowed("executor", "put", "@/x")


def test_only_the_operator_swaps_a_driver_and_only_the_launcher_serves_it_and_says_so():
    swap, event = K.of(topics.DRIVER_SWAP), K.of(topics.LAUNCHER_EVENT)
    for identity in identities():
        assert allowed(identity, "query", swap) == (identity == "teleop"), identity
        for message in ("declare_queryable", "reply"):
            assert allowed(identity, message, swap) == (identity == "launcher"), (identity, message)
        assert allowed(identity, "put", event) == (identity == "launcher"), identity
        assert allowed(identity, "declare_subscriber", event)            # the recorder records it, anyone watches
    assert allowed("teleop", "reply", swap, flow="egress") and allowed("launcher", "query", swap, flow="egress")
