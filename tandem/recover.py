"""tandem recover RUN: repair the files a killed recorder left unfinished, so every tool reads the run again.

A recorder killed mid-run leaves its segment of the bus log (``bus.mcap``,
``bus-001.mcap``, ...) and of the Rerun recording (``run.rrd``, ...) complete
up to its last flush (1 s) but without their closing records. For each such
segment this writes a whole file from what it holds and keeps the cut
original beside it (``<name>.unfinished``); then it writes the run's
``summary.json`` again. Finished segments are left as they are.

This module is the command line's own output, so it prints.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

from shared.buslog import BUS_LOG, finished, recover_bus_log, segments
from shared.cliparse import Parser
from shared.errors import ConfigError
from tandem.summary import rerun_cli, summarize

RRD = "run.rrd"


def rrd_ok(path: Path) -> bool:
    """Does ``rerun rrd verify`` accept the file?"""
    return subprocess.run([rerun_cli(), "rrd", "verify", str(path)], capture_output=True).returncode == 0


def recover_rrd(path: Path) -> Path:
    """A whole .rrd from an unfinished one (``rerun rrd merge --continue-on-error``); the original kept beside."""
    tmp = path.with_name(path.name + ".recovering")
    done = subprocess.run([rerun_cli(), "rrd", "merge", "--continue-on-error", str(path), "-o", str(tmp)],
                          capture_output=True, text=True)
    if done.returncode != 0 or not rrd_ok(tmp):
        tmp.unlink(missing_ok=True)
        raise ConfigError(f"{path}: rerun could not rewrite it ({done.stderr.strip().splitlines()[-1:]})")
    original = path.with_name(path.name + ".unfinished")
    path.rename(original)
    tmp.rename(path)
    return original


def recover(run_dir: Path) -> list[str]:
    """Repair every unfinished segment of a run; one line per file repaired."""
    if not (run_dir / "config.toml").exists():
        raise ConfigError(f"{run_dir}: not a run folder (no config.toml)")
    lines = []
    for path in segments(run_dir, BUS_LOG):
        if not finished(path):
            kept, original = recover_bus_log(path)
            lines.append(f"{path}: rewritten with the {kept} messages it held (the cut file: {original.name})")
    for path in segments(run_dir, RRD):
        if not rrd_ok(path):
            original = recover_rrd(path)
            lines.append(f"{path}: rewritten from what it held (the cut file: {original.name})")
    return lines


def build_parser() -> Parser:
    p = Parser(prog="tandem recover", description=__doc__.splitlines()[0])
    p.add_argument("run_dir", help="recordings/<run-id>")
    return p


def main(argv: list[str]) -> int:
    run_dir = Path(build_parser().parse_args(argv).run_dir)
    lines = recover(run_dir)
    print("\n".join(lines) if lines else f"{run_dir}: nothing to recover (every segment is finished)")
    if segments(run_dir, BUS_LOG):
        summarize(run_dir)
        print(f"{run_dir / 'summary.json'} written again")
    return 0
