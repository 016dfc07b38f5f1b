"""A virtual backend for tests: scripted samples in, recorded commands out.

Like python-can's virtual bus, it needs no hardware and no model: :meth:`read` hands out
the samples it was given (or a steady sample at the home pose), :meth:`write` appends each
command to :attr:`MockBackend.commands`, and ``fail_on`` makes a chosen call raise, so the
lifecycle and safety behaviour of :class:`~drivers.base.Backend` can be tested end to end.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping

from drivers.base import Backend, RawSample, ValveCommand
from drivers.errors import DriverError
from drivers.scaling import Scaling
from hopper_rt.config.schema import Config

HOOKS = ("configure", "activate", "read", "write", "deactivate", "close")

Failure = int | tuple[int, BaseException]


class MockBackend(Backend):
    """A backend with mocked devices.

    Parameters
    ----------
    config : Config
        The resolved configuration; ``rig.scaling``, ``rig.home`` and ``loop.rate_hz`` give
        the default sample.
    samples : iterable of RawSample, optional
        What successive reads return. When omitted, every read returns the rig at rest in
        its home pose (beam level, +1 g on the accelerometer), time advancing one control
        period a tick. Reading past the end of a finite script raises ``DriverError``.
    fail_on : mapping of str to int or (int, exception), optional
        ``{"read": 3}`` makes the 3rd read raise ``OSError``; ``{"write": (2, err)}`` makes
        the 2nd write raise ``err``. Only that one call fails. Keys are the hook names
        ``configure``, ``activate``, ``read``, ``write``, ``deactivate``, ``close``.

    Attributes
    ----------
    commands : list of ValveCommand
        Every command written successfully, the safe ones of close() included.
    calls : list of str
        Every hook called, in order (failed calls included).
    """

    name = "mock"

    @classmethod
    def lockstep_options(cls) -> dict:
        return {}  # scripted samples wait for whoever reads them

    def __init__(
        self,
        config: Config,
        samples: Iterable[RawSample] | None = None,
        fail_on: Mapping[str, Failure] | None = None,
    ) -> None:
        super().__init__()
        self.config = config
        self.scaling = Scaling(config.rig.scaling)
        self.commands: list[ValveCommand] = []
        self.calls: list[str] = []
        self._counts: Counter[str] = Counter()
        self._failures = _check_failures(fail_on or {})
        self._script = iter(samples) if samples is not None else None
        self._period_us = round(1e6 / config.loop.rate_hz)
        self._ticks = 0

    def home_sample(self, tick: int = 0) -> RawSample:
        """The rig at rest in its home pose at ``tick`` control periods from the start."""
        home = self.config.rig.home
        hip, knee = self.scaling.encoder_counts(home.hip_rad, home.knee_rad)
        pot = self.scaling.stringpot_counts(self.scaling.stringpot_volts(0.0))
        # At rest an accelerometer senses the support force: +1 g along the vertical.
        accel = self.scaling.accel_counts(self.config.rig.scaling.accel.g_m_s2)
        return RawSample(tick * self._period_us, tick % 2**32, hip, knee, pot, accel)

    # hooks ------------------------------------------------------------------------------
    def _configure(self) -> None:
        self._hook("configure")

    def _activate(self) -> None:
        self._hook("activate")

    def _read(self) -> RawSample:
        self._hook("read")
        if self._script is None:
            sample = self.home_sample(self._ticks)
            self._ticks += 1
            return sample
        try:
            return next(self._script)
        except StopIteration:
            raise DriverError(f"{self.name}: no scripted samples left") from None

    def _write(self, command: ValveCommand) -> None:
        self._hook("write")
        self.commands.append(command)

    def _deactivate(self) -> None:
        self._hook("deactivate")

    def _close(self) -> None:
        self._hook("close")

    def _hook(self, hook: str) -> None:
        """Count the call and raise the injected failure if this is the chosen one."""
        self.calls.append(hook)
        self._counts[hook] += 1
        failure = self._failures.get(hook)
        if failure is not None and failure[0] == self._counts[hook]:
            raise failure[1]


def _check_failures(fail_on: Mapping[str, Failure]) -> dict[str, tuple[int, BaseException]]:
    """Normalise ``fail_on`` to ``{hook: (n, exception)}``; reject unknown hooks early."""
    failures = {}
    for hook, failure in fail_on.items():
        if hook not in HOOKS:
            raise ValueError(f"fail_on: unknown hook {hook!r}; known: {', '.join(HOOKS)}")
        if isinstance(failure, int):
            failure = (failure, OSError(f"mock: injected failure of {hook} #{failure}"))
        failures[hook] = failure
    return failures
