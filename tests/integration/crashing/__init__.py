"""A service that crashes as soon as it starts (exit code 1): the launcher's crash-loop test runs it."""
