"""Boot file of the IR transmitter (Raspberry Pi Pico, MicroPython v1.22+): wires the board to irtx.

Copy to the board with the other files of this folder and firmware/common/lineproto.py
(docs/hardware.md). Pins: GP15 drives the IR LED's transistor (carrier mode)
or the toy's receiver output line (DIRECT = True, active low).
"""

import sys

import irtx
import machine
import robosapien
import uselect
import utime

IR_PIN = 15
DIRECT = False        # True: no carrier, drive the toy's IR receiver output line (active low)
UART_ID = None        # None: USB CDC (sys.stdin/stdout); 0: UART0 on GP0/GP1 at 115200 8N1


class UsbIo:
    """USB CDC as the serial line: non-blocking reads of sys.stdin, writes to sys.stdout."""

    def __init__(self):
        self.poll = uselect.poll()
        self.poll.register(sys.stdin, uselect.POLLIN)

    def read(self):
        out = b""
        while self.poll.poll(0) and len(out) < 64:
            out += sys.stdin.buffer.read(1)
        return out

    def write(self, data):
        sys.stdout.buffer.write(data)


class UartIo:
    def __init__(self, uart_id):
        self.uart = machine.UART(uart_id, baudrate=115200, bits=8, parity=None, stop=1)

    def read(self):
        return self.uart.read() or b""

    def write(self, data):
        self.uart.write(data)


def run():
    if DIRECT:
        led = robosapien.DirectLine(machine.Pin(IR_PIN, machine.Pin.OUT, value=1))
    else:
        led = robosapien.CarrierLed(machine.PWM(machine.Pin(IR_PIN)))
    io = UsbIo() if UART_ID is None else UartIo(UART_ID)
    fw = irtx.IrFirmware(io, led, utime)
    fw.boot()
    while True:
        fw.step()
        utime.sleep_us(200)


if __name__ == "__main__":
    run()
