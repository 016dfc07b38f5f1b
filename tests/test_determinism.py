"""Replay is bit for bit on any machine: what proves it on one.

- The steady Kalman gain, the one start-up constant that came from LAPACK, is now closed
  form: within an ulp of an 80-digit Riccati iteration (SciPy's was thousands off).
- The model law's arithmetic gives the same bits under every Python found here (3.11,
  3.12, 3.13: the builtin ``sum()`` became compensated in 3.12).
- A log recorded here replays identical under other OpenBLAS kernel sets and with numpy's
  SIMD dispatch narrowed, in subprocesses (stand-ins for another CPU).
- A replay that differs says how: the constant, the environment, the volts, the decisions;
  a log without the records says what it cannot check.
- Importing replay loads no SciPy, matplotlib or MuJoCo.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import sys
from decimal import Decimal, getcontext
from pathlib import Path

import pytest

import hopper_rt.control.estimator as estimator
from hopper_rt.config import load_config
from hopper_rt.control import quadratic
from hopper_rt.control.estimator import steady_kalman_gain
from hopper_rt.run import RunOptions, execute
from replay import replay

ROOT = Path(__file__).resolve().parents[1]
QUADRATIC = ROOT / "hopper_rt" / "control" / "quadratic.py"


def _ulps(x: float, exact: Decimal) -> Decimal:
    """How far ``x`` is from ``exact``, in units in the last place of ``x``."""
    (bits,) = struct.unpack("<q", struct.pack("<d", x))
    (next_bits,) = struct.unpack("<d", struct.pack("<q", bits + 1))
    return abs(Decimal(x) - exact) / (Decimal(next_bits) - Decimal(x))


def _riccati_gain(dt: float, accel_sd: float, height_sd: float) -> tuple[Decimal, Decimal]:
    """The steady gain by iterating the Riccati equation in 80-digit decimals until the
    a-priori covariance stops moving (independent of the closed form)."""
    getcontext().prec = 80
    dt, sa, sz = Decimal(dt), Decimal(accel_sd), Decimal(height_sd)
    q11, q12, q22 = dt**4 / 4 * sa * sa, dt**3 / 2 * sa * sa, dt * dt * sa * sa
    r = sz * sz
    p11, p12, p22 = r, Decimal(0), Decimal(1)
    for _ in range(200_000):
        k1, k2 = p11 / (p11 + r), p12 / (p11 + r)
        m11, m12, m22 = p11 - k1 * p11, p12 - k1 * p12, p22 - k2 * p12
        n11 = m11 + 2 * dt * m12 + dt * dt * m22 + q11
        n12, n22 = m12 + dt * m22 + q12, m22 + q22
        done = abs(n11 - p11) <= p11 * Decimal("1e-60") and abs(n12 - p12) <= abs(
            p12) * Decimal("1e-60")
        p11, p12, p22 = n11, n12, n22
        if done:
            break
    else:
        raise AssertionError("the Riccati iteration did not converge")
    return p11 / (p11 + r), p12 / (p11 + r)


def test_the_default_steady_gain_is_within_an_ulp_of_an_80_digit_riccati_iteration():
    kz, kv = steady_kalman_gain(0.001, 0.5, 3.0e-4)
    ref_z, ref_v = _riccati_gain(0.001, 0.5, 3.0e-4)
    assert _ulps(kz, ref_z) < 1 and _ulps(kv, ref_v) < 1, (
        float(_ulps(kz, ref_z)), float(_ulps(kv, ref_v)))


def _exact_closed_form(dt: float, accel_sd: float, height_sd: float) -> tuple[Decimal, Decimal]:
    """The alpha-beta gains in 80-digit decimals (the maths the Riccati test confirms)."""
    getcontext().prec = 80
    dt, sa, sz = Decimal(dt), Decimal(accel_sd), Decimal(height_sd)
    lam = sa * dt * dt / sz
    d = 2 * lam / ((lam * (lam + 8)).sqrt() + lam)
    return d * (2 - d), 2 * d * d / dt


def test_the_closed_form_is_the_riccati_equations_fixed_point_elsewhere_too():
    for args in ((0.0005, 2.0, 1e-4), (0.001, 100.0, 1e-7)):
        for closed, iterated in zip(_exact_closed_form(*args), _riccati_gain(*args),
                                    strict=True):
            assert abs(closed - iterated) <= abs(iterated) * Decimal("1e-50")


@pytest.mark.parametrize("dt, accel_sd, height_sd", [
    (0.001, 100.0, 1e-7),  # the widest tracking index the config allows
    (0.002, 1e-2, 0.01),  # a slow, smooth filter
    (0.0005, 2.0, 1e-4),
    (0.01, 1e-4, 0.1),  # the narrowest
])
def test_the_steady_gain_is_within_8_ulps_over_the_configs_range(dt, accel_sd, height_sd):
    """Eight rounded operations: a few ulps at worst (6.9 in k_v over 20,000 random points
    of the config's ranges), where SciPy's solver was thousands off."""
    kz, kv = steady_kalman_gain(dt, accel_sd, height_sd)
    ref_z, ref_v = _exact_closed_form(dt, accel_sd, height_sd)
    assert _ulps(kz, ref_z) <= 8 and _ulps(kv, ref_v) <= 8, (
        float(_ulps(kz, ref_z)), float(_ulps(kv, ref_v)))


# --- the model law's arithmetic on every Python ------------------------------------------

#: Run under another interpreter with only the standard library: the quadratic module by
#: path, 60 anchored updates and a fit on seeded points; prints every coefficient's hex.
_MODEL_SCRIPT = """
import importlib.util, random, sys
spec = importlib.util.spec_from_file_location("quadratic", sys.argv[1])
q = importlib.util.module_from_spec(spec)
spec.loader.exec_module(q)
rng = random.Random(23)
knot = q.knot_of(4.25, 5.75)  # the hinge at V_c = 0 of the default limits
est = q.AnchoredEstimator((0.45, 0.1, 0.16, -0.04, -0.006, 0.013, -0.08), 0.02, 0.003, 0.9,
                          3.0, knot)
out = []
for _ in range(60):
    u, z = rng.uniform(-1, 1), rng.uniform(-1, 1)
    y = est.predict(u, z) + rng.gauss(0.0, 0.004) + (0.05 if rng.random() < 0.05 else 0.0)
    out.append(est.update(u, z, y).hex())
    out.extend(c.hex() for c in est.theta)
points = [(rng.uniform(-1, 1), rng.uniform(-1, 1)) for _ in range(40)]
out.extend(c.hex() for c in q.fit(points, [rng.uniform(0.3, 0.6) for _ in points], knot))
out.extend(str(x) for x in q.solve_u(est.theta, 0.1, 0.42, knot))
print(" ".join(out))
"""


def _pythons() -> list[str]:
    """Every CPython 3.11+ interpreter found here: the one running, Debian's, pyenv's."""
    found = {sys.executable}
    candidates = ["/usr/bin/python3.11", "/usr/bin/python3.12", "/usr/bin/python3.13"]
    pyenv = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"
    if pyenv.is_dir():
        candidates += [str(p / "bin" / "python3") for p in sorted(pyenv.iterdir())]
    for c in candidates:
        if not Path(c).is_file():
            continue
        version = subprocess.run([c, "-c", "import sys; print(sys.version_info >= (3, 11))"],
                                 capture_output=True, text=True, check=False)
        if version.stdout.strip() == "True":
            found.add(c)
    return sorted(found)


def _model_bits(python: str) -> list[str]:
    out = subprocess.run([python, "-I", "-c", _MODEL_SCRIPT, str(QUADRATIC)],
                         capture_output=True, text=True, check=True, timeout=120)
    return out.stdout.split()


def test_the_model_law_gives_the_same_bits_on_every_python_found():
    pythons = _pythons()
    versions = {p: subprocess.run([p, "-c", "import platform; print(platform.python_version())"],
                                  capture_output=True, text=True, check=True).stdout.strip()
                for p in pythons}
    if len({v[:4] for v in versions.values()}) < 2:
        pytest.skip(f"only one Python minor version found ({sorted(versions.values())}): "
                    "nothing to compare across")
    here = _model_bits(sys.executable)
    assert len(here) == 60 * (1 + 7) + 7 + 2  # weights and coefficients, the fit, a solve
    for python in pythons:
        assert _model_bits(python) == here, f"{python} ({versions[python]}) differs"


def test_the_inner_products_are_the_order_of_python_311s_sum():
    """``dot`` adds left to right from 0.0 (3.11's ``sum()``), not compensated (3.12's):
    terms chosen so that the two differ."""
    xs, ys = (1e16, 1.0, -1e16, 1.0), (1.0, 1.0, 1.0, 1.0)
    assert quadratic.dot(xs, ys) == ((0.0 + 1e16) + 1.0 - 1e16) + 1.0 == 1.0
    assert quadratic.dot((), ()) == 0.0


# --- replay under other kernels, and what a differing replay says ------------------------


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """A model-law run with random demands (touchdowns, refits, saturations)."""
    path = tmp_path_factory.mktemp("determinism") / "run.mcap"
    execute(load_config(), RunOptions(driver="sim", fast=True, hops=16, seed=5,
                                      demand="random:0.38:0.57", log_path=path,
                                      print_hops=False))
    return path


def _numpy_dispatch() -> str:
    """numpy's dispatched SIMD targets enabled on this CPU (to disable them all)."""
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # numpy 1.x
        from numpy.core import _multiarray_umath as umath
    return " ".join(t for t in umath.__cpu_dispatch__ if umath.__cpu_features__.get(t))


def _cli_replay(log: Path, **env) -> dict:
    exe = shutil.which("hopper-rt", path=str(Path(sys.executable).parent)) or "hopper-rt"
    out = subprocess.run([exe, "replay", str(log), "--json"], capture_output=True, text=True,
                         env={**os.environ, **env}, timeout=300, check=False)
    assert out.returncode == 0, out.stderr + out.stdout
    return json.loads(out.stdout)


@pytest.mark.parametrize("env", [
    {"OPENBLAS_CORETYPE": "Sandybridge"},
    {"OPENBLAS_CORETYPE": "Prescott"},
    {"NPY_DISABLE_CPU_FEATURES": "dispatched"},
], ids=["sandybridge", "prescott", "numpy-baseline-simd"])
def test_a_log_replays_identical_under_other_kernels(recorded, env):
    if env.get("NPY_DISABLE_CPU_FEATURES") == "dispatched":
        env = {"NPY_DISABLE_CPU_FEATURES": _numpy_dispatch()}
        if not env["NPY_DISABLE_CPU_FEATURES"]:
            pytest.skip("numpy dispatches no SIMD target beyond its baseline on this CPU")
    report = _cli_replay(recorded, **env)
    assert report["identical"] and report["ticks"] > 5000, report["first_diff"]
    assert report["cause"]["checked"] and report["cause"]["constants"] == []
    changed = [e for e in report["cause"]["environment"] if e.split(":")[0] in env]
    assert changed, report["cause"]["environment"]  # the subprocess did run other kernels


def test_a_differing_constant_is_named_with_its_ulps(recorded, monkeypatch):
    # 16 ulps: since touchdowns are dated at their onset (the last flight samples, where
    # the filter's innovations are small), a gain 1 ulp off moves no command of this run.
    original = estimator.steady_kalman_gain

    def ulps_off(*args):
        kz, kv = original(*args)
        (bits,) = struct.unpack("<q", struct.pack("<d", kv))
        return kz, struct.unpack("<d", struct.pack("<q", bits + 16))[0]

    monkeypatch.setattr(estimator, "steady_kalman_gain", ulps_off)
    r = replay(recorded)
    assert not r.identical
    assert [(d.name, d.ulps) for d in r.cause.constants] == [("estimator.k_v_per_s", 16)]
    assert 0.0 < r.cause.max_command_v < 1e-9
    lines = r.lines()
    assert lines[2].startswith("cause: start-up constants differ: estimator.k_v_per_s ")
    assert "(16 ulps)" in lines[2] and "V;" in lines[2]
    assert r.as_dict()["cause"]["constants"][0]["ulps"] == 16


def test_a_changed_decision_is_counted(recorded, monkeypatch):
    """A V_c limit 4 V lower saturates other hops: a decision (open loop, the touchdowns
    stay where the recorded accelerometer put them). The override also keeps every
    flight at the home pose: a retraction the recording did not make drives the knee
    valve while the recorded encoder stays put, which the freeze watch rightly faults."""
    import replay.engine as engine

    real = engine.HopperController

    def lower_limit(cfg, *args, **kw):
        import dataclasses
        hop = dataclasses.replace(cfg.controller.hop, v_c_max_v=cfg.controller.hop.v_c_max_v
                                  - 4.0)
        model = dataclasses.replace(cfg.controller.model, retract_max_m=0.0)
        controller = dataclasses.replace(cfg.controller, hop=hop, model=model)
        return real(dataclasses.replace(cfg, controller=controller), *args, **kw)

    monkeypatch.setattr(engine, "HopperController", lower_limit)
    r = replay(recorded)
    assert not r.identical
    assert r.cause.max_command_v > 0.1
    assert r.cause.decisions["saturations"] > 0 and r.cause.decisions["phase_switches"] == 0
    assert "decisions changed:" in r.lines()[2] and "saturations" in r.lines()[2]


def test_an_environment_difference_is_named(recorded, monkeypatch):
    import replay.cause as cause

    real = cause.environment
    monkeypatch.setattr(cause, "environment", lambda: {**real(), "cpu": "Another CPU"})
    r = replay(recorded)
    assert r.identical  # the arithmetic does not depend on it
    assert any(e.startswith("cpu: ") and e.endswith(" -> Another CPU")
               for e in r.cause.environment)


def test_a_log_without_the_records_replays_and_says_what_it_cannot_check(tmp_path,
                                                                        monkeypatch):
    import hopper_rt.run as run

    monkeypatch.setattr(run, "replay_records", lambda controller: {})
    path = tmp_path / "old.mcap"
    execute(load_config(), RunOptions(driver="sim", fast=True, hops=6, seed=2, demand="0.47",
                                      log_path=path, print_hops=False))
    r = replay(path)
    assert r.identical and not r.cause.checked
    assert r.lines()[1] == ("note: this log records no start-up constants or environment "
                            "(made before hopper-rt recorded them): a difference cannot be "
                            "traced to them")
    assert r.as_dict()["cause"]["constants"] is None


def test_the_log_records_the_environment_and_the_constants(recorded):
    from hopper_rt.mcaplog import log_info

    meta = log_info(recorded).metadata
    env = meta["environment"]
    assert env["python"].split()[0] == ".".join(map(str, sys.version_info[:3]))
    assert {"numpy", "scipy", "mujoco", "hopper-rt", "libc", "cpu", "simd", "blas"} <= set(env)
    derived = meta["derived"]
    kz, kv = steady_kalman_gain(0.001, 0.5, 3.0e-4)
    assert derived["estimator.k_z"] == kz.hex() and derived["estimator.k_v_per_s"] == kv.hex()
    assert {"envelope.lo_s", "leg.zvd.a0", "model.period.prior.0"} <= set(derived)


def test_replay_imports_no_scipy_matplotlib_or_mujoco():
    code = ("import sys; from hopper_rt.cli import main; import replay.engine; "
            "print(sorted({m.split('.')[0] for m in sys.modules} "
            "& {'scipy', 'matplotlib', 'mujoco'}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]"
