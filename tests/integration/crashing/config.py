from dataclasses import dataclass


@dataclass(frozen=True)
class CrashingConfig:
    pass


CONFIG = CrashingConfig
