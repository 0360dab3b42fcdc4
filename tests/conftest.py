"""Test-wide settings.

Hypothesis runs derandomized by default, so a CI run is reproducible: the same
examples every time. ``HYPOTHESIS_PROFILE=explore make test`` draws fresh
random examples (and more of them) to hunt for new counterexamples.
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("explore", max_examples=500, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


# --- the fault report: what each fault test measured, as the README's table (`make faults` writes it) ---

import json  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

FAULT_REPORT_ENV = "TANDEM_FAULT_REPORT"     # a .md file: the table of the tests that ran is written there
_FAULT_ROWS: list[dict[str, str]] = []


@pytest.fixture
def fault_report():
    """``fault_report(fault, promise, measured)``: one row of the fault table, from what the test measured."""
    def add(fault: str, promise: str, measured: str) -> None:
        _FAULT_ROWS.append({"fault": fault, "promise": promise, "measured": measured})
    return add


def pytest_sessionfinish(session, exitstatus):
    out = os.environ.get(FAULT_REPORT_ENV)
    if out and _FAULT_ROWS:
        rows = ["| fault | what tandem promises | what the suite measured |", "|---|---|---|"]
        rows += [f"| {r['fault']} | {r['promise']} | {r['measured'].replace('|', '/')} |" for r in _FAULT_ROWS]
        outcome = "all passed" if exitstatus == 0 else f"pytest exit status {exitstatus}: some failed"
        Path(out).write_text("<!-- written by `make faults` (tests/conftest.py); do not edit -->\n"
                             f"Fault suite ({len(_FAULT_ROWS)} measurements, {outcome}):\n\n" + "\n".join(rows) + "\n")
        Path(out).with_suffix(".json").write_text(json.dumps(_FAULT_ROWS, indent=2) + "\n")
