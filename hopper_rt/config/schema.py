"""The configuration tree: one frozen dataclass per TOML table.

Field declarations carry type, range and unit (see :mod:`hopper_rt.config.fields`); the
values, defaults included, come from the TOML files in ``configs/``. A dataclass may add
cross-field rules in ``problems()``, which yields ``(field_name, message)`` pairs.

The tables are declared by subject in :mod:`~hopper_rt.config.schema_paper`,
:mod:`~hopper_rt.config.schema_rig`, the backends' own :mod:`drivers.sim.settings` and
:mod:`drivers.serial.settings`,
:mod:`~hopper_rt.config.schema_control` and :mod:`~hopper_rt.config.schema_run`; this
module holds the root, :class:`Config`, and re-exports every table's class (import them
from here).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from drivers.serial.settings import SerialConfig
from drivers.sim.settings import (
    MAX_PHYSICS_DT_S,
    CylinderConfig,
    CylinderMountConfig,
    GroundPresetConfig,
    HydraulicsConfig,
    SimBeamConfig,
    SimConfig,
    SimFootConfig,
    SimGroundConfig,
    SimNoiseConfig,
    ValveConfig,
)
from hopper_rt.config.schema_control import (
    ControllerConfig,
    EstimatorConfig,
    FlightConfig,
    HopConfig,
    LookupConfig,
    ModelConfig,
    PhaseConfig,
    SafetyConfig,
    StanceConfig,
)
from hopper_rt.config.schema_paper import (
    CompliantConfig,
    Fig3Config,
    Fig5Config,
    Fig6Config,
    GroundChangeConfig,
    GroundConfig,
    GroundsConfig,
    MasslessConfig,
    PaperConfig,
)
from hopper_rt.config.schema_rig import (
    AccelScaling,
    DacScaling,
    EncoderScaling,
    FootConfig,
    GeometryConfig,
    HomeConfig,
    MassConfig,
    RigConfig,
    ScalingConfig,
    StringPotScaling,
)
from hopper_rt.config.schema_run import LogConfig, LoopConfig, RunConfig

__all__ = [
    "MAX_PHYSICS_DT_S",
    "AccelScaling",
    "CompliantConfig",
    "Config",
    "ControllerConfig",
    "CylinderConfig",
    "CylinderMountConfig",
    "DacScaling",
    "EncoderScaling",
    "EstimatorConfig",
    "Fig3Config",
    "Fig5Config",
    "Fig6Config",
    "FlightConfig",
    "FootConfig",
    "GeometryConfig",
    "GroundChangeConfig",
    "GroundConfig",
    "GroundPresetConfig",
    "GroundsConfig",
    "HomeConfig",
    "HopConfig",
    "HydraulicsConfig",
    "LogConfig",
    "LookupConfig",
    "LoopConfig",
    "MassConfig",
    "MasslessConfig",
    "ModelConfig",
    "PaperConfig",
    "PhaseConfig",
    "RigConfig",
    "RunConfig",
    "SafetyConfig",
    "ScalingConfig",
    "SerialConfig",
    "SimBeamConfig",
    "SimConfig",
    "SimFootConfig",
    "SimGroundConfig",
    "SimNoiseConfig",
    "StanceConfig",
    "StringPotScaling",
    "ValveConfig",
]


@dataclass(frozen=True)
class Config:
    """The whole resolved configuration."""

    paper: PaperConfig
    rig: RigConfig
    sim: SimConfig
    loop: LoopConfig
    estimator: EstimatorConfig
    controller: ControllerConfig
    safety: SafetyConfig
    serial: SerialConfig
    run: RunConfig
    log: LogConfig
    #: ``[backends.NAME]``: the tables of backends that declare their own
    #: (:attr:`drivers.base.Backend.settings_type`), as read; each backend's dataclass
    #: validates its table when the backend is opened (``drivers.open_backend``).
    backends: dict[str, dict[str, Any]] = field(default_factory=dict)
