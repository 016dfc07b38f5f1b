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


def run_against_emulator(cfg: Config, log_path, *, fast: bool = False, faults=()):
    """``execute(run --driver serial)`` for 8 hops against a lockstep board emulator (with
    ``faults``) in a thread of this process, on a fresh pseudo-terminal; the summary.
    The link timeout is generous: this shared VM stalls for up to ~0.4 s at times, and a
    stall longer than the timeout is (rightly) a link-loss fault; lockstep (``fast``), it
    is only a guard: a board silent for 3 s is gone."""
    import os

    from drivers.serial.emulator import BoardEmulator, open_pty
    from hopper_rt.run import RunOptions, execute

    master, name, slave_fd = open_pty()
    try:
        board = BoardEmulator(cfg, master, faults=list(faults))
        with board.run_in_thread():
            return execute(cfg, RunOptions(
                driver="serial", hops=8, demand="0.472", log_path=log_path,
                print_hops=False, fast=fast,
                driver_options={"port": name, "link_timeout_s": 3.0 if fast else 0.5,
                                "stale_age_s": 0.0}))
    finally:
        master.close()
        os.close(slave_fd)
