"""tandem trials SCENARIO --seeds N --out DIR: N seeded missions, each the real multi-process deployment.

Each trial is ``tandem launch DEPLOY --scenario SCENARIO --profile P --speed
X`` with ``[run] seed`` set (its own hub port on loopback, its run folder
under ``DIR/runs/``), until the executor reports the mission done or failed
or ``--max-seconds`` of simulated time pass; its summary (tandem/summary.py)
scores it. By default the trials run on the simulation clock as fast as the
deployment allows (``--speed max``; docs/clock.md), so a trial run again from
its seed is the same run; ``--clock wall`` runs them in real time instead. A trial
**succeeds** when the executor reports the goal reached, the humanoid's true
final position is within ``--goal-radius-m`` of the goal, and the visibility
constraints held on the true poses for at least ``--visibility`` of the
mission. Writes ``DIR/trials.md`` and ``DIR/trials.json`` (the names are
stable, docs/trials.md) and, with matplotlib installed, the final-error
histogram, the times to the goal and a map of every trial's humanoid path.
Prints a line per finished trial and the success rate with its 95 % (Wilson)
confidence interval. ``--record failures`` keeps only the failed trials' run
folders (``all``: every one; ``none``: none), so a failure can be watched
(``tandem replay``, the Rerun recording) and re-run from its seed.

Ctrl-C (or SIGTERM) stops every running trial's processes (the launcher stops its
services) and keeps the finished trials' results. ``--resume`` goes on from them:
the same call on the same ``DIR`` runs only the seeds ``DIR`` lacks, then
tallies all of them (``DIR/paths.json`` keeps the humanoid paths of the figures).

This module is the command line's own output, so it prints.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from argparse import ArgumentTypeError
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from shared.cliparse import Parser, speed_arg
from shared.config import dump_toml, read_toml
from shared.errors import ConfigError, UsageError

ROOT = Path(__file__).resolve().parents[1]
#: cores a trial needs: in real time a simulated deployment keeps about 1.2 busy (bench/bench_pipeline.py); on
#: the simulation clock its rounds run one after the other, each as long as its slowest service, so it keeps
#: about one busy, however fast it may go
CORES_PER_DEPLOYMENT = {"wall": 2, "sim": 1}
RECORD = ("failures", "all", "none")
STOP_GRACE_S = 30.0          # a launcher stops its services within this after SIGINT, or is killed


def build_parser() -> Parser:
    p = Parser(prog="tandem trials", description=__doc__.splitlines()[0])
    p.add_argument("scenario", help="a scenario file, or the name of one in deploy/scenarios (scenario1)")
    p.add_argument("--seeds", type=int, required=True, help="how many seeded trials")
    p.add_argument("--seed-start", type=int, default=1, help="the first seed (then +1 per trial)")
    p.add_argument("--profile", default="realistic", help="the world's profile: ideal, realistic or a profile file")
    p.add_argument("--deploy", default="deploy/sim.toml", help="the deploy file every trial launches")
    p.add_argument("--jobs", type=int, default=1, help="trials at once (on the simulation clock each keeps about one core busy, in real time two)")
    p.add_argument("--record", choices=RECORD, default="failures", help="whose run folders to keep")
    p.add_argument("--out", required=True, help="a new or empty folder for the results")
    p.add_argument("--resume", action="store_true",
                   help="DIR holds these trials' results so far (stopped, or fewer seeds): run only the seeds "
                        "it lacks, then tally them all")
    p.add_argument("--max-seconds", type=float, default=900.0, help="a trial that runs longer is stopped: failed")
    p.add_argument("--goal-radius-m", type=float, default=0.10,
                   help="the humanoid's true final position must be this close to the goal")
    p.add_argument("--visibility", type=float, default=0.95,
                   help="the least share of the mission with the visibility constraints held on the true poses")
    p.add_argument("--base-port", type=int, default=7600, help="trial i uses hub port base + i on loopback")
    p.add_argument("--clock", choices=("sim", "wall"), default="sim",
                   help="sim: simulated time, deterministic (default); wall: real time")
    p.add_argument("--speed", default="max", help="with the sim clock: a factor over real time, or max")
    return p


def resolve_scenario(name: str) -> Path:
    for path in (Path(name), ROOT / "deploy" / "scenarios" / f"{name}.toml", ROOT / name):
        if path.is_file():
            return path.resolve()
    known = ", ".join(sorted(p.stem for p in (ROOT / "deploy" / "scenarios").glob("*.toml")))
    raise ConfigError(f"unknown scenario {name!r}: not a file, nor one of deploy/scenarios ({known})")


def check(args) -> tuple[Path, Path]:
    """Every misuse as one line, before anything starts; the scenario's and the deploy file's paths."""
    from services.planner.scenario import load_scenario
    from services.world.truth import load_truth

    if args.seeds < 1:
        raise UsageError(f"--seeds {args.seeds}: at least one trial")
    per = CORES_PER_DEPLOYMENT[args.clock]
    most = max(1, (os.cpu_count() or 1) // per)
    if not 1 <= args.jobs <= most:
        raise UsageError(f"--jobs {args.jobs}: this machine has {os.cpu_count()} cores and a deployment on the "
                         f"{args.clock} clock needs about {per}: at most {most}")
    if not 0.0 <= args.visibility <= 1.0:
        raise UsageError(f"--visibility {args.visibility}: a share, 0 to 1")
    if args.clock == "sim":
        try:
            speed_arg(args.speed)
        except ArgumentTypeError as exc:
            raise UsageError(f"--speed {exc}") from None
    out = Path(args.out)
    if not getattr(args, "resume", False) and out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UsageError(f"--out {out}: exists and is not an empty folder (the results of another run? "
                         f"--resume goes on from them)")
    scenario = resolve_scenario(args.scenario)
    load_scenario(scenario)                                     # a malformed scenario stops here
    deploy = Path(args.deploy) if Path(args.deploy).is_file() else ROOT / args.deploy
    if not deploy.is_file():
        raise ConfigError(f"--deploy {args.deploy}: no such file")
    load_truth({**read_toml(deploy).get("world", {}), "profile": args.profile}, deploy)   # an unknown profile
    if getattr(args, "resume", False):
        earlier(args, scenario, deploy)                          # results of other trials stop here
    return scenario, deploy


#: what must be the same for trials to be tallied together (``--resume``)
SAME_CALL = ("scenario", "profile", "deploy", "goal_radius_m", "visibility_min", "clock", "speed")


def earlier(args, scenario: Path, deploy: Path) -> tuple[list[dict], float]:
    """The finished trials ``--out`` holds (``--resume``), with their humanoid paths, and the wall seconds they
    took, when they are trials of this call; else one line of what differs."""
    out = Path(args.out)
    try:
        report = json.loads((out / "trials.json").read_text())
        rows = report["trials"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"--resume: {out / 'trials.json'} cannot be read ({exc})") from None
    now = call_settings(args, scenario, deploy)
    for name in SAME_CALL:
        if report.get(name) != now[name]:
            raise UsageError(f"--resume: {out} holds trials with {name} {report.get(name)!r}, not {now[name]!r}")
    wanted = range(args.seed_start, args.seed_start + args.seeds)
    outside = sorted(r["seed"] for r in rows if r["seed"] not in wanted)
    if outside:
        raise UsageError(f"--resume: {out} holds seeds {outside} outside {wanted.start}–{wanted.stop - 1}")
    try:
        paths = json.loads((out / "paths.json").read_text())
    except (OSError, ValueError):
        paths = {}                                               # the figures then lack those trials' paths
    return ([{**r, "humanoid_path": paths.get(str(r["seed"]), [])} for r in rows],
            float(report.get("wall_s") or 0.0))


def call_settings(args, scenario: Path, deploy: Path) -> dict:
    """The call's settings as the results name them (``SAME_CALL`` among them)."""
    return {"scenario": scenario.stem, "scenario_file": shown(scenario), "profile": args.profile,
            "deploy": shown(deploy.resolve()), "seeds": args.seeds, "seed_start": args.seed_start, "jobs": args.jobs,
            "goal_radius_m": args.goal_radius_m, "visibility_min": args.visibility, "clock": args.clock,
            "speed": args.speed if args.clock == "sim" else "real time"}


class Trials:
    """The trials of one ``tandem trials`` call: runs them, tallies them, stops them on Ctrl-C."""

    def __init__(self, args, scenario: Path, deploy: Path):
        self.args, self.scenario, self.deploy = args, scenario, deploy
        self.speed: str | None = args.speed if args.clock == "sim" else None
        self.out = Path(args.out)
        # --resume: the earlier calls' trials, and their wall time (the speed factor counts all of it)
        self.rows, self.wall_before = earlier(args, scenario, deploy) if getattr(args, "resume", False) else ([], 0.0)
        self.commit = code_version()
        self.running: dict[int, subprocess.Popen] = {}
        self.stopping = False
        self._lock = threading.Lock()

    def run(self) -> int:
        done = {r["seed"] for r in self.rows}
        seeds = [s for s in range(self.args.seed_start, self.args.seed_start + self.args.seeds) if s not in done]
        if done:
            print(f"{self.out} holds {len(done)} of these {self.args.seeds} trials: running the other "
                  f"{len(seeds)}", flush=True)
            others = sorted({str(r.get("commit")) for r in self.rows} - {str(self.commit)})
            if others:
                same = all(same_code(c, self.commit) for c in others)
                print(f"note: those ran commit {', '.join(others)}, these run {self.commit}: "
                      f"{'the same code' if same else 'the code differs'}", flush=True)
        for sig in (signal.SIGINT, signal.SIGTERM):    # Ctrl-C or a kill stops the trials, keeping what finished,
            signal.signal(sig, _interrupt)             # even when a background start left SIGINT ignored
        (self.out / "runs").mkdir(parents=True, exist_ok=True)
        t0 = time.monotonic()
        print(f"{len(seeds)} trials of {self.scenario.stem} on the {self.args.profile} world, "
              f"{self.args.jobs} at a time; results in {self.out}", flush=True)
        pool = ThreadPoolExecutor(max_workers=self.args.jobs)
        try:
            for fut in [pool.submit(self.one, i, seed) for i, seed in enumerate(seeds)]:
                while not fut.done():                 # the main thread waits where Ctrl-C can reach it
                    time.sleep(0.2)
                fut.result()
        except KeyboardInterrupt:
            self.stop_all()
            print(f"stopped: {len(self.rows) - len(done)} of {len(seeds)} trials finished; their results are kept",
                  flush=True)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)      # the trials not started yet never start
        self.rows.sort(key=lambda r: r["seed"])
        report = write_results(self.out, self.rows, self.meta(self.wall_before + time.monotonic() - t0))
        print(report["line"], flush=True)
        return 130 if self.stopping else 0

    def meta(self, wall_s: float) -> dict:
        return {**call_settings(self.args, self.scenario, self.deploy), "wall_s": wall_s}

    def one(self, index: int, seed: int) -> None:
        if self.stopping:
            return
        run_id = f"{self.scenario.stem}-{self.args.profile}-s{seed}"
        runs = self.out / "runs"

        def started(proc: subprocess.Popen) -> None:
            with self._lock:
                self.running[index] = proc
                late = self.stopping                   # Ctrl-C came while this one was being launched
            if late:                                   # it may not heed SIGINT yet (or ever: started ignored)
                _interrupt_group(proc)
                timer = threading.Timer(STOP_GRACE_S, _kill_group, (proc,))
                timer.daemon = True
                timer.start()

        try:
            wall_s = launch(self.deploy, self.scenario, self.args.profile, seed, self.args.base_port + index, runs,
                            run_id, self.args.max_seconds, started, self.speed)
        finally:
            with self._lock:
                self.running.pop(index, None)
        if self.stopping:
            return                                     # a trial cut short is no result
        row = score(runs / run_id, seed, wall_s, self.args)
        kept = self.args.record == "all" or (self.args.record == "failures" and not row["success"])
        if not kept:
            shutil.rmtree(runs / run_id, ignore_errors=True)
        row["run"] = str((runs / run_id).relative_to(self.out)) if kept else None    # DIR's own: it may move
        row["commit"] = self.commit
        with self._lock:
            self.rows.append(row)
            ok = sum(r["success"] for r in self.rows)
            print(f"trial {len(self.rows)}/{self.args.seeds} seed {seed}: {describe(row)}; "
                  f"{ok} of {len(self.rows)} succeeded so far", flush=True)

    def stop_all(self) -> None:
        """SIGINT to every running launcher (it stops its services), then wait for them."""
        with self._lock:
            self.stopping = True
            procs = list(self.running.values())
        for proc in procs:
            _interrupt_group(proc)
        for proc in procs:
            try:
                proc.wait(STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                _kill_group(proc)


#: the files whose changes change what a trial does
CODE_PATHS = ("services", "shared", "tandem", "deploy", "pyproject.toml")


def _git(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True, timeout=30)


def code_version() -> str | None:
    """The commit the trials run (``+changes`` when its code has changes not committed), or None outside git."""
    try:
        head = _git("rev-parse", "--short=7", "HEAD")
        if head.returncode != 0:
            return None
        changed = _git("status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHS).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("+changes" if changed else "")


def same_code(a: str | None, b: str | None) -> bool:
    """Whether two commits of :func:`code_version` hold the same code (neither with changes not committed)."""
    if not a or not b or a == "None" or "+" in a + b:
        return False
    try:
        diff = _git("diff", "--quiet", a, b, "--", *CODE_PATHS)
    except (OSError, subprocess.SubprocessError):
        return False
    return diff.returncode == 0


def _interrupt_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGINT)
    except ProcessLookupError:
        pass


def _kill_group(proc: subprocess.Popen) -> None:
    """SIGKILL to a launcher's group that has not stopped by now."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def launch(deploy: Path, scenario: Path, profile: str, seed: int, port: int, runs: Path, run_id: str,
           max_seconds: float, started=None, speed: str | None = None) -> float:
    """One mission: ``tandem launch`` of ``deploy`` with ``[run] seed``, its run folder ``runs/run_id`` and its
    output in ``runs/run_id.log``, until it ends; its wall time. ``started(proc)`` gets the launcher's process;
    ``speed`` (a factor or ``max``): on the simulation clock, else on the deploy file's."""
    data = read_toml(deploy)
    data.setdefault("run", {})["seed"] = seed
    data["run"]["recordings_dir"] = str(runs.resolve())
    runs.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:     # no relative paths in it
        fh.write(dump_toml(data))
        config = Path(fh.name)
    t0 = time.monotonic()
    try:
        with (runs / f"{run_id}.log").open("w") as log:
            proc = subprocess.Popen(
                [sys.executable, "-m", "tandem", "launch", str(config), "--scenario", str(scenario), "--profile",
                 profile, "--duration", str(max_seconds), "--run-id", run_id, "--port", str(port), "--quiet",
                 *(["--speed", speed] if speed is not None else ["--clock", "wall"])],
                cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
            if started is not None:
                started(proc)
            proc.wait()
    finally:
        config.unlink(missing_ok=True)
    return time.monotonic() - t0


def score(run_dir: Path, seed: int, wall_s: float, args) -> dict:
    """One trial's row (docs/trials.md) from its run's summary: the summary.json its launcher wrote, or, when
    there is none (a launcher that died), the summary made again from the run's bus log."""
    from tandem.summary import summarize

    try:
        written = run_dir / "summary.json"
        s = json.loads(written.read_text()) if written.exists() else summarize(run_dir)
    except (OSError, ValueError, ConfigError) as exc:
        s = {"error": str(exc)}
    sc = s.get("scenario", {})
    done, miss = sc.get("state") == "done", sc.get("final_position_error_m")
    reached = done and miss is not None and miss <= args.goal_radius_m
    vis = sc.get("visibility_held_fraction")
    row = {"seed": seed, "goal_reached": reached, "time_to_goal_s": sc.get("time_to_goal_s") if reached else None,
           "sim_duration_s": s.get("truth_humanoid_duration_s"), "wall_s": wall_s,
           "final_error_m": miss, "final_heading_error_deg": sc.get("final_heading_error_deg"),
           "visibility_held": vis, "marker_detected": sc.get("marker_detected_fraction"),
           "replans": sc.get("replans"), "restarts": sum((s.get("restarts") or {}).values()),
           "time_over_nominal": sc.get("time_over_nominal"),
           "humanoid_path": sc.get("humanoid_path", [])}
    row["success"] = bool(reached and vis is not None and vis >= args.visibility)
    row["failure_reason"] = "" if row["success"] else failure_reason(s, sc, reached, miss, vis, args)
    return row


def failure_reason(s: dict, sc: dict, reached: bool, miss, vis, args) -> str:
    if "error" in s:
        return f"no summary: {s['error']}"
    if not sc:
        return "no scenario in the run"
    state = sc.get("state")
    if state in (None, "idle", "running", "replanning"):
        return f"not done after {args.max_seconds:.0f} s (executor {state or 'silent'})"
    if state != "done":
        return f"{state}: {sc.get('reason', '')}".rstrip(": ")
    if not reached:
        return f"done, but the humanoid truly stands {miss:.2f} m from the goal"
    broken = sc.get("visibility_broken") or {}
    worst = max(broken, key=broken.get) if broken else "?"
    return f"visibility held {100 * (vis or 0):.1f} % of the mission (< {100 * args.visibility:.0f} %; mostly {worst})"


def describe(row: dict) -> str:
    if row["success"]:
        return (f"goal in {row['time_to_goal_s']:.0f} s, {100 * row['visibility_held']:.1f} % visibility, "
                f"{row['replans']} re-plans")
    return f"FAILED: {row['failure_reason']}"


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a success rate k/n (95 % for the default z)."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def write_results(out: Path, rows: list[dict], meta: dict) -> dict:
    """trials.json, trials.md and the figures; the report's dict (with its one-line ``line``)."""
    n, k = len(rows), sum(r["success"] for r in rows)
    lo, hi = wilson(k, n)
    sim = sum(r["sim_duration_s"] or 0.0 for r in rows)
    report = {**meta, "trials_run": n, "successes": k, "success_rate": k / n if n else None,
              "success_rate_ci95": [lo, hi],
              "speed_factor": sim / meta["wall_s"] if meta["wall_s"] > 0 else None,
              "trials": [{key: v for key, v in r.items() if key != "humanoid_path"} for r in rows]}
    report["line"] = (f"{meta['scenario']} on the {meta['profile']} world: {k} of {n} trials succeeded"
                      + (f" ({100 * k / n:.0f} %, 95 % CI {100 * lo:.0f}–{100 * hi:.0f} %)" if n else "")
                      + f"; {sim:.0f} s simulated in {meta['wall_s']:.0f} s")
    (out / "trials.json").write_text(json.dumps(report, indent=2))
    (out / "paths.json").write_text(json.dumps({str(r["seed"]): r.get("humanoid_path") or [] for r in rows}))
    (out / "trials.md").write_text(markdown(report))
    figures(out, rows, meta)
    return report


def markdown(report: dict) -> str:
    def f(v, fmt, scale=1):
        return "–" if v is None else format(v * scale, fmt)

    lines = [f"# {report['scenario']}, {report['profile']} world: {report['line'].split(': ', 1)[1]}", "",
             "| seed | result | time to goal (s) | final error (m / °) | visibility held | marker detected |"
             " re-plans | restarts | failure |", "|---|---|---|---|---|---|---|---|---|"]
    for r in report["trials"]:
        lines.append(f"| {r['seed']} | {'ok' if r['success'] else 'failed'} | {f(r['time_to_goal_s'], '.0f')} | "
                     f"{f(r['final_error_m'], '.3f')} / {f(r['final_heading_error_deg'], '.1f')} | "
                     f"{f(r['visibility_held'], '.1f', 100)} % | {f(r['marker_detected'], '.1f', 100)} % | "
                     f"{f(r['replans'], 'd')} | {r['restarts']} | {r['failure_reason'] or ''} |")
    return "\n".join(lines) + "\n"


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def shown(path: Path) -> str:
    """``path`` as the results show it: from the repository's root when inside it (no machine's folders)."""
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def figures(out: Path, rows: list[dict], meta: dict) -> None:
    """The final-error histogram, the times to the goal, every trial's humanoid path on the map (matplotlib)."""
    try:
        import matplotlib
    except ModuleNotFoundError:
        print("no figures: matplotlib is not installed (pip install -e '.[plots]')", flush=True)
        return
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from services.planner.plot import draw_map
    from services.planner.scenario import load_scenario

    title = f"{meta['scenario']}, {meta['profile']} world, {len(rows)} trials"
    errors = [100 * r["final_error_m"] for r in rows if r["final_error_m"] is not None]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.hist(errors, bins=min(20, max(5, len(errors))), color="tab:blue")
    ax.axvline(100 * meta["goal_radius_m"], color="tab:red", linestyle="--", label="goal radius")
    ax.set(xlabel="humanoid's true final distance to the goal (cm)", ylabel="trials", title=title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "final-error.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.bar(range(len(rows)), [r["time_to_goal_s"] or 0.0 for r in rows],
           color=["tab:green" if r["success"] else "tab:red" for r in rows])
    ax.set_xticks(range(len(rows)), [str(r["seed"]) for r in rows], fontsize=8 if len(rows) > 12 else None)
    ax.set(xlabel="seed (red: failed)", ylabel="time to the goal (s)", title=title)
    fig.tight_layout()
    fig.savefig(out / "time-to-goal.png", dpi=110)
    plt.close(fig)

    sc = load_scenario(ROOT / meta["scenario_file"])      # (an absolute path stays itself)
    fig, ax = plt.subplots(figsize=(7, 6.5))
    draw_map(ax, sc.world)
    for r in rows:
        path = r.get("humanoid_path") or []
        if path:
            ax.plot([p[0] for p in path], [p[1] for p in path], "-" if r["success"] else "--", linewidth=1,
                    color="tab:blue" if r["success"] else "tab:red", alpha=0.6)
    ax.plot(sc.humanoid_start.x_m, sc.humanoid_start.y_m, "o", color="tab:blue", label="humanoid start")
    ax.plot(sc.humanoid_goal.x_m, sc.humanoid_goal.y_m, "*", color="tab:green", markersize=14, label="goal")
    ax.set_title(f"{title}: the humanoid's true paths (red dashed: failed)", fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "paths.png", dpi=110)
    plt.close(fig)


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    scenario, deploy = check(args)
    return Trials(args, scenario, deploy).run()
