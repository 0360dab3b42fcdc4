"""The ``tandem`` command and its tools: launch a deployment, replay a run, summarize it.

This layer sits above everything else: it may import ``shared``, the
``services`` (to validate their config sections and start them), the
``experiments`` and the ``calibration``; nothing imports it back.
"""
