"""world: the simulator (simulation deployments only).

Keys in:  ``sim/actuator/karel`` (wheel speeds the sim wheels apply),
          ``sim/actuator/humanoid`` (gait the sim IR emitter applies).
Keys out: ``sim/truth/karel`` (true pose + cumulative true wheel angles),
          ``sim/truth/humanoid`` (true pose of the gait centre, ``sway_m``:
          the upper body's sideways offset, + = its left, ``roll_rad``: the
          marker's roll), both at ``truth_hz`` (50 Hz in deploy/sim.toml; the
          physics steps at ``rate_hz``, 100 Hz, in 1 ms sub-steps), stamped
          with the simulated instant (wall clock).
Failure:  wheel speeds older than ``actuator_timeout_ms`` stop Karel; the
          humanoid, like the real toy, keeps its last gait until the next IR
          code; a move that would put a footprint into an obstacle, the border
          or the other robot is refused (the robot stays put, counted).
The physics is the run's realized ``[world]`` profile (``truth.py``), never
``[model.*]``; status counts blocked moves and lost IR codes.
With a scenario, the robots start where the scenario says, on its map.
"""
