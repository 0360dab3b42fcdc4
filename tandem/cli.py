"""The ``tandem`` command: launch, introspect, plan, experiment, replay.

This module is the command line's own output, so it prints.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import signal
import sys
import threading
import time
from pathlib import Path

import zenoh

from shared import codec
from shared.bus import Bus
from shared.errors import DecodeError, TandemError
from shared.json_schema import write_schemas
from shared.keys import KEYS, Keys
from shared.runtime import Deployment, setup_logging
from tandem.busdoc import keys_markdown


def _bus_for(args: argparse.Namespace) -> Bus:
    dep = Deployment.load(args.deploy)
    connect = args.connect or f"tcp/127.0.0.1:{dep.bus.hub_port}"
    cfg = dataclasses.replace(dep.bus, connect=[connect], listen=["tcp/127.0.0.1:0"])
    return Bus(cfg, f"cli-{int(time.time() * 1000) % 100000}")


def cmd_launch(args: argparse.Namespace) -> int:
    from tandem.launcher import Launcher

    launcher = Launcher(args.deploy, duration_s=args.duration, scenario=args.scenario, run_id=args.run_id,
                        profile=args.profile,
                        port=args.port)
    rc = launcher.run()
    if args.summary:
        print_summary(launcher.run_dir)
    return rc


def print_summary(run_dir) -> None:
    from tandem.summary import format_summary, summarize

    print(format_summary(summarize(run_dir), Path(run_dir)))


def _until_signal(seconds: float | None) -> threading.Event:
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if seconds:
        threading.Timer(seconds, stop.set).start()
    return stop


def cmd_echo(args: argparse.Namespace) -> int:
    keys = Keys(Deployment.load(args.deploy).bus.namespace)
    key = keys.resolve(args.key)
    stop = _until_signal(args.seconds)
    shown = 0
    with _bus_for(args) as bus:
        inbox = bus.subscribe(key, raw=True, depth=10000)
        while not stop.is_set() and (args.count == 0 or shown < args.count):
            inbox.wait(0.1)
            for k, payload, _ in inbox.drain():
                try:
                    msg = codec.decode(payload)
                    out = {"key": k, "schema": msg.schema, "stamp_ns": msg.stamp_ns, "frame": msg.frame,
                           "seq": msg.seq, "body": codec.to_plain(msg.body)}
                except DecodeError as exc:
                    out = {"key": k, "error": str(exc), "bytes": len(payload)}
                print(json.dumps(out) if args.json else _pretty(out), flush=True)
                shown += 1
                if args.count and shown >= args.count:
                    break
    stop.set()
    return 0


def _pretty(out: dict) -> str:
    if "error" in out:
        return f"--- {out['key']}  UNDECODABLE ({out['bytes']} B): {out['error']}"
    body = json.dumps(out["body"], separators=(", ", ": "))
    if len(body) > 400:
        body = body[:400] + " ..."
    return f"--- {out['key']}  {out['schema']}  stamp={out['stamp_ns']}  seq={out['seq']}\n{body}"


def cmd_list(args: argparse.Namespace) -> int:
    dep = Deployment.load(args.deploy)
    keys = Keys(dep.bus.namespace)
    seen: set[str] = set()
    with _bus_for(args) as bus:
        assert bus.session is not None
        # a history subscriber collects the tokens as the mesh connects us to each peer
        sub = bus.session.liveliness().declare_subscriber(
            keys.alive_all, history=True, handler=lambda s: seen.add(str(s.key_expr).rsplit("/", 1)[-1])
            if s.kind == zenoh.SampleKind.PUT else None)
        time.sleep(args.timeout)
        sub.undeclare()
    names = sorted(n for n in seen if not n.startswith("cli-"))
    for n in names:
        print(n)
    if not names:
        print("no live services", file=sys.stderr)
    return 0


def cmd_keys(args: argparse.Namespace) -> int:
    if args.json_schemas:
        for path in write_schemas(args.json_schemas):
            print(path)
        return 0
    print(keys_markdown(args.namespace) if args.markdown else
          "\n".join(f"{args.namespace}/{path}  [{schema}]  {doc}" for path, schema, doc in KEYS.values()))
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from tandem.replay import replay

    out = replay(args.run_dir, speed=args.speed, recordings=args.recordings)
    if args.summary:
        print_summary(out)
    else:
        print(f"replay recorded in {out}")
    return 0


def cmd_plan(args: list[str]) -> int:
    from tandem.plan import main as plan_main

    return plan_main(args)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tandem", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    def bus_args(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--deploy", default="deploy/sim.toml", help="deploy file (bus settings, namespace)")
        sp.add_argument("--connect", default="", help="endpoint to connect to (default: the launcher hub, tcp/127.0.0.1:<bus.hub_port>)")

    sp = sub.add_parser("launch", help="start every service of a deploy file")
    sp.add_argument("deploy")
    sp.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    sp.add_argument("--scenario", default=None, help="scenario file for the planner and executor")
    sp.add_argument("--run-id", default=None)
    sp.add_argument("--port", type=int, default=None, help="loopback port of the discovery hub")
    sp.add_argument("--summary", action="store_true", help="print the run summary at the end")
    sp.add_argument("--profile", default=None,
                    help="the simulated world's profile (ideal, realistic, or a profile file); default: [world] profile")
    sp.set_defaults(func=cmd_launch)

    sp = sub.add_parser("echo", help="print decoded messages of a key expression live")
    sp.add_argument("key", help="key expression (tandem/karel/**) or a key name (karel_pose)")
    sp.add_argument("--count", type=int, default=0)
    sp.add_argument("--seconds", type=float, default=None)
    sp.add_argument("--json", action="store_true")
    bus_args(sp)
    sp.set_defaults(func=cmd_echo)

    sp = sub.add_parser("list", help="show the live services")
    sp.add_argument("--timeout", type=float, default=2.0, help="seconds to listen for services")
    bus_args(sp)
    sp.set_defaults(func=cmd_list)

    sp = sub.add_parser("keys", help="list every bus key and schema")
    sp.add_argument("--markdown", action="store_true", help="print the bus reference (docs/bus.md)")
    sp.add_argument("--json-schemas", metavar="DIR", default=None,
                    help="write a JSON Schema per message schema into DIR (docs/schemas)")
    sp.add_argument("--namespace", default="tandem")
    sp.set_defaults(func=cmd_keys)

    sp = sub.add_parser("replay", help="re-publish a run's driver streams through its estimators")
    sp.add_argument("run_dir", help="recordings/<run-id>")
    sp.add_argument("--speed", type=float, default=1.0, help="pace relative to the original (2 = twice as fast)")
    sp.add_argument("--recordings", default=None, help="where the replay's run folder goes (default: beside the run)")
    sp.add_argument("--summary", action="store_true")
    sp.set_defaults(func=cmd_replay)

    sub.add_parser("plan", help="plan a scenario (tandem plan --help)", add_help=False)
    sub.add_parser("experiment", help="run a thesis experiment (tandem experiment --help)", add_help=False)
    sub.add_parser("calibrate", help="calibrate the camera's lens and mount (tandem calibrate --help)", add_help=False)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    setup_logging("tandem", logging.INFO)
    if argv[:1] == ["plan"]:
        return cmd_plan(argv[1:])
    if argv[:1] == ["experiment"]:
        from experiments.cli import main as experiment_main

        return experiment_main(argv[1:])
    if argv[:1] == ["calibrate"]:
        from calibration.cli import main as calibrate_main

        return calibrate_main(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except TandemError as exc:
        print(f"tandem: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
