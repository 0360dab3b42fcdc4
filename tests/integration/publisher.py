"""A stand-in deployment for the live tools' tests: one Zenoh peer on a loopback port publishing at known rates.

    python -m tests.integration.publisher PORT KEY:HZ:BYTES [KEY:HZ:BYTES ...]

Each key gets payloads of exactly BYTES bytes, HZ times a second (on a fixed
schedule, so the mean rate holds however the sleeps jitter). It prints
``ready`` once its publishers are declared and runs until SIGINT or SIGTERM.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time

import zenoh


def main(argv: list[str]) -> None:
    port, streams = int(argv[0]), [(k, float(hz), int(n)) for k, hz, n in (s.rsplit(":", 2) for s in argv[1:])]
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    with zenoh.open(cfg) as session:
        pubs = [(session.declare_publisher(k), 1.0 / hz, bytes(n)) for k, hz, n in streams]
        due = [time.monotonic()] * len(pubs)
        print("ready", flush=True)
        while not stop.is_set():
            i = min(range(len(pubs)), key=due.__getitem__)
            stop.wait(max(0.0, due[i] - time.monotonic()))
            pub, period, payload = pubs[i]
            pub.put(payload)
            due[i] += period


if __name__ == "__main__":
    main(sys.argv[1:])
