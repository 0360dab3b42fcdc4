"""world: the simulator (simulation deployments only).

Keys in:  ``sim/actuator/karel`` (wheel speeds the sim wheels apply),
          ``sim/actuator/humanoid`` (gait the sim IR emitter applies).
Keys out: ``sim/truth/karel`` (true pose + cumulative true wheel angles),
          ``sim/truth/humanoid`` (true pose), both at ``rate_hz`` (100 Hz),
          stamped with the simulated instant (wall clock).
Failure:  an actuator command older than ``actuator_timeout_ms`` stops that
          robot; a move that would put a footprint into an obstacle, the
          border or the other robot is refused (the robot stays put, counted).
"""
