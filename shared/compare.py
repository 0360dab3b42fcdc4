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
