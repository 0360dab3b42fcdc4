"""recorder: the only process that writes Rerun, and the bus log.

Keys in:  everything under the namespace (``tandem/**``).
Files:    ``<run-dir>/run.rrd`` (Rerun: map view, camera view, time series,
          all on the message stamp's ``stamp`` timeline) and
          ``<run-dir>/bus.mcap`` (every raw payload, channel = key, log time =
          receive time, publish time = source stamp) for ``tandem replay``.
Failure:  a payload that does not decode is still written to the bus log
          (nothing recorded is lost) and counted; on SIGINT/SIGTERM both files
          are flushed and closed properly.
"""
