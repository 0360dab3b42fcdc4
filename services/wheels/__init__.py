"""wheels: Karel's wheel driver (encoders in, wheel speeds out).

Keys in:  ``karel/wheels/cmd/<source>`` (karel.wheel_cmd: right/left rad/s), one key per
          command source; the command mux (shared/mux.py, docs/drivers.md) applies the
          newest command of the highest-priority fresh source (teleop > executor > mission).
Keys out: ``karel/wheels/ticks`` (karel.ticks: cumulative counts) at ``rate_hz``
          (50 Hz), stamped with the instant the counts were read.
Backends: ``sim`` (reads the true wheel rotation from ``sim/truth/karel``,
          quantizes it to encoder counts, drives the world through
          ``sim/actuator/karel``), ``hardware`` (serial motor microcontroller,
          docs/protocols.md), ``replay`` (a recording's ticks, re-stamped: shared/playback.py;
          no command is obeyed).
Failure:  no source fresh (each for its timeout, ``cmd_timeout_ms`` 450 ms by default) stops
          the wheels at that instant, within 0.5 s of the last command; a bad command or one on
          an unconfigured source's key is counted and dropped; a lost serial device is retried.
"""
