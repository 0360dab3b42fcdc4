"""The launcher: one deploy file in, every service as its own OS process.

``tandem launch deploy/sim.toml`` resolves the deploy file (run id, run
folder, discovery hub endpoint, duration, scenario), writes it to
``recordings/<run-id>/config.toml``, starts ``python -m services.<name>
--deploy <that file>`` for every enabled service, prefixes their output with
``[name]``, restarts a service that exits according to its
``[services.<name>.launch]`` policy. Services start by ``stage`` (the recorder
first, then the consumers, then the drivers and the simulator), each stage
alive before the next starts, so that every message a producer sends is
received by its consumers and recorded; and on Ctrl-C, SIGTERM or the end of
``--duration`` (or, in a scenario run, when the executor reports the mission
done or failed) stops the producers first and the recorder last, kills what
does not stop within the grace period, and exits 0 (stages stop in reverse). A scenario run prints a
progress line every few seconds. Children get
``PR_SET_PDEATHSIG`` so even a SIGKILLed launcher leaves no orphan.

The launcher holds one Zenoh peer session listening on a loopback port: the
services connect to it to discover each other (gossip) and then talk peer to
peer; the launcher's session also watches their liveliness tokens. In client
mode (``[bus] mode = "client"``, a router in ``connect``; docs/deploy.md) there
is no hub: the launcher is one more client of the router, with its own
identity (``launcher``) when the deployment is secured, and checks before
anything starts that every identity it runs has its credentials. Its own
status (each service's process id, state and restarts) goes out every second
on ``service/launcher/status`` and answers a query there (``tandem list``).
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import logging
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from shared import codec
from shared.bus import Bus
from shared.config import dump_toml
from shared.errors import ConfigError
from shared.lockstep import SIM_T0_NS, Coordinator
from shared.runtime import LAUNCHER_PID_ENV, Deployment, LaunchPolicy, read_deploy

log = logging.getLogger("launcher")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def require_free_port(port: int) -> None:
    """A ConfigError in one line when the loopback ``port`` is taken (a hub cannot listen there)."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)    # as a listener does: TIME_WAIT is no obstacle
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            raise ConfigError(f"port {port} is taken (another deployment? `tandem list --port {port}` shows it); "
                              f"pass --port P to use another") from None


def new_run_id() -> str:
    return time.strftime("%Y%m%d-%H%M%S") + "-" + secrets.token_hex(2)


def validate_services(dep: Deployment) -> dict[str, LaunchPolicy]:
    """Check every service section against its config class; return launch policies."""
    policies = {}
    for name in dep.services:
        policy = dep.launch_policy(name)
        module = policy.module or f"services.{name}"
        try:
            config_module = importlib.import_module(f"{module}.config")
        except ModuleNotFoundError:
            raise ConfigError(f"{dep.path}: services.{name}: no service package {module!r}") from None
        dep.service_config(name, config_module.CONFIG)
        policies[name] = policy
    if dep.world or simulated(dep):
        # what the simulated world is: checked here so that a bad key stops the launch
        importlib.import_module("services.world.truth").load_truth(dep.world, dep.path)
    return policies


def check_scenario(path: str) -> None:
    """A ConfigError in one line for a scenario that cannot be run: a missing or wrong file, a map that does
    not load, a start where a robot would stand in an obstacle, across the border or on the other robot.
    (A start that breaks only the visibility constraints is the executor's to recover from.)"""
    from services.planner.check import configuration_problems
    from services.planner.scenario import load_scenario

    sc = load_scenario(path)
    solid = [v for v in configuration_problems(sc.world, sc.params, sc.humanoid_start, sc.karel_start)
             if v.kind in ("border", "obstacle", "overlap")]
    if solid:
        raise ConfigError(f"{path}: the start cannot be: {'; '.join(solid)}")


def simulated(dep: Deployment) -> bool:
    """Does the deployment run the simulator or a simulated driver?"""
    return "world" in dep.services or any(s.get("backend") == "sim" for s in dep.services.values())


@dataclass
class Child:
    name: str
    policy: LaunchPolicy
    argv: list[str]
    proc: subprocess.Popen | None = None
    restarts: int = 0
    exits: list[int] = field(default_factory=list)
    gave_up: bool = False
    config_error: str = ""             # the one-line error of a child that exited with code 2
    _pumping: threading.Thread | None = None

    def start(self, out_lock: threading.Lock) -> None:
        self.proc = subprocess.Popen(self.argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True,
                                     env={**os.environ, LAUNCHER_PID_ENV: str(os.getpid()),
                                          "PYTHONHASHSEED": "0"})   # a set of names iterates alike every run
        self._pumping = threading.Thread(target=self._pump, args=(self.proc, out_lock), daemon=True)
        self._pumping.start()

    def _pump(self, proc: subprocess.Popen, out_lock: threading.Lock) -> None:
        assert proc.stdout is not None
        for raw in proc.stdout:
            line = raw.decode(errors="replace")
            if "config error: " in line:
                self.config_error = line.split("config error: ", 1)[1].strip()
            with out_lock:                 # the logs on stderr: stdout has the progress lines and the report
                sys.stderr.write(f"[{self.name}] {line}")
                sys.stderr.flush()

    def drained(self, timeout_s: float) -> None:
        """Wait until an exited child's last lines are printed (and ``config_error`` read)."""
        if self._pumping is not None:
            self._pumping.join(timeout_s)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def signal(self, sig: int) -> None:
        if self.alive():
            assert self.proc is not None
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                pass


class Launcher:
    def __init__(self, deploy: str | Path, duration_s: float | None = None, scenario: str | None = None,
                 run_id: str | None = None, port: int | None = None, grace_s: float = 5.0,
                 progress_s: float = 5.0, profile: str | None = None, quiet: bool = False,
                 clock: str | None = None, speed: float | None = None):
        """``quiet``: the services log warnings and errors only, and no progress line is printed. ``clock``,
        ``speed``: replace ``[run] clock`` and ``[run] speed`` (a speed means the simulation clock)."""
        self.source = Path(deploy)
        self.profile = profile
        self.dep = Deployment.load(self.source)
        if profile is not None:
            self.dep = dataclasses.replace(self.dep, world={**self.dep.world, "profile": profile})
        if speed is not None and clock is None:
            clock = "sim"
        if clock is not None and clock not in ("wall", "sim"):
            raise ConfigError(f"--clock {clock!r}: wall or sim")
        if speed is not None and not speed >= 0:
            raise ConfigError(f"--speed {speed:g}: a factor over real time (> 0), or max")
        if clock == "wall" and speed is not None:
            raise ConfigError("--speed needs the simulation clock (--clock sim)")
        self.run_overrides = {k: v for k, v in (("clock", clock), ("speed", speed)) if v is not None}
        self.dep = dataclasses.replace(self.dep, run=dataclasses.replace(self.dep.run, **self.run_overrides))
        self.sim_clock = self.dep.run.clock == "sim"
        if self.sim_clock and not simulated(self.dep):
            raise ConfigError(f"{self.source}: [run] clock = \"sim\" needs a simulated world (services.world): "
                              f"real devices keep the wall clock")
        self.policies = validate_services(self.dep)
        run = self.dep.run
        self.duration_s = run.duration_s if duration_s is None else duration_s
        self.run_id = run_id or new_run_id()
        self.run_dir = Path(run.recordings_dir) / self.run_id
        self.client_mode = self.dep.bus.mode == "client"
        if self.client_mode and port:
            raise ConfigError(f"{self.source}: --port {port}: there is no hub in client mode (the services "
                              f"connect to {', '.join(self.dep.bus.connect)})")
        self.port = 0 if self.client_mode else port or self.dep.bus.hub_port or free_port()
        self.scenario = scenario if scenario is not None else run.scenario
        if self.scenario:
            check_scenario(self.scenario)         # a missing, wrong or impossible scenario stops the launch here
        self.grace_s, self.progress_s, self.quiet = grace_s, progress_s, quiet
        if self.dep.bus.secured:                  # a missing certificate stops the launch here, in one line
            for name in ["launcher", *(n for n, p in self.policies.items() if p.enabled and self._wanted(p))]:
                try:
                    self.dep.bus.credentials(name)
                except ConfigError as exc:
                    raise ConfigError(f"{self.source}: {exc}") from None
        self._stop = threading.Event()
        self._out_lock = threading.Lock()
        self.children: dict[str, Child] = {}
        self._stopping = False
        self.failed = ""                  # why the run stopped early: a service that kept failing
        self.clock: Coordinator | None = None      # the simulation clock's coordinator (shared.lockstep)

    def resolved(self) -> dict:
        data = read_deploy(self.source)
        if self.profile is not None:
            data.setdefault("world", {})["profile"] = self.profile
        if "world" in data or simulated(self.dep):
            # what the simulated world is, with its profile inlined (the run folder needs no profile file)
            truth = importlib.import_module("services.world.truth")
            data["world"] = truth.resolved_section(data.get("world", {}), self.source)
        run = data.setdefault("run", {})
        # the scenario by its absolute path: the run folder's tools (summary, replay) run from anywhere
        run.update(self.run_overrides)
        run.update(run_id=self.run_id, run_dir=str(self.run_dir), hub="" if self.client_mode else self.endpoint,
                   duration_s=float(self.duration_s),
                   scenario=str(Path(self.scenario).resolve()) if self.scenario else "")
        return data

    @property
    def endpoint(self) -> str:
        """Where the deployment's bus is reached: the hub, or the router(s) in client mode."""
        return ", ".join(self.dep.bus.connect) if self.client_mode else f"tcp/127.0.0.1:{self.port}"

    def _on_signal(self, signum: int, _frame: object) -> None:
        log.info("%s: stopping all services", signal.Signals(signum).name)
        self._stop.set()

    def run(self) -> int:
        """Run the deployment to its end: 0, or 1 when a service kept failing (``failed`` says which; the
        others are stopped then). A start that fails leaves no run folder behind."""
        if not self.client_mode:
            require_free_port(self.port)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        try:
            return self._run()
        except BaseException:
            if not self.children:
                shutil.rmtree(self.run_dir, ignore_errors=True)
            raise

    def _run(self) -> int:
        resolved_path = self.run_dir / "config.toml"
        resolved_path.write_text(f"# resolved deploy file of run {self.run_id} (from {self.source})\n"
                                 + dump_toml(self.resolved()))
        dep = Deployment.load(resolved_path)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        if self.client_mode:                      # one more client of the router
            hub_cfg = dep.bus
            log.info("run %s -> %s (client of %s%s)", self.run_id, self.run_dir, self.endpoint,
                     ", secured" if dep.bus.secured else "")
        else:
            hub_cfg = dataclasses.replace(dep.bus, listen=[dep.run.hub], connect=[])
            log.info("run %s -> %s (hub %s)", self.run_id, self.run_dir, dep.run.hub)
        with Bus(hub_cfg, "launcher") as hub:
            assert hub.session is not None
            status_key = hub.keys.status_of("launcher")
            status_pub = hub.publisher(status_key, "status")
            answering = hub.session.declare_queryable(status_key, lambda q: self._on_status_query(q, status_key))
            enabled = [n for n, p in self.policies.items() if p.enabled and self._wanted(p)]
            for group in self._stages(enabled):       # each stage is alive before the next starts
                for name in group:
                    policy = self.policies[name]
                    module = policy.module or f"services.{name}"
                    argv = [sys.executable, "-m", module, "--deploy", str(resolved_path)]
                    child = Child(name, policy, argv + (["--log-level", "WARNING"] if self.quiet else []))
                    self.children[name] = child
                    child.start(self._out_lock)
                self._wait_alive(hub, group, timeout_s=20.0)
            t_end = time.monotonic() + self.duration_s if self.duration_s > 0 else None
            if self.sim_clock:                        # simulated time starts once everyone is in
                self.clock = Coordinator(hub, enabled, alive=lambda n: self.children[n].alive(),
                                         speed=dep.run.speed, until_ns=None if self.duration_s <= 0 else
                                         SIM_T0_NS + int(self.duration_s * 1e9))
                self.clock.start()
                t_end = None
            mission = hub.subscribe(hub.keys.executor_status, "status", latest=True) if self.scenario else None
            progress_due, finished_at, status_due = time.monotonic(), None, time.monotonic()
            while not self._stop.is_set():
                if t_end is not None and time.monotonic() >= t_end:
                    log.info("duration of %.1f s reached", self.duration_s)
                    break
                if self.clock is not None and self.clock.finished.is_set():
                    log.info("simulated time ended at %.1f s (%s)", self.clock.sim_s,
                             "the mission ended" if finished_at is not None else "the duration")
                    break
                self._supervise()
                if self.failed:                       # a service that cannot run: the run cannot either
                    log.error("%s", self.failed)
                    break
                if time.monotonic() >= status_due:
                    status_pub.put(*self.status())
                    status_due = time.monotonic() + 1.0
                status = mission.latest() if mission is not None else None
                if status is not None and finished_at is None:
                    ended = status["state"] in ("done", "failed")
                    if not self.quiet and (ended or time.monotonic() >= progress_due):
                        self._progress(status)
                        progress_due = time.monotonic() + self.progress_s
                    if ended:
                        finished_at = time.monotonic()
                        if self.clock is not None:    # 2 s more of simulated time, then it stops: every run alike
                            self.clock.stop_at(status.stamp_ns + 2_000_000_000)
                if finished_at is not None and self.clock is None and time.monotonic() - finished_at > 2.0:
                    log.info("the mission ended: stopping")
                    break
                self._stop.wait(0.1)
            self._stopping = True
            if self.clock is not None:                # time stops first: the services' stops run at its end
                self.clock.stop()
            self._shutdown()
            answering.undeclare()
        self._write_summary()
        return 1 if self.failed else 0

    def status(self) -> tuple[dict, int]:
        """The launcher's status body and stamp: each service's process id, state and restarts."""
        services = {}
        for name, c in list(self.children.items()):
            state = "running" if c.alive() else "gave up" if c.gave_up else "exited"
            services[name] = {"pid": c.proc.pid if c.proc is not None else 0, "state": state,
                              "restarts": c.restarts, "exit_codes": list(c.exits)}
        return ({"state": "stopping" if self._stopping else "running",
                 "fields": {"pid": os.getpid(), "run_id": self.run_id, "hub": self.endpoint, "services": services}},
                self.clock.t_ns if self.clock is not None else time.time_ns())   # on the run's clock

    def _on_status_query(self, query: zenoh.Query, key: str) -> None:
        body, stamp_ns = self.status()
        with query:
            query.reply(key, codec.encode("status", body, stamp_ns))

    def _progress(self, status) -> None:
        """The whole mission's progress: the humanoid's walk and the nominal time left to the goal, the ETA."""
        f = status["fields"] if isinstance(status["fields"], dict) else {}
        line = f"[progress] {status['state']}: t = {float(f.get('time_s') or 0.0):.0f} s"
        if f.get("walk_left_m") is not None:
            line += (f", {float(f['walk_left_m']):.2f} m of walking and ~{float(f['time_left_s']):.0f} s of moves "
                     f"left (ETA t = {float(f['eta_s']):.0f} s)")
        line += f", {f.get('replans', 0)} re-plans"
        if f.get("reason"):
            line += f" ({f['reason']})"
        with self._out_lock:
            sys.stdout.write(line + "\n")
            sys.stdout.flush()

    def _wanted(self, policy: LaunchPolicy) -> bool:
        return policy.when == "always" or (policy.when == "scenario") == bool(self.scenario)

    def _wait_alive(self, hub: Bus, names: list[str], timeout_s: float) -> None:
        assert hub.session is not None
        deadline = time.monotonic() + timeout_s
        while names and time.monotonic() < deadline and not self._stop.is_set():
            replies = hub.session.liveliness().get(hub.keys.alive_all, timeout=0.5)
            alive = {str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None}
            if set(names) <= alive:
                time.sleep(0.5)        # tokens come with the session: let the subscriptions follow
                return
            if any(not self.children[n].alive() for n in names):
                return
            time.sleep(0.05)
        if names and not self._stop.is_set():
            log.warning("%s not alive after %.0f s; going on", ", ".join(names), timeout_s)

    def _supervise(self) -> None:
        for child in self.children.values():
            if child.alive() or child.gave_up or child.proc is None:
                continue
            rc = child.proc.returncode
            child.exits.append(rc)
            p = child.policy
            wanted = p.restart == "always" or (p.restart == "on-failure" and rc != 0)
            if rc == 2:                           # a config error: a restart would only fail the same way
                child.gave_up = True
                child.drained(timeout_s=1.0)
                self.failed = self.failed or (f"{child.name}: {child.config_error or 'config error (exit code 2)'}"
                                              f" (not restarted: the deployment stopped)")
            elif not wanted:
                log.info("%s exited with %s; policy %s: not restarting", child.name, rc, p.restart)
                child.gave_up = True
            elif child.restarts >= p.max_restarts:
                log.error("%s exited with %s; gave up after %d restarts", child.name, rc, child.restarts)
                child.gave_up = True
                self.failed = self.failed or (f"{child.name} failed {child.restarts + 1} times (last exit code {rc}; "
                                              f"its log is above): the deployment stopped")
            else:
                child.restarts += 1
                log.warning("%s exited with %s; restart %d/%d", child.name, rc, child.restarts, p.max_restarts)
                time.sleep(p.restart_delay_s)
                child.start(self._out_lock)

    def _stop_group(self, children: list[Child]) -> None:
        for c in children:
            c.signal(signal.SIGINT)
        deadline = time.monotonic() + self.grace_s
        while any(c.alive() for c in children) and time.monotonic() < deadline:
            time.sleep(0.05)
        for c in children:
            if c.alive():
                log.warning("%s did not stop within %.1f s: killing it", c.name, self.grace_s)
                c.signal(signal.SIGKILL)
                assert c.proc is not None
                c.proc.wait()

    def _stages(self, names: list[str]) -> list[list[str]]:
        stages = sorted({self.policies[n].stage for n in names})
        return [[n for n in names if self.policies[n].stage == st] for st in stages]

    def _shutdown(self) -> None:
        for group in reversed(self._stages(list(self.children))):   # producers first, the recorder last
            self._stop_group([self.children[n] for n in group])
        for c in self.children.values():
            if c.proc is not None and not c.gave_up:
                c.exits.append(c.proc.returncode)

    def _write_summary(self) -> None:
        summary: dict = {"run_id": self.run_id, "clock": "sim" if self.sim_clock else "wall"}
        if self.clock is not None:
            summary.update(sim_s=round(self.clock.sim_s, 3), sim_wall_s=round(self.clock.wall_s, 3),
                           speed_factor=round(self.clock.speed_factor, 3), sim_rounds=self.clock.round,
                           sim_pacing_s={n: round(v, 2) for n, v in self.clock.pacing.most_common()})
        summary["services"] = {
            n: {"restarts": c.restarts, "exit_codes": c.exits, "gave_up": c.gave_up} for n, c in self.children.items()}
        (self.run_dir / "launcher.json").write_text(json.dumps(summary, indent=2))
