"""Configuration: TOML files validated into frozen dataclasses.

>>> from hopper_rt.config import load_config
>>> cfg = load_config()            # the shipped defaults
>>> cfg.paper.massless.zeta
0.1
"""

from hopper_rt.config.loader import (
    config_from_text,
    config_to_dict,
    dump_config,
    load_config,
    with_overrides,
)
from hopper_rt.config.schema import Config

__all__ = ["Config", "config_from_text", "config_to_dict", "dump_config", "load_config",
           "with_overrides"]
