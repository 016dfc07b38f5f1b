"""Why a replay differs from its recording: the start-up constants, the environment, the
code, the size of the difference and the decisions it changed.

A log records the environment it ran in and every constant its controller derived at
start-up (:mod:`hopper_rt.environment`, :mod:`hopper_rt.derived`). Replay derives the
constants again and :func:`find_cause` compares both records with its own, so that a
report of "DIFFERS" says how: which constant changed and by how many ulps, which
environment fields are not the recording's, how many volts the commands moved at most,
and whether any discrete decision changed (a phase switch, a hop's saturation, a tick's
clamping, a refused model) or only the last bits of the floats. A log from before these
records still replays; the cause then says what it cannot check.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hopper_rt.derived import DERIVED_METADATA, ConstantDiff, compare
from hopper_rt.environment import ENVIRONMENT_METADATA, differences, environment

#: The discrete decisions a replay compares, as the report names them.
DECISIONS = ("phase_switches", "saturations", "clampings", "model_refusals")


@dataclass
class Cause:
    """What a replay found about its differences (see the module docstring).

    Attributes
    ----------
    constants : list of ConstantDiff or None
        The derived constants that differ (None: the log records none).
    environment : list of str or None
        ``"key: recorded -> here"`` per environment field that differs (None: not
        recorded).
    code : str or None
        ``"recorded -> here"`` when the log names another hopper-rt version or commit.
    max_command_v : float
        The largest difference of a replayed valve command or ``V_c`` from the recorded
        one, volts.
    decisions : dict of str to int
        Per kind of :data:`DECISIONS`, how many differ (0: none).
    """

    constants: list[ConstantDiff] | None = None
    environment: list[str] | None = None
    code: str | None = None
    max_command_v: float = 0.0
    decisions: dict[str, int] = field(default_factory=lambda: dict.fromkeys(DECISIONS, 0))

    @property
    def checked(self) -> bool:
        """Whether the log recorded what a cause is traced to."""
        return self.constants is not None and self.environment is not None

    def unchecked_line(self) -> str | None:
        """What cannot be checked, for a log without the records (else None)."""
        if self.checked:
            return None
        return ("this log records no start-up constants or environment (made before "
                "hopper-rt recorded them): a difference cannot be traced to them")

    def line(self) -> str:
        """One line: what differs, how much, and whether any decision changed."""
        parts = []
        if self.constants:
            shown = "; ".join(d.text() for d in self.constants[:3])
            more = len(self.constants) - 3
            parts.append(f"start-up constants differ: {shown}"
                         + (f" (and {more} more)" if more > 0 else ""))
        elif self.constants is not None:
            parts.append("every start-up constant is the recording's")
        if self.environment:
            parts.append(f"environment differs: {', '.join(self.environment)}")
        elif self.environment is not None:
            parts.append("same environment")
        if self.code:
            parts.append(f"code differs: {self.code}")
        parts.append(f"largest command difference {self.max_command_v:.3g} V")
        changed = [f"{n} {k.replace('_', ' ')}" for k, n in self.decisions.items() if n]
        parts.append(f"decisions changed: {', '.join(changed)}" if changed else
                     "no discrete decision changed (phase switches, saturation, clamping, "
                     "model refusals): only the last bits of the floats")
        if not self.checked:
            parts.append("no recorded constants or environment to trace it to")
        return "cause: " + "; ".join(parts)

    def as_dict(self) -> dict:
        return {"checked": self.checked,
                "constants": None if self.constants is None
                else [d.as_dict() for d in self.constants],
                "environment": self.environment, "code": self.code,
                "max_command_v": self.max_command_v, "decisions": dict(self.decisions)}


def find_cause(metadata: dict[str, dict[str, str]], derived: dict[str, float], *,
               code: bool = True) -> Cause:
    """The constants and environment of a log's ``metadata`` against this replay's own
    ``derived`` constants and environment; with ``code``, the code version when it
    differs (a ``git`` call: only worth it when the commands differ)."""
    cause = Cause()
    recorded = metadata.get(DERIVED_METADATA)
    if recorded is not None:
        cause.constants = compare(recorded, derived)
    env = metadata.get(ENVIRONMENT_METADATA)
    if env is not None:
        cause.environment = differences(env, environment())
    if code:
        cause.code = _code_difference(metadata.get("hopper-rt", {}))
    return cause


def _code_difference(run: dict[str, str]) -> str | None:
    from hopper_rt import __version__
    from hopper_rt.provenance import git_commit

    recorded = " ".join(x for x in (run.get("version", ""), run.get("git_commit", "")) if x)
    commit = git_commit() if run.get("git_commit") else ""
    here = " ".join(x for x in (__version__, commit) if x)
    return None if recorded == here else f"{recorded or '(unknown)'} -> {here}"
