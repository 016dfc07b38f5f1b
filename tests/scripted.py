"""Helpers for tests that feed the controller scripted, noise-free samples."""

from __future__ import annotations

import dataclasses

from hopper_rt.config import load_config
from hopper_rt.config.schema import Config


def without_freeze_checks(cfg: Config) -> Config:
    """``cfg`` with the frozen-sensor checks off: scripted samples repeat exact codes that
    a real sensor's noise never would (the checks have tests of their own)."""
    safety = dataclasses.replace(cfg.safety, analog_freeze_s=0.0, encoder_freeze_s=0.0)
    return dataclasses.replace(cfg, safety=safety)


SCRIPTED_CONFIG = without_freeze_checks(load_config())


def with_law(cfg: Config, law: str) -> Config:
    """``cfg`` with the hop law ``law`` (``paper`` or ``model``)."""
    hop = dataclasses.replace(cfg.controller.hop, law=law)
    return dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, hop=hop))
