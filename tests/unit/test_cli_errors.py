"""Every misuse of the README's commands is one line on stderr with the fix, and exit code 2; nothing starts.

(Nothing running, an unknown key and a busy port: tests/unit/test_introspect.py.)
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.integration.harness import ROOT

CASES = {
    "unknown scenario": (["launch", "deploy/sim.toml", "--scenario", "no/such.toml", "--duration", "1"],
                         "no/such.toml: no such file"),
    "impossible start": (["launch", "deploy/sim.toml", "--scenario", "{inside}", "--duration", "1"],
                         "the start cannot be: humanoid overlaps obstacle"),
    "missing deploy file": (["launch", "no-such-deploy.toml"], "no-such-deploy.toml: no such file"),
    "unknown profile": (["launch", "deploy/sim.toml", "--profile", "glass", "--duration", "1"], "no profile 'glass'"),
    "bad option value": (["launch", "deploy/sim.toml", "--duration", "soon"], "invalid float value: 'soon'"),
    "unknown option": (["hz", "ticks", "--sekonds", "2"], "unrecognized arguments: --sekonds"),
    "missing recording": (["replay", "recordings/no-such-run"], "no-such-run: no bus log"),
    "plan: unknown scenario": (["plan", "no/such.toml"], "no/such.toml: no such file"),
    "plan: bad budget": (["plan", "deploy/scenarios/scenario1.toml", "--max-seconds", "x"], "invalid float value"),
    "experiment: unknown one": (["experiment", "walk", "--out", "{out}"], "invalid choice: 'walk'"),
    "experiment: unknown profile": (["experiment", "humanoid", "--out", "{out}", "--profile", "glass"],
                                    "no profile 'glass'"),
    "calibrate: bad pose": (["calibrate", "floor", "f.png", "--pose", "1"], "pose must be X,Y,THETA_DEG"),
    "client mode without a router": (["launch", "{client}", "--duration", "1"],
                                     'mode = "client" needs the router\'s endpoint in connect'),
    "secured without credentials": (["launch", "{nocreds}", "--duration", "1"],
                                    "bus.credentials_dir: no "),
    "router: missing config": (["router", "no/such.json5"], "no/such.json5: no such file"),
    "router: missing credentials": (["router", "deploy/multihost/router.json5", "--credentials", "{out}"],
                                    "root_ca_certificate: no file"),
    "certs: no folder": (["certs"], "the following arguments are required: --out"),
    "trials: no seeds": (["trials", "scenario1", "--seeds", "0", "--out", "{out}"], "--seeds 0: at least one trial"),
    "trials: too many jobs": (["trials", "scenario1", "--seeds", "2", "--jobs", "512", "--out", "{out}"],
                              "--jobs 512: this machine has"),
    "trials: unknown scenario": (["trials", "nowhere", "--seeds", "1", "--out", "{out}"], "unknown scenario 'nowhere'"),
    "trials: unknown profile": (["trials", "scenario1", "--seeds", "1", "--profile", "glass", "--out", "{out}"],
                                "no profile 'glass'"),
    "trials: results already there": (["trials", "scenario1", "--seeds", "1", "--out", "{full}"],
                                      "exists and is not an empty folder"),
    "trials: nothing to resume": (["trials", "scenario1", "--seeds", "1", "--out", "{out}", "--resume"],
                                  "--resume: "),
    "doctor: missing deploy file": (["doctor", "no-such-deploy.toml"], "no-such-deploy.toml: no such file"),
    "doctor: bad timeout": (["doctor", "deploy/hardware.toml", "--timeout", "0"],
                            "argument --timeout: must be a positive number, not '0'"),
    "teleop: bad rate": (["teleop", "--rate", "fast"], "argument --rate: must be a positive number, not 'fast'"),
    "keys: folder not writable": (["keys", "--json-schemas", "/proc/no/such"], "No such file or directory: /proc/no"),
}


@pytest.mark.parametrize("case", CASES)
def test_a_misuse_is_one_line_with_exit_code_2_and_starts_nothing(case, tmp_path):
    args, expected = CASES[case]
    out_dir = tmp_path / "out"
    inside = tmp_path / "inside.toml"          # scenario 1 with the humanoid standing in an obstacle
    text = (ROOT / "deploy/scenarios/scenario1.toml").read_text()
    text = text.replace("map = \"../maps/", f"map = \"{ROOT}/deploy/maps/")
    inside.write_text(text.replace("humanoid_start = { x_m = 0.2, y_m = 0.5", "humanoid_start = { x_m = 2.3, y_m = 1.5"))
    client, nocreds = tmp_path / "client.toml", tmp_path / "nocreds.toml"     # client mode, no router / no files
    client.write_text(f'base = "{ROOT}/deploy/sim.toml"\n[bus]\nmode = "client"\nlisten = []\n')
    nocreds.write_text(f'base = "{ROOT}/deploy/multihost/sim.toml"\n[bus]\ncredentials_dir = "{out_dir}"\n')
    full = tmp_path / "full"                   # a results folder that is not empty
    full.mkdir()
    (full / "trials.json").write_text("{}")
    args = [a.replace("{out}", str(out_dir)).replace("{inside}", str(inside)).replace("{client}", str(client))
            .replace("{nocreds}", str(nocreds)).replace("{full}", str(full)) for a in args]
    before = set((ROOT / "recordings").iterdir())
    out = subprocess.run([sys.executable, "-m", "tandem", *args], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and expected in lines[0], (out.returncode, out.stderr[-2000:])
    assert lines[0].startswith("tandem") and "Traceback" not in out.stderr and out.stdout == ""
    assert set((ROOT / "recordings").iterdir()) == before and not out_dir.exists()   # no output left behind
