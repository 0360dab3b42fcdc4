"""Boot file of the IR transmitter (Raspberry Pi Pico, MicroPython v1.22+): wires the board to irtx.

Copy to the board with the other files of this folder and firmware/common/{lineproto,serialio}.py
(docs/hardware.md). Pins: GP15 drives the IR LED's transistor (carrier mode)
or the toy's receiver output line (DIRECT = True, active low).
"""


import irtx
import machine
import robosapien
import serialio
import utime

IR_PIN = 15
DIRECT = False        # True: no carrier, drive the toy's IR receiver output line (active low)
UART_ID = None        # None: USB CDC (sys.stdin/stdout); 0: UART0 on GP0/GP1 at 115200 8N1


def run():
    if DIRECT:
        led = robosapien.DirectLine(machine.Pin(IR_PIN, machine.Pin.OUT, value=1))
    else:
        led = robosapien.CarrierLed(machine.PWM(machine.Pin(IR_PIN)))
    io = serialio.open_line(UART_ID, 64)
    fw = irtx.IrFirmware(io, led, utime)
    fw.boot()
    while True:
        fw.step()
        utime.sleep_us(200)


if __name__ == "__main__":
    run()
