"""wheels: Karel's wheel driver (encoders in, wheel speeds out).

Keys in:  ``karel/wheels/cmd`` (karel.wheel_cmd: right/left rad/s).
Keys out: ``karel/wheels/ticks`` (karel.ticks: cumulative counts) at ``rate_hz``
          (50 Hz), stamped with the instant the counts were read.
Backends: ``sim`` (reads the true wheel rotation from ``sim/truth/karel``,
          quantizes it to encoder counts, drives the world through
          ``sim/actuator/karel``), ``hardware`` (serial motor microcontroller,
          docs/protocols.md).
Failure:  commands older than ``cmd_timeout_ms`` (450 ms) stop the wheels at that instant; a
          bad command is counted and dropped; a lost serial device is retried.
"""
