"""Quadrature decoding (x4) with a free-running 32-bit counter that wraps in two's complement.

``update(a, b)`` is called on every edge of either channel (a pin IRQ on the
board, the wheel simulator on the host): the Gray-code transition from the
previous state gives +1, -1, 0 (no change) or an illegal double step
(counted in ``errors``, no count). Forward is A leading B:
00 -> 01 -> 11 -> 10 -> 00 with state = A*2 + B.

The edge handler only adds to ``pending`` (a small int: no heap allocation in
an IRQ, MicroPython's small ints are 31-bit); ``latch()``, called from the
main loop with IRQs off for both wheels together, folds it into ``total``,
kept modulo 2**32 (docs/protocols.md §2.2: printed as int32).
"""

MASK = 0xFFFFFFFF
# index: previous state * 4 + new state
_STEP = (0, 1, -1, 0,
         -1, 0, 0, 1,
         1, 0, 0, -1,
         0, -1, 1, 0)
_ILLEGAL = (3, 6, 9, 12)


class Quadrature:
    def __init__(self, a=0, b=0, reverse=False):
        self.state = (a << 1) | b
        self.sign = -1 if reverse else 1   # mounted mirrored: forward turns the other way
        self.pending = 0
        self.total = 0
        self.errors = 0

    def update(self, a, b):
        new = (a << 1) | b
        i = (self.state << 2) | new
        self.state = new
        if i in _ILLEGAL:
            self.errors += 1
        else:
            self.pending += _STEP[i] * self.sign

    def latch(self):
        """Fold the pending edges into the 32-bit total; call with IRQs off. Returns the total (0..2**32-1)."""
        self.total = (self.total + self.pending) & MASK
        self.pending = 0
        return self.total


def int32(v):
    v &= MASK
    return v - (1 << 32) if v >= (1 << 31) else v
