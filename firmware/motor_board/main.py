"""Boot file of Karel's motor board (Raspberry Pi Pico, MicroPython v1.22+): wires the board to motorfw.

Copy to the board with the other files of this folder and firmware/common/{lineproto,serialio}.py
(docs/hardware.md). An H-bridge with two PWM inputs per motor (DRV8833 or TB6612 in
IN/IN mode) and two quadrature encoders on pin IRQs (both edges of both channels).
"""

import encoder
import machine
import motorfw
import serialio
import utime

PWM_HZ = 20000
RIGHT_MOTOR = (2, 3)      # IN1, IN2 (GP2, GP3)
LEFT_MOTOR = (4, 5)       # (GP4, GP5)
RIGHT_ENCODER = (10, 11)  # A, B (GP10, GP11)
LEFT_ENCODER = (12, 13)   # (GP12, GP13)
LEFT_REVERSED = True      # the left wheel is mounted mirrored: forward turns it the other way
UART_ID = None            # None: USB CDC; 0: UART0 on GP0/GP1 at 115200 8N1


class Motor:
    """Two PWM inputs of an H-bridge: duty > 0 drives IN1, < 0 drives IN2, 0 brakes (both high)."""

    def __init__(self, in1, in2, reverse=False):
        self.a = machine.PWM(machine.Pin(in1))
        self.b = machine.PWM(machine.Pin(in2))
        for p in (self.a, self.b):
            p.freq(PWM_HZ)
        self.sign = -1 if reverse else 1

    def drive(self, duty):
        d = int(max(-1.0, min(1.0, duty * self.sign)) * 65535)
        if d > 0:
            self.a.duty_u16(d)
            self.b.duty_u16(0)
        elif d < 0:
            self.a.duty_u16(0)
            self.b.duty_u16(-d)
        else:
            self.a.duty_u16(65535)     # brake: both low-side on
            self.b.duty_u16(65535)


def attach(quad, pin_a, pin_b):
    a = machine.Pin(pin_a, machine.Pin.IN, machine.Pin.PULL_UP)
    b = machine.Pin(pin_b, machine.Pin.IN, machine.Pin.PULL_UP)
    quad.update(a.value(), b.value())

    def edge(_pin):
        quad.update(a.value(), b.value())
    trigger = machine.Pin.IRQ_RISING | machine.Pin.IRQ_FALLING
    a.irq(edge, trigger)
    b.irq(edge, trigger)
    return quad


class Irq:
    def disable(self):
        return machine.disable_irq()

    def enable(self, state):
        machine.enable_irq(state)


def run():
    motors = [Motor(*RIGHT_MOTOR), Motor(*LEFT_MOTOR, reverse=LEFT_REVERSED)]
    encoders = [attach(encoder.Quadrature(), *RIGHT_ENCODER),
                attach(encoder.Quadrature(reverse=LEFT_REVERSED), *LEFT_ENCODER)]
    io = serialio.open_line(UART_ID, 96)
    board = motorfw.MotorBoard(io, utime, motors, encoders, Irq())
    board.boot()
    while True:
        board.step()
        utime.sleep_us(500)


if __name__ == "__main__":
    run()
