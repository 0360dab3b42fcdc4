"""Every command and option of ``tandem`` has a one-line help in plain text."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys

from calibration.cli import build_parser as calibrate_parser
from experiments.cli import build_parser as experiment_parser
from tandem.cli import build_parser
from tandem.marker import build_parser as marker_parser
from tandem.plan import build_parser as plan_parser
from tandem.recover import build_parser as recover_parser
from tests.integration.harness import ROOT

MARKUP = re.compile(r"``|:\w+:`|\*\*[A-Za-z]")


def parsers() -> dict[str, argparse.ArgumentParser]:
    """Every parser under ``tandem``, by its command line (the sub-tools' own parsers included)."""
    out: dict[str, argparse.ArgumentParser] = {}

    def walk(prog: str, p: argparse.ArgumentParser) -> None:
        out[prog] = p
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    walk(f"{prog} {name}", sub)
    walk("tandem", build_parser())
    for prog, p in (("tandem plan", plan_parser()), ("tandem experiment", experiment_parser()),
                    ("tandem calibrate", calibrate_parser()), ("tandem marker", marker_parser()),
                    ("tandem recover", recover_parser())):
        walk(prog, p)                          # replaces the placeholder of the top-level parser
    return out


def test_every_command_and_option_has_a_plain_one_line_help():
    seen = parsers()
    assert {"tandem launch", "tandem echo", "tandem hz", "tandem plan", "tandem experiment consistency",
            "tandem experiment table", "tandem calibrate floor"} <= set(seen)
    problems = []
    for prog, p in seen.items():
        if p.description and MARKUP.search(p.description):
            problems.append(f"{prog}: markup in the description")
        for action in p._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            if isinstance(action, argparse._SubParsersAction):
                helps = {a.dest: a.help for a in action._choices_actions}
                for name in action.choices:
                    text = helps.get(name) or ""
                    if not text or MARKUP.search(text) or f"{prog} {name} --help" in text:
                        problems.append(f"{prog} {name}: help {text!r}")
                continue
            name = "/".join(action.option_strings) or action.dest
            text = action.help or ""
            if not text.strip() or "\n" in text or MARKUP.search(text):
                problems.append(f"{prog} {name}: help {text!r}")
    assert not problems, "\n".join(problems)


def test_tandem_help_lists_every_command_with_what_it_does():
    out = subprocess.run([sys.executable, "-m", "tandem", "--help"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0 and "``" not in out.stdout
    listed = dict(re.findall(r"^    (\w+)\s+(\S.*)$", out.stdout, re.M))
    assert {"launch", "echo", "list", "hz", "bw", "info", "keys", "replay", "diff", "plan", "experiment",
            "calibrate", "marker", "recover", "doctor", "teleop"} <= set(listed), out.stdout
