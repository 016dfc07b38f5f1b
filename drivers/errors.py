"""Driver errors: part of the project's exception tree (:mod:`hopper_rt.errors`)."""

from hopper_rt.errors import HopperError


class DriverError(HopperError):
    """A backend failed: transport, device or model. The cause is chained."""


class LifecycleError(DriverError):
    """A backend was used out of order (e.g. ``read()`` before ``activate()``)."""


class UnknownBackendError(DriverError):
    """No backend of that name; the message lists the known ones."""
