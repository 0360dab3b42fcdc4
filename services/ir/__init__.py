"""ir: the humanoid's only actuator, its infrared remote.

Contract (the bus shell in ``__main__.py`` wires it):

- In: humanoid commands by name (``forward``, ``backward``, ``turn_right``,
  ``turn_left``, ``stop``; see :mod:`shared.ir_codes`), e.g. on
  ``tandem/humanoid/ir/cmd/<source>``, one key per command source
  (teleop > executor > mission; the command mux, docs/drivers.md). The
  sender repeats its command faster than its timeout (``stale_ms``, default
  450 ms) to keep the humanoid moving; none fresh stops it at that instant.
- Out: the IR codes, sent on change only and never closer than
  ``min_gap_ms`` (default 200 ms); a stop of its own when no source is
  fresh, never held back by the gap; counters (sent, errors, stale_stops,
  dropped, rejected) and the mux's (active_source, per-source counts).
- Backends: ``hardware`` drives a serial IR transmitter
  (:mod:`services.ir.protocol`, docs/protocols.md §1); ``sim`` drives the
  simulated humanoid; ``replay`` re-publishes a recording's ``ir_sent`` codes,
  re-stamped, and obeys no command (:mod:`shared.playback`).
- Failure: an unknown command is a counted ``ValueError``; a transmitter that
  does not answer is retried once and then counted; a missing device at start
  is a clear :class:`~services.ir.protocol.IrDeviceError` naming the port.

Modules: ``codes`` (the code table and commanded velocities), ``protocol``
(:class:`IrTransmitter`), ``commander`` (:class:`IrCommander`, pure logic),
``config`` (:class:`IrConfig`).
"""
