"""The thesis's experiments, reproduced in simulation (``tandem experiment NAME``).

Each experiment runs the same pure cores the services run (the simulator, the
rendering camera, the vision code, the filters) in one process on a simulated
clock, so that a run is exactly reproducible from its seed, and writes PNG
figures, a metrics table (Markdown and JSON) and a Rerun recording.
"""
