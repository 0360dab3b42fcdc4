"""planner: cooperative path planning for the humanoid–Karel team (THESIS.md §7)."""
