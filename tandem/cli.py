"""tandem: launch the robots, look at the bus, swap a driver, plan, replay, run the experiments, calibrate.

A thin parser: the live tools (echo, list, hz, bw, info) are :mod:`tandem.introspect`.
This module is the command line's own output, so it prints.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path

from shared.cliparse import Parser, speed_arg
from shared.errors import TandemError
from shared.json_schema import write_schemas
from shared.keys import KEYS
from shared.runtime import setup_logging
from tandem.busdoc import keys_markdown


def cmd_launch(args: argparse.Namespace) -> int:
    from tandem.launcher import Launcher

    if args.quiet:
        logging.getLogger().setLevel(logging.WARNING)
    launcher = Launcher(args.deploy, duration_s=args.duration, scenario=args.scenario, run_id=args.run_id,
                        profile=args.profile, port=args.port, quiet=args.quiet, clock=args.clock, speed=args.speed)
    rc = launcher.run()
    recorder = launcher.children.get("recorder")
    if recorder is not None and any(code != 0 for code in recorder.exits) and launcher.run_dir.exists():
        repair_run(launcher.run_dir)               # a recorder died mid-run: its segment has no closing records
    report_run(launcher.run_dir, args.summary)
    if launcher.failed:
        print(f"tandem: {launcher.failed}", file=sys.stderr)
    return rc


def repair_run(run_dir: Path) -> None:
    """`tandem recover` on a run whose recorder died, once every service has stopped (nothing writes to it)."""
    from tandem.recover import recover

    try:
        for line in recover(run_dir):
            print(f"recovered: {line}", flush=True)
    except (TandemError, OSError, ValueError) as exc:
        print(f"not recovered: {exc}", file=sys.stderr)


def report_run(run_dir: Path, show_summary: bool) -> None:
    """Write the run's summary.json (always), print it when asked, then where the run is and how to view it."""
    from tandem.summary import format_summary, summarize, where_lines

    try:
        summary = summarize(run_dir)
        if show_summary:
            print(format_summary(summary, Path(run_dir)))
    except (TandemError, OSError, ValueError) as exc:     # a run without a bus log (no recorder), or a cut one
        print(f"no summary: {exc}", file=sys.stderr)
    print("\n".join(where_lines(run_dir)), flush=True)


def cmd_keys(args: argparse.Namespace) -> int:
    if args.json_schemas:
        for path in write_schemas(args.json_schemas):
            print(path)
        return 0
    if args.markdown:
        print(keys_markdown(args.namespace))
        return 0
    rows = [("name", "key", "schema", "meaning")]
    rows += [(name, f"{args.namespace}/{path}", schema, doc) for name, (path, schema, doc) in KEYS.items()]
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    print("\n".join("  ".join(c.ljust(w) for c, w in zip(r[:3], widths)) + "  " + r[3] for r in rows))
    print(f"\nany tool takes a name, a key with or without the namespace ({args.namespace}/), or a key expression "
          f"with * or **; liveliness tokens: {args.namespace}/alive/<service>")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from tandem.replay import replay

    out = replay(args.run_dir, speed=args.speed, recordings=args.recordings, port=args.port)
    report_run(Path(out), args.summary)
    return 0


def cmd_diff(args: argparse.Namespace) -> int:
    from shared.compare import run_differences

    for run in (args.run_a, args.run_b):
        if not (Path(run) / "bus.mcap").exists():
            raise TandemError(f"{run}: not a run folder (no bus.mcap)")
    diffs = run_differences(args.run_a, args.run_b)
    for key, how in diffs.items():
        print(f"{key}: {how}")
    print(f"{len(diffs)} key(s) differ" if diffs else "the same run: every recorded message is the same "
          "(the wall-clock ones aside, docs/clock.md §3)")
    return 1 if diffs else 0


def cmd_router(args: argparse.Namespace) -> int:
    from tandem.router import run_router

    setup_logging("router", logging.INFO)
    return run_router(args.config, credentials=args.credentials, listen=args.listen or None)


def cmd_certs(args: argparse.Namespace) -> int:
    from tandem.certs import make_certs

    report = make_certs(args.out, args.router_host)
    if report.written:
        print(f"wrote {len(report.written)} files in {args.out}: {' '.join(report.written)}")
    if report.kept:
        print(f"kept {len(report.kept)} files in {args.out}, already there and valid")
    return 0


def cmd_doctor(args: argparse.Namespace) -> int:
    from tandem.doctor import main as doctor_main

    return doctor_main(args)


def cmd_teleop(args: argparse.Namespace) -> int:
    from tandem.teleop import main as teleop_main

    return teleop_main(args)


def positive(text: str) -> float:
    """A positive finite number (seconds, a rate), else the option's one-line error."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a positive number, not {text!r}")
    return value


def cmd_plan(args: list[str]) -> int:
    from tandem.plan import main as plan_main

    return plan_main(args)


def build_parser() -> argparse.ArgumentParser:
    from tandem import introspect, swap

    p = Parser(prog="tandem", description=__doc__.splitlines()[0],
                                epilog="live tools exit 0 when done, 1 when nothing is running, 2 on a user error "
                                       "(unknown key, bad file), 3 when nothing was published in the window")
    sub = p.add_subparsers(dest="command", required=True)

    def live_args(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--deploy", default="deploy/sim.toml", help="deploy file (namespace, hub port)")
        sp.add_argument("--port", type=int, default=None,
                        help="hub port of the deployment (default: the deploy file's bus.hub_port)")
        sp.add_argument("--connect", default="", help="endpoint to connect to instead of the hub on loopback")

    sp = sub.add_parser("launch", help="start every service of a deploy file")
    sp.add_argument("deploy", help="deploy file (TOML)")
    sp.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    sp.add_argument("--scenario", default=None, help="scenario file for the planner and executor")
    sp.add_argument("--run-id", default=None, help="name of the run folder (default: date, time and a random tag)")
    sp.add_argument("--port", type=int, default=None, help="loopback port of the hub (default: bus.hub_port)")
    sp.add_argument("--summary", action="store_true", help="print the run summary at the end (summary.json is always written)")
    sp.add_argument("--quiet", action="store_true", help="only warnings, errors and the final report; no progress lines")
    sp.add_argument("--profile", default=None,
                    help="the simulated world's profile (ideal, realistic, or a profile file); default: [world] profile")
    sp.add_argument("--clock", choices=("wall", "sim"), default=None,
                    help="wall: the host's clock; sim: simulated time, every process in lockstep, deterministic "
                         "(default: [run] clock)")
    sp.add_argument("--speed", type=speed_arg, default=None, metavar="X|max",
                    help="simulated seconds per real second at most, or max (means --clock sim)")
    sp.set_defaults(func=cmd_launch)

    sp = sub.add_parser("echo", help="print decoded messages of a key live")
    sp.add_argument("key", help="a name (karel_pose), a key with or without the namespace, or an expression (karel/**)")
    sp.add_argument("--count", type=int, default=0, help="stop after N messages (default: no limit)")
    sp.add_argument("--seconds", type=float, default=None, help="stop after S seconds (default: Ctrl-C)")
    sp.add_argument("--wait", type=float, default=5.0, help="give up after S seconds without a message (exit 3)")
    sp.add_argument("--json", action="store_true", help="one JSON object a line")
    live_args(sp)
    sp.set_defaults(func=introspect.echo)

    sp = sub.add_parser("list", help="show each live service: state, pid, restarts, overruns, drops")
    sp.add_argument("--timeout", type=float, default=0.8, help="seconds at most to wait for the services' answers")
    live_args(sp)
    sp.set_defaults(func=introspect.list_services)

    for name, fn, what in (("hz", introspect.hz, "rate of keys in Hz, with the mean, min, max and std of the period"),
                           ("bw", introspect.bw, "bytes per second of keys, with the mean, min and max message size")):
        sp = sub.add_parser(name, help=what)
        sp.add_argument("keys", nargs="+", metavar="KEY", help="names, keys or key expressions")
        sp.add_argument("--seconds", type=float, default=3.0, help="how long to listen")
        live_args(sp)
        sp.set_defaults(func=fn)

    sp = sub.add_parser("info", help="a key's schema, meaning, publishers, subscribers and rate")
    sp.add_argument("key", help="a name, a key or a key expression")
    sp.add_argument("--seconds", type=float, default=2.0, help="how long to measure the rate")
    live_args(sp)
    sp.set_defaults(func=introspect.info)

    sp = sub.add_parser("swap", help="run one driver of a running deployment on another backend, the rest running on")
    sp.add_argument("service", help="the driver: camera, wheels or ir")
    sp.add_argument("--backend", required=True, help="the backend to run: sim, hardware or replay")
    sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a setting of the driver's section to change with it, e.g. hardware.port=/dev/ttyACM1 or "
                         "replay.recording=recordings/RUN (repeatable)")
    sp.add_argument("--timeout", type=float, default=swap.TIMEOUT_S,
                    help="seconds to wait for the launcher's answer (the old process's stop and the new one's start)")
    live_args(sp)
    sp.set_defaults(func=swap.main)

    sp = sub.add_parser("doctor", help="check a hardware deployment before a mission: devices, camera, "
                                       "calibration, floor lines, clocks")
    sp.add_argument("deploy", help="deploy file (TOML), e.g. deploy/hardware.toml")
    sp.add_argument("--timeout", type=positive, default=5.0, help="seconds each check may take at most")
    sp.add_argument("--json", action="store_true", help="the rows as one JSON object")
    sp.add_argument("--port", type=int, default=None,
                    help="hub port of a running deployment (default: the deploy file's bus.hub_port)")
    sp.add_argument("--connect", default="", help="endpoint to connect to instead of the hub on loopback")
    sp.set_defaults(func=cmd_doctor)

    sp = sub.add_parser("teleop", help="drive Karel and the humanoid from the keyboard (the teleop command keys)")
    sp.add_argument("deploy", nargs="?", default="deploy/sim.toml", help="deploy file (namespace, hub port)")
    sp.add_argument("--port", type=int, default=None,
                    help="hub port of the deployment (default: the deploy file's bus.hub_port)")
    sp.add_argument("--connect", default="", help="endpoint to connect to instead of the hub on loopback")
    sp.add_argument("--rate", type=positive, default=10.0,
                    help="commands a second while a robot is driven (its driver drops a source after 0.45 s)")
    sp.set_defaults(func=cmd_teleop)

    sp = sub.add_parser("keys", help="list every bus key: name, key, schema, meaning")
    sp.add_argument("--markdown", action="store_true", help="the bus reference as Markdown (docs/bus.md)")
    sp.add_argument("--json-schemas", metavar="DIR", default=None,
                    help="write a JSON Schema per message schema into DIR (docs/schemas)")
    sp.add_argument("--namespace", default="tandem", help="namespace the keys are shown under")
    sp.set_defaults(func=cmd_keys)

    sp = sub.add_parser("replay", help="re-publish a run's driver streams through its estimators")
    sp.add_argument("run_dir", help="recordings/<run-id>")
    sp.add_argument("--speed", type=float, default=1.0, help="pace relative to the original (2 = twice as fast)")
    sp.add_argument("--recordings", default=None, help="where the replay's run folder goes (default: beside the run)")
    sp.add_argument("--port", type=int, default=None,
                    help="hub port of the replay (default: the run's bus.hub_port; 0: any free port)")
    sp.add_argument("--summary", action="store_true", help="print the run summary at the end")
    sp.set_defaults(func=cmd_replay)

    sp = sub.add_parser("diff", help="are two runs the same run? every key whose recorded messages differ (exit 1)")
    sp.add_argument("run_a", help="recordings/<run-id>")
    sp.add_argument("run_b", help="recordings/<run-id>")
    sp.set_defaults(func=cmd_diff)

    sp = sub.add_parser("router", help="a Zenoh router for a client-mode (secured) deployment, until Ctrl-C")
    sp.add_argument("config", help="the router's Zenoh config (JSON5), e.g. deploy/multihost/router.json5")
    sp.add_argument("--credentials", default=None, metavar="DIR",
                    help="take the CA, router certificate, key and users.txt from this tandem certs folder")
    sp.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                    help="listen here instead of the config's endpoints, e.g. tls/127.0.0.1:7448 (repeatable)")
    sp.set_defaults(func=cmd_router)

    sp = sub.add_parser("certs", help="make the CA, certificates and passwords of a secured deployment")
    sp.add_argument("--out", required=True, metavar="DIR",
                    help="folder of the credentials (created; files already there and valid are kept)")
    sp.add_argument("--router-host", action="append", default=[], metavar="HOST",
                    help="another name or address of the router host for its certificate (repeatable)")
    sp.set_defaults(func=cmd_certs)

    sub.add_parser("plan", help="plan a scenario offline: status, cost, both robots' steps, a plot", add_help=False)
    sub.add_parser("experiment", help="the thesis's experiments in simulation: figures, metrics, the NEES table",
                   add_help=False)
    sub.add_parser("calibrate", help="the camera's lens (intrinsics) and its mount on Karel (floor)", add_help=False)
    sub.add_parser("recover", help="repair the files a killed recorder left unfinished (bus log, Rerun recording)",
                   add_help=False)
    sub.add_parser("trials", help="N seeded missions of a scenario, each the whole deployment: the success rate",
                   add_help=False)
    sub.add_parser("marker", help="the rhombus marker to print at its exact size, and the floor-grid tape layout",
                   add_help=False)
    return p


def main(argv: list[str] | None = None) -> int:
    """Exit codes: 0 done; 1 nothing running (live tools); 2 a user error, in one line on stderr; 3 nothing
    published in the window (live tools); 130 Ctrl-C."""
    argv = sys.argv[1:] if argv is None else argv
    setup_logging("tandem", logging.INFO)
    try:
        if argv[:1] == ["plan"]:
            return cmd_plan(argv[1:])
        if argv[:1] == ["experiment"]:
            from experiments.cli import main as experiment_main

            return experiment_main(argv[1:])
        if argv[:1] == ["recover"]:
            from tandem.recover import main as recover_main

            return recover_main(argv[1:])
        if argv[:1] == ["trials"]:
            from tandem.trials import main as trials_main

            return trials_main(argv[1:])
        if argv[:1] == ["marker"]:
            from tandem.marker import main as marker_main

            return marker_main(argv[1:])
        if argv[:1] == ["calibrate"]:
            from calibration.cli import main as calibrate_main

            return calibrate_main(argv[1:])
        args = build_parser().parse_args(argv)
        return args.func(args)
    except TandemError as exc:
        from tandem.introspect import fail

        return fail(exc)
    except OSError as exc:           # a folder that cannot be written, a file that cannot be read
        print(f"tandem: {exc.strerror or exc}: {exc.filename}" if exc.filename else f"tandem: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
