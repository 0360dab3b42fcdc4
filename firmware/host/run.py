"""Run a firmware on the host as a serial device: ``python -m firmware.host.run motor_board [--link PATH]``.

Creates a pseudo-terminal, prints its device path (and makes ``--link`` a symlink to it), and runs the
firmware on it on the real clock (the motor board with simulated wheels) until Ctrl-C. Point the service's
``port`` at the path to drive the real drivers against the firmware, e.g. ``port = "/tmp/ttyKAREL"``.
"""

from __future__ import annotations

import argparse
import os
import select
import time
import tty

from firmware.host import MotorBoardSim, RealClock, StreamIo, ir_transmitter

BOARDS = {"ir_transmitter": ir_transmitter, "motor_board": MotorBoardSim}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m firmware.host.run", description=__doc__.splitlines()[0])
    ap.add_argument("board", choices=sorted(BOARDS))
    ap.add_argument("--link", help="also make this path a symlink to the pty (replaced if it exists)")
    args = ap.parse_args(argv)
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    if args.link:
        if os.path.islink(args.link):
            os.unlink(args.link)
        os.symlink(path, args.link)
    os.set_blocking(master, False)

    def write(data: bytes) -> None:
        try:
            os.write(master, data)
        except BlockingIOError:      # nobody reads: a UART loses the bytes
            pass
    io = StreamIo(write)
    device = BOARDS[args.board](io, RealClock())
    print(f"{args.board} on {args.link or path}", flush=True)
    device.boot()
    try:
        while True:
            if select.select([master], [], [], 0)[0]:
                io.push(os.read(master, 4096))
            device.step()
            time.sleep(0.0005)
    except KeyboardInterrupt:
        return 0
    finally:
        if args.link and os.path.islink(args.link):
            os.unlink(args.link)


if __name__ == "__main__":
    raise SystemExit(main())
