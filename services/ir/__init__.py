"""ir: the humanoid's only actuator, its infrared remote.

Contract (the bus shell in ``__main__.py`` wires it):

- In: humanoid commands by name (``forward``, ``backward``, ``turn_right``,
  ``turn_left``, ``stop``; see :mod:`shared.ir_codes`), e.g. on
  ``tandem/humanoid/ir/cmd``. The sender repeats its command faster than
  ``stale_ms`` (default 500 ms) to keep the humanoid moving.
- Out: the IR codes, sent on change only and never closer than
  ``min_gap_ms`` (default 200 ms); a stop of its own when commands go stale;
  counters (sent, errors, stale_stops, dropped, rejected).
- Backends: ``hardware`` drives a serial IR transmitter
  (:mod:`services.ir.protocol`, docs/protocols.md §1); ``sim`` and ``replay``
  are wired by the service.
- Failure: an unknown command is a counted ``ValueError``; a transmitter that
  does not answer is retried once and then counted; a missing device at start
  is a clear :class:`~services.ir.protocol.IrDeviceError` naming the port.

Modules: ``codes`` (the code table and commanded velocities), ``protocol``
(:class:`IrTransmitter`), ``commander`` (:class:`IrCommander`, pure logic),
``config`` (:class:`IrConfig`).
"""
