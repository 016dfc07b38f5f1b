"""The project's exception tree.

Every error a user can cause or meet derives from :class:`HopperError`; the CLI turns one
into a single line on stderr and a non-zero exit, never a traceback. Lower-level errors
(OS, parsing, solver) are wrapped at the boundary with ``raise ... from err`` so the cause
stays available to a debugger.
"""


class HopperError(Exception):
    """Base of every hopper-rt error."""


class ConfigError(HopperError):
    """A configuration file is unreadable, malformed or holds a value out of range."""


class ModelError(HopperError):
    """A model was asked for something physically meaningless (e.g. a hop that never
    leaves the ground)."""
