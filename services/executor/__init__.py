"""executor: runs a team plan (services/planner) on both robots; pure core in core.py (docs/executor.md)."""
