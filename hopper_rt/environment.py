"""What a replay's bits could depend on: the machine, the libraries and their kernels.

:func:`environment` is the log's ``environment`` metadata record (written by ``run`` and
``calibrate``), and replay compares it with its own to say, when a command differs, what
differs between the recording machine and this one (:func:`differences`).

The controller's arithmetic is written so that none of these should matter (IEEE 754
``+ - × ÷ √`` in a fixed order; ``docs/architecture.md``, "Determinism"), except the C
library's ``sin``, ``cos``, ``asin``, ``acos``, ``atan2`` and ``exp``, which IEEE 754 does
not require to be correctly rounded: a different libc may differ in their last bit. The
BLAS kernel set and numpy's SIMD targets are recorded because they are what changes
between two CPUs, and a difference there that changes bits would be a bug to report.

Everything here is read without importing numpy, SciPy or MuJoCo (versions from the names
of the installed distributions' ``.dist-info`` folders, without ``importlib.metadata``'s
imports), except the BLAS kernel set, read only when numpy is already imported (a run
imports it; replay must stay light).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import platform
import sys

__all__ = ["ENVIRONMENT_METADATA", "differences", "environment"]

ENVIRONMENT_METADATA = "environment"  #: the log's metadata record of :func:`environment`

#: CPU flags that decide which SIMD kernels numpy and OpenBLAS pick.
_SIMD_FLAGS = ("sse2", "sse4_2", "avx", "avx2", "fma", "avx512f", "avx512dq", "avx512bw",
               "avx512vl", "avx512_fp16", "asimd", "sve")
_PACKAGES = ("hopper-rt", "numpy", "scipy", "mujoco")
#: Environment variables that change the kernels chosen (recorded when set).
_KERNEL_VARIABLES = ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES", "NPY_ENABLE_CPU_FEATURES")


def environment() -> dict[str, str]:
    """The record: ``python``, one key per package version, ``libc``, ``machine``,
    ``cpu``, ``simd``, ``blas``, ``numpy_simd`` and the kernel variables that are set."""
    env = {"python": f"{platform.python_version()} {platform.python_implementation()}"}
    versions = _installed_versions()
    for name in _PACKAGES:
        env[name] = versions.get(name.replace("-", "_"), "not installed")
    env["libc"] = _libc()
    env["machine"] = platform.machine()
    cpu, flags = _cpuinfo()
    env["cpu"] = cpu
    env["simd"] = ",".join(f for f in _SIMD_FLAGS if f in flags)
    env["blas"] = _blas()
    env["numpy_simd"] = _numpy_simd()
    for name in _KERNEL_VARIABLES:
        if name in os.environ:
            env[name] = os.environ[name]
    return env


def _installed_versions() -> dict[str, str]:
    """Each distribution's version by its normalised name (``hopper_rt``), from the first
    ``NAME-VERSION.dist-info`` folder on ``sys.path`` (the one an import finds)."""
    versions: dict[str, str] = {}
    for folder in sys.path:
        with contextlib.suppress(OSError):
            for entry in os.listdir(folder or "."):
                if entry.endswith(".dist-info") and "-" in entry:
                    name, _, version = entry[:-len(".dist-info")].partition("-")
                    versions.setdefault(name.lower().replace("-", "_").replace(".", "_"),
                                        version)
    return versions


def differences(recorded: dict[str, str], here: dict[str, str]) -> list[str]:
    """``"key: recorded -> here"`` for each field that differs (a field missing on one
    side counts)."""
    keys = [*recorded, *(k for k in here if k not in recorded)]
    return [f"{k}: {recorded.get(k, '(none)')} -> {here.get(k, '(none)')}"
            for k in keys if recorded.get(k) != here.get(k)]


def _libc() -> str:
    """The C library the process runs on: glibc's own word (``os.confstr``), else what
    ``platform`` finds in the interpreter's binary."""
    with contextlib.suppress(ValueError, OSError, AttributeError):
        running = os.confstr("CS_GNU_LIBC_VERSION")
        if running:
            return running
    libc, version = platform.libc_ver()
    return f"{libc} {version}".strip() or "unknown"


def _cpuinfo() -> tuple[str, set[str]]:
    """The CPU's model name and flags, from ``/proc/cpuinfo`` (Linux; else the platform's
    word, which may cost a subprocess, and no flags)."""
    model, flags = "", set()
    with contextlib.suppress(OSError), open("/proc/cpuinfo", encoding="utf-8",
                                            errors="replace") as fh:
        for line in fh:
            key, _, value = line.partition(":")
            key = key.strip()
            if key in ("model name", "Model") and not model:
                model = value.strip()
            elif key in ("flags", "Features") and not flags:
                flags = set(value.split())
            if flags and model:
                break
    return model or platform.processor() or "unknown", flags


def _blas() -> str:
    """OpenBLAS's version and the kernel set it picked at run time, when numpy is
    imported and uses OpenBLAS; else what is known."""
    if "numpy" not in sys.modules:
        return "not loaded"
    library = _loaded_library("openblas")
    if library is None:
        return "not OpenBLAS"
    try:
        lib = ctypes.CDLL(library)
    except OSError:
        return "OpenBLAS (unreadable)"
    config, core = "", ""
    for prefix, suffix in (("scipy_", "64_"), ("", "64_"), ("", "")):
        get_config = getattr(lib, f"{prefix}openblas_get_config{suffix}", None)
        get_core = getattr(lib, f"{prefix}openblas_get_corename{suffix}", None)
        if get_config is not None and get_core is not None:
            get_config.restype = get_core.restype = ctypes.c_char_p
            config, core = get_config().decode(), get_core().decode()
            break
    version = config.split("  ")[0] if config else "OpenBLAS"
    return f"{version}, {core or 'unknown'} kernels"


def _loaded_library(fragment: str) -> str | None:
    """The path of a loaded shared library whose name holds ``fragment``."""
    with contextlib.suppress(OSError), open("/proc/self/maps", encoding="utf-8") as fh:
        for line in fh:
            path = line.rsplit(" ", 1)[-1].strip()
            if fragment in os.path.basename(path).lower():
                return path
    return None


def _numpy_simd() -> str:
    """numpy's SIMD targets enabled at run time (its baseline and dispatched ones), when
    numpy is imported."""
    numpy = sys.modules.get("numpy")
    if numpy is None:
        return "not loaded"
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # numpy 1.x
        try:
            from numpy.core import _multiarray_umath as umath
        except ImportError:
            return "unknown"
    features = getattr(umath, "__cpu_features__", {})
    targets = [*getattr(umath, "__cpu_baseline__", ()), *getattr(umath, "__cpu_dispatch__", ())]
    return ",".join(t for t in targets if features.get(t))
