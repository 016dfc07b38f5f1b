"""Default configuration files, shipped in the wheel as ``hopper_rt.configs``."""
