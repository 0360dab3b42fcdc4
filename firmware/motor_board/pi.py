"""A PI speed controller with feed-forward and anti-windup (conditional integration).

``update(setpoint, measured, dt_s)`` -> the motor command in [-1, 1]
(PWM duty, sign = direction). Units are the caller's (counts per second here).
"""


class PI:
    def __init__(self, kp, ki, kf=0.0, limit=1.0):
        self.kp = kp
        self.ki = ki
        self.kf = kf            # feed-forward: command per unit of set point (1 / the motor's top speed)
        self.limit = limit
        self.integral = 0.0

    def reset(self):
        self.integral = 0.0

    def update(self, setpoint, measured, dt_s):
        error = setpoint - measured
        base = self.kf * setpoint + self.kp * error
        integral = self.integral + self.ki * error * dt_s
        u = base + integral
        if u > self.limit:
            u = self.limit
            if error < 0:          # only unwind when saturated high
                self.integral = integral
        elif u < -self.limit:
            u = -self.limit
            if error > 0:
                self.integral = integral
        else:
            self.integral = integral
        if setpoint == 0 and measured == 0:
            self.integral = 0.0    # at rest: no creep from a stale integral
            u = 0.0
        return u
