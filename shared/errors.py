"""The few error types tandem raises on purpose."""


class TandemError(Exception):
    """Base of every deliberate tandem error."""


class ConfigError(TandemError):
    """A deploy, map or scenario file is wrong; the message names file and key."""


class DecodeError(TandemError):
    """A bus payload is malformed; the receiving service counts and drops it."""


class UnknownKeyError(TandemError):
    """A key a user typed names no bus key; the message lists the close matches."""


class UsageError(TandemError):
    """A command line that does not parse; the message names the option and the help to read."""
