"""Compare the estimates of two runs (a live run and its replay) stamp by stamp."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shared import codec
from shared.buslog import read_run_log
from shared.errors import DecodeError
from shared.keys import Keys


def estimates(run_dir: str | Path, name: str, namespace: str = "tandem") -> dict[int, np.ndarray]:
    """{stamp_ns: pose} of one estimate key in a run's bus log."""
    key = getattr(Keys(namespace), name)
    out = {}
    for k, payload, _, _ in read_run_log(run_dir):
        if k == key:
            try:
                msg = codec.decode(payload)
            except DecodeError:
                continue
            out[msg.stamp_ns] = msg["pose"]
    return out


def compare(a_dir: str | Path, b_dir: str | Path, name: str) -> dict:
    """Stamps in common, and how far the two runs' estimates are apart there."""
    a, b = estimates(a_dir, name), estimates(b_dir, name)
    common = sorted(set(a) & set(b))
    if not common:
        return {"common": 0, "only_a": len(a), "only_b": len(b)}
    diff = np.array([np.abs(a[s] - b[s]).max() for s in common])
    return {"common": len(common), "only_a": len(set(a) - set(b)), "only_b": len(set(b) - set(a)),
            "identical": int(np.sum(diff == 0.0)), "max_abs_diff": float(diff.max()),
            "p99_abs_diff": float(np.percentile(diff, 99))}


#: what the simulation clock cannot make the same twice: the launcher's status (process ids, the wall clock),
#: the recorder's (it also counts the launcher's), and the plan's compute time (docs/clock.md)
WALL_CLOCK_KEYS = ("service/launcher/status", "service/recorder/status")
WALL_CLOCK_FIELDS = ("seconds",)


def run_differences(a_dir: str | Path, b_dir: str | Path, namespace: str = "tandem") -> dict[str, str]:
    """Every key whose messages differ between two runs' bus logs (payload by payload, in the order recorded),
    with how; ``{}`` when the runs are the same. A plan's ``seconds`` and the keys of WALL_CLOCK_KEYS are not
    compared."""
    skip = {f"{namespace}/{k}" for k in WALL_CLOCK_KEYS}

    def payloads(run_dir: str | Path) -> dict[str, list[bytes]]:
        out: dict[str, list[bytes]] = {}
        for key, payload, _, _ in read_run_log(run_dir):
            if key not in skip:
                out.setdefault(key, []).append(payload)
        return out

    a, b = payloads(a_dir), payloads(b_dir)
    diffs = {}
    for key in sorted(set(a) | set(b)):
        xa, xb = a.get(key, []), b.get(key, [])
        if len(xa) != len(xb):
            diffs[key] = f"{len(xa)} messages vs {len(xb)}"
            continue
        for i, (p, q) in enumerate(zip(xa, xb)):
            if p != q and _without_wall(p) != _without_wall(q):
                diffs[key] = f"message {i + 1} of {len(xa)} differs"
                break
    return diffs


def _without_wall(payload: bytes) -> object:
    try:
        msg = codec.decode(payload)
    except DecodeError:
        return payload
    body = {k: v for k, v in msg.body.items() if k not in WALL_CLOCK_FIELDS}
    return msg.stamp_ns, msg.schema, repr(body)
