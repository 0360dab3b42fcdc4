"""The boards' serial line: USB CDC (sys.stdin/stdout, the default) or a UART, both non-blocking (both boards).

``read()`` returns what has arrived (at most ``max_read`` bytes from USB per call, b"" when nothing),
``write(data)`` sends it.
"""

import sys

import machine
import uselect


class UsbIo:
    """USB CDC as the serial line: non-blocking reads of sys.stdin, writes to sys.stdout."""

    def __init__(self, max_read=64):
        self.max_read = max_read
        self.poll = uselect.poll()
        self.poll.register(sys.stdin, uselect.POLLIN)

    def read(self):
        out = b""
        while self.poll.poll(0) and len(out) < self.max_read:
            out += sys.stdin.buffer.read(1)
        return out

    def write(self, data):
        sys.stdout.buffer.write(data)


class UartIo:
    """A UART at 115200 8N1 as the serial line."""

    def __init__(self, uart_id):
        self.uart = machine.UART(uart_id, baudrate=115200, bits=8, parity=None, stop=1)

    def read(self):
        return self.uart.read() or b""

    def write(self, data):
        self.uart.write(data)


def open_line(uart_id, max_read=64):
    """USB CDC when ``uart_id`` is None, else that UART."""
    return UsbIo(max_read) if uart_id is None else UartIo(uart_id)
