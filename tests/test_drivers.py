"""Drivers: the backend registry, the lifecycle and safe close, device views, scaling.

Everything runs on the ``mock`` backend; the ``sim`` backend is never imported here.
"""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
import textwrap

import pytest
from hypothesis import given
from hypothesis import strategies as st

import drivers
from drivers import (
    BACKENDS,
    DriverError,
    LifecycleError,
    RawSample,
    UnknownBackendError,
    ValveCommand,
    backend_class,
    backend_names,
    open_backend,
)
from drivers.base import State
from drivers.mock import MockBackend
from drivers.scaling import ScaledSample, Scaling
from hopper_rt.config import load_config

CONFIG = load_config()
SCALING_CFG = CONFIG.rig.scaling
SCALING = Scaling(SCALING_CFG)
SAFE = ValveCommand(0.0, 0.0, False)
EPS = 1e-12  # float slack on top of the quantisation bounds


def mock(**options) -> MockBackend:
    return MockBackend(CONFIG, **options)


def sample(seq: int = 0, hip: int = 0) -> RawSample:
    return RawSample(1000 * seq, seq, hip, -hip, 32768, 2048)


def scaling_with(**encoder) -> Scaling:
    """The default scaling with some encoder fields changed."""
    enc = dataclasses.replace(SCALING_CFG.encoder, **encoder)
    return Scaling(dataclasses.replace(SCALING_CFG, encoder=enc))


# --- registry ----------------------------------------------------------------------------


def test_backend_names_lists_every_registered_backend():
    assert backend_names() == ["mock", "serial", "sim"]
    assert BACKENDS["mock"] == "drivers.mock:MockBackend"
    assert BACKENDS["sim"] == "drivers.sim.backend:SimBackend"


def test_backend_class_imports_its_module_only_when_asked():
    script = textwrap.dedent(
        """
        import sys
        import drivers
        assert "drivers.mock" not in sys.modules
        cls = drivers.backend_class("mock")
        assert cls.__name__ == "MockBackend" and "drivers.mock" in sys.modules
        # The sim's own config table (declarations) comes with the config; its backend
        # and MuJoCo only when the sim is asked for.
        assert "drivers.sim.backend" not in sys.modules and "mujoco" not in sys.modules
        """
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_backend_class_returns_the_registered_class():
    assert backend_class("mock") is MockBackend


def test_unknown_backend_names_the_known_ones():
    with pytest.raises(UnknownBackendError) as info:
        backend_class("foo")
    assert str(info.value) == "unknown driver 'foo'; known: mock, serial, sim"
    assert isinstance(info.value, DriverError)


def test_import_error_of_a_backend_is_wrapped(monkeypatch):
    monkeypatch.setitem(BACKENDS, "ghost", "hopper_no_such_pkg.backend:Ghost")
    with pytest.raises(DriverError) as info:
        backend_class("ghost")
    message = str(info.value)
    assert "'ghost'" in message and "hopper_no_such_pkg" in message
    assert isinstance(info.value.__cause__, ImportError)
    assert not isinstance(info.value, UnknownBackendError)


def test_registered_target_must_be_a_backend(monkeypatch):
    monkeypatch.setitem(BACKENDS, "bogus", "drivers.scaling:Scaling")
    with pytest.raises(DriverError, match="not a Backend class"):
        backend_class("bogus")


def test_open_backend_constructs_but_does_not_configure():
    backend = open_backend("mock", CONFIG, samples=[sample()])
    assert isinstance(backend, MockBackend)
    assert backend.state is State.CREATED
    assert backend.calls == []


def test_package_reexports_the_interface():
    for name in ("Backend", "RawSample", "ValveCommand", "DriverError", "LifecycleError"):
        assert name in drivers.__all__


# --- lifecycle ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("steps", "action", "message"),
    [
        ((), "activate", "mock: cannot activate while created (needs configured)"),
        (("configure",), "configure", "mock: cannot configure while configured (needs created)"),
        (
            ("configure", "activate"),
            "activate",
            "mock: cannot activate while active (needs configured)",
        ),
    ],
)
def test_lifecycle_order_is_enforced(steps, action, message):
    backend = mock()
    for step in steps:
        getattr(backend, step)()
    with pytest.raises(LifecycleError) as info:
        getattr(backend, action)()
    assert str(info.value) == message
    assert backend.calls == list(steps)


@pytest.mark.parametrize("action", ["read", "write", "deactivate"])
def test_tick_calls_need_an_active_backend(action):
    backend = mock()
    backend.configure()
    args = (SAFE,) if action == "write" else ()
    with pytest.raises(LifecycleError) as info:
        getattr(backend, action)(*args)
    assert str(info.value) == f"mock: cannot {action} while configured (needs active)"
    assert backend.calls == ["configure"]


def test_read_after_close_fails():
    backend = mock()
    with backend:
        pass
    with pytest.raises(LifecycleError, match=r"^mock: cannot read while closed \(needs active\)$"):
        backend.read()


def test_context_manager_activates_then_nulls_and_disarms():
    with mock() as backend:
        assert backend.state is State.ACTIVE
        backend.read()
        backend.write(ValveCommand(2.0, -1.0, True))
    assert backend.state is State.CLOSED
    assert backend.commands[-1] == SAFE
    assert backend.last_command == SAFE
    assert backend.calls == [
        "configure", "activate", "read", "write", "write", "deactivate", "close",
    ]


def test_close_after_an_error_in_the_block_still_nulls_and_disarms():
    backend = mock()
    with pytest.raises(RuntimeError, match="controller blew up"), backend:
        backend.write(ValveCommand(5.0, 5.0, True))
        raise RuntimeError("controller blew up")
    assert backend.commands == [ValveCommand(5.0, 5.0, True), SAFE]
    assert backend.state is State.CLOSED
    assert backend.calls[-1] == "close"


def test_close_is_idempotent():
    backend = mock()
    with backend:
        backend.write(ValveCommand(1.0, 1.0, True))
    backend.close()
    backend.close()
    assert backend.commands.count(SAFE) == 1
    assert backend.calls.count("close") == 1


def test_close_of_a_configured_backend_still_sends_the_safe_command():
    backend = mock()
    backend.configure()
    backend.close()
    assert backend.commands == [SAFE]
    assert backend.calls == ["configure", "write", "close"]


def test_close_of_a_never_configured_backend_writes_nothing():
    backend = mock()
    backend.close()
    assert backend.commands == []
    assert backend.calls == ["close"]


def test_deactivate_nulls_and_disarms_and_can_reactivate():
    backend = mock()
    backend.configure()
    backend.activate()
    backend.write(ValveCommand(3.0, -3.0, True))
    backend.deactivate()
    assert backend.state is State.CONFIGURED
    assert backend.commands[-1] == SAFE
    assert backend.calls[-2:] == ["write", "deactivate"]
    backend.activate()
    backend.read()
    backend.close()
    assert backend.commands.count(SAFE) == 2


def test_transport_error_in_read_is_wrapped_with_its_cause():
    backend = mock(fail_on={"read": 3})
    with pytest.raises(DriverError) as info, backend:
        backend.read()
        backend.read()
        backend.read()
    err = info.value
    assert type(err) is DriverError
    assert isinstance(err.__cause__, OSError)
    assert str(err) == "mock: OSError: mock: injected failure of read #3"
    assert backend.calls.count("read") == 3
    assert backend.commands[-1] == SAFE


def test_injected_exception_is_the_cause():
    timeout = TimeoutError("no reply from board")
    backend = mock(fail_on={"read": (1, timeout)})
    with backend, pytest.raises(DriverError, match="TimeoutError: no reply") as info:
        backend.read()
    assert info.value.__cause__ is timeout


def test_failed_write_keeps_the_last_good_command_and_close_still_nulls():
    backend = mock(fail_on={"write": 2})
    with backend:
        backend.write(ValveCommand(1.0, 2.0, True))
        with pytest.raises(DriverError):
            backend.write(ValveCommand(9.0, 9.0, True))
        assert backend.last_command == ValveCommand(1.0, 2.0, True)
    assert backend.commands == [ValveCommand(1.0, 2.0, True), SAFE]


def test_failed_safe_write_on_close_still_releases():
    backend = mock(fail_on={"write": 1})
    backend.configure()
    backend.activate()
    with pytest.raises(DriverError):
        backend.close()
    assert backend.state is State.CLOSED
    assert backend.calls == ["configure", "activate", "write", "deactivate", "close"]


def test_driver_errors_of_a_backend_pass_unwrapped():
    backend = mock(samples=[sample()])
    with backend:
        backend.read()
        with pytest.raises(DriverError, match=r"^mock: no scripted samples left$") as info:
            backend.read()
    assert info.value.__cause__ is None


def test_fail_on_rejects_unknown_hooks():
    with pytest.raises(ValueError, match="unknown hook 'raed'"):
        mock(fail_on={"raed": 1})


# --- mock samples and device views -------------------------------------------------------


def test_scripted_samples_come_back_in_order():
    script = [sample(0, 10), sample(1, 11), sample(2, 12)]
    with mock(samples=iter(script)) as backend:
        assert [backend.read() for _ in script] == script


def test_default_sample_is_the_home_pose_at_the_loop_rate():
    home = CONFIG.rig.home
    period_us = round(1e6 / CONFIG.loop.rate_hz)
    with mock() as backend:
        first, second = backend.read(), backend.read()
    scaled = SCALING.scale(second)
    half_count = SCALING.encoder_lsb_rad / 2
    assert scaled.theta1_rad == pytest.approx(home.hip_rad, abs=half_count)
    assert scaled.theta2_rad == pytest.approx(home.knee_rad, abs=half_count)
    assert scaled.beam_rad == pytest.approx(0.0, abs=1e-12)
    assert scaled.accel_m_s2 == pytest.approx(SCALING_CFG.accel.g_m_s2)
    assert (second.seq - first.seq, second.board_time_us - first.board_time_us) == (1, period_us)


def test_device_views_read_the_latest_sample():
    raw = RawSample(5, 1, 100, -200, 30000, 1500)
    with mock(samples=[raw]) as backend:
        with pytest.raises(LifecycleError, match=r"^mock: no sample read yet$"):
            backend.encoders.counts()
        backend.read()
        assert backend.encoders.counts() == (100, -200)
        assert backend.string_pot.counts() == 30000
        assert backend.accelerometer.counts() == 1500


def test_valve_view_writes_through_the_backend():
    with mock() as backend:
        backend.valves.set(1.5, -2.0, armed=True)
        assert backend.commands[-1] == ValveCommand(1.5, -2.0, True)
        assert backend.last_command == ValveCommand(1.5, -2.0, True)
        backend.valves.null()
        assert backend.commands[-1] == SAFE
    assert backend.calls.count("write") == 3  # set, null, and the one of close()


def test_valve_view_obeys_the_lifecycle():
    with pytest.raises(LifecycleError, match="cannot write while created"):
        mock().valves.set(1.0, 1.0, armed=True)


# --- scaling: known values ---------------------------------------------------------------


def test_scale_known_values():
    raw = RawSample(1_500_000, 7, 4096, -8192, 32768, 2048, status=3)
    assert SCALING.scale(raw) == ScaledSample(
        t_s=1.5,
        seq=7,
        theta1_rad=math.pi / 2,
        theta2_rad=-math.pi,
        beam_rad=0.0,
        accel_m_s2=9.80665,
        status=3,
    )


def test_scale_known_values_at_the_ends_of_the_string_pot():
    assert SCALING.scale(RawSample(0, 0, 0, 0, 0, 0)).beam_rad == pytest.approx(-0.3)
    top = SCALING.scale(RawSample(0, 0, 0, 0, 65535, 0)).beam_rad
    assert top == pytest.approx(0.3 - 0.06 * 10.0 / 65536)


def test_encoder_sign_and_zero():
    scaling = scaling_with(hip_sign=-1, hip_zero_counts=100, knee_zero_counts=-50)
    scaled = scaling.scale(RawSample(0, 0, 100 + 4096, -50 + 4096, 0, 0))
    assert scaled.theta1_rad == -math.pi / 2
    assert scaled.theta2_rad == math.pi / 2
    assert scaling.encoder_counts(-math.pi / 2, math.pi / 2) == (4196, 4046)


def test_inverse_known_values():
    assert SCALING.encoder_counts(math.pi / 2, -math.pi / 2) == (4096, -4096)
    assert SCALING.stringpot_volts(0.0) == 5.0
    assert SCALING.stringpot_volts(0.3) == pytest.approx(10.0)
    assert SCALING.stringpot_counts(5.0) == 32768
    assert SCALING.accel_counts(9.80665) == 2048
    assert SCALING.dac_code(0.0) == 0
    assert SCALING.dac_code(-10.0) == -32768
    assert SCALING.dac_volts(-32768) == -10.0


def test_adc_counts_clamp_to_the_adc_range():
    assert SCALING.stringpot_counts(-1.0) == 0
    assert SCALING.stringpot_counts(11.0) == 65535
    assert SCALING.stringpot_counts(10.0) == 65535


def test_accel_saturates_at_the_device_range():
    assert SCALING.accel_counts(1000.0) == 32767
    assert SCALING.accel_counts(-1000.0) == -32767


def test_dac_clamps_at_its_range():
    assert SCALING.dac_code(12.0) == 32767
    assert SCALING.dac_volts(32767) == pytest.approx(9.9997, abs=1e-4)
    assert SCALING.dac_code(10.0) == 32767
    assert SCALING.dac_code(-12.0) == -32768
    assert SCALING.dac_volts(SCALING.dac_code(-12.0)) == -10.0


# --- scaling: round trips ----------------------------------------------------------------

angles = st.floats(-2 * math.pi, 2 * math.pi)
signs = st.sampled_from([1, -1])
zeros = st.integers(-20000, 20000)


@given(angles, angles, signs, signs, zeros, zeros)
def test_encoder_round_trip_within_half_a_count(t1, t2, hip_sign, knee_sign, hip_z, knee_z):
    scaling = scaling_with(
        hip_sign=hip_sign, knee_sign=knee_sign, hip_zero_counts=hip_z, knee_zero_counts=knee_z
    )
    hip, knee = scaling.encoder_counts(t1, t2)
    assert isinstance(hip, int) and isinstance(knee, int)
    scaled = scaling.scale(RawSample(0, 0, hip, knee, 0, 0))
    half_count = math.pi / SCALING_CFG.encoder.counts_per_rev
    assert abs(scaled.theta1_rad - t1) <= half_count + EPS
    assert abs(scaled.theta2_rad - t2) <= half_count + EPS


def _beam_range() -> tuple[float, float]:
    """Beam angles whose voltage lies inside the ADC's range (either sign of rad_per_volt)."""
    top = 2**SCALING_CFG.stringpot.adc_bits - 1
    ends = sorted(SCALING.scale(RawSample(0, 0, 0, 0, c, 0)).beam_rad for c in (0, top))
    return ends[0], ends[1]


@given(st.floats(*_beam_range()))
def test_beam_round_trip_within_one_adc_lsb(beam):
    counts = SCALING.stringpot_counts(SCALING.stringpot_volts(beam))
    scaled = SCALING.scale(RawSample(0, 0, 0, 0, counts, 0))
    lsb_rad = SCALING.stringpot_lsb_v * abs(SCALING_CFG.stringpot.rad_per_volt)
    assert abs(scaled.beam_rad - beam) <= lsb_rad + EPS


accel_limit = SCALING_CFG.accel.range_counts * SCALING.accel_lsb_m_s2


@given(st.floats(-accel_limit, accel_limit))
def test_accel_round_trip_within_half_a_count(a):
    scaled = SCALING.scale(RawSample(0, 0, 0, 0, 0, SCALING.accel_counts(a)))
    assert abs(scaled.accel_m_s2 - a) <= SCALING.accel_lsb_m_s2 / 2 + EPS


@given(st.floats(-10.0, 10.0))
def test_dac_round_trip_within_one_lsb(volts):
    assert abs(SCALING.dac_volts(SCALING.dac_code(volts)) - volts) <= SCALING.dac_lsb_v + EPS


@given(st.floats(allow_nan=False))
def test_dac_code_is_always_in_range(volts):
    assert -(2**15) <= SCALING.dac_code(volts) <= 2**15 - 1


@given(st.integers(-(2**15), 2**15 - 1))
def test_dac_code_round_trip_is_exact(code):
    assert SCALING.dac_code(SCALING.dac_volts(code)) == code


def test_failed_activate_on_entry_still_closes_safely():
    backend = mock(fail_on={"activate": 1})
    with pytest.raises(DriverError, match="OSError"), backend:
        pass  # never reached
    assert backend.state is State.CLOSED
    assert backend.commands == [SAFE]
    assert backend.calls == ["configure", "activate", "write", "close"]


def test_error_in_block_survives_a_failing_close():
    backend = mock(fail_on={"close": 1})
    with pytest.raises(RuntimeError, match=r"^boom") as info, backend:
        raise RuntimeError("boom")
    assert any("closing the mock backend failed" in note for note in info.value.__notes__)
    assert backend.commands[-1] == SAFE


# --- backends of other packages, by entry point (issue 26, item 1) ---------------------

THIRD_PARTY = '''
"""A backend of another package: the mock at rest, under its own name."""
from drivers.mock import MockBackend


class RestingRig(MockBackend):
    name = "resting"
'''


def _third_party(tmp_path):
    """A distribution on ``tmp_path`` (what pip would install) that registers the backend
    ``resting`` in the entry-point group; only its metadata says so."""
    (tmp_path / "resting_rig.py").write_text(THIRD_PARTY)
    info = tmp_path / "resting_rig-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: resting-rig\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(
        "[hopper_rt.backends]\nresting = resting_rig:RestingRig\n"
        "sim = resting_rig:RestingRig\n")  # a built-in's name: not taken
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(tmp_path), os.environ.get("PYTHONPATH", "")]))
    return env


def test_a_backend_of_another_package_is_registered_by_its_entry_point(tmp_path):
    """Before: a new backend had to be added to BACKENDS and RIG_BACKENDS here."""
    env = _third_party(tmp_path)
    out = subprocess.run(
        [sys.executable, "-c", "import drivers; print(drivers.BACKENDS['resting'], "
         "drivers.BACKENDS['sim'], drivers.RIG_BACKENDS)"],
        env=env, capture_output=True, text=True, timeout=120, check=True).stdout
    assert out.split(maxsplit=2) == ["resting_rig:RestingRig", "drivers.sim.backend:SimBackend",
                                     "('sim', 'serial', 'resting')\n"]


def test_hopper_rt_run_drives_a_backend_of_another_package(tmp_path):
    env = _third_party(tmp_path)
    cfg = tmp_path / "rest.toml"  # the mock repeats exact codes: no frozen-sensor checks
    cfg.write_text("[safety]\nanalog_freeze_s = 0.0\nencoder_freeze_s = 0.0\n")
    log = tmp_path / "rest.mcap"
    done = subprocess.run(
        [sys.executable, "-m", "hopper_rt", "run", "--driver", "resting", "--duration", "0.3",
         "--config", str(cfg), "--log", str(log)],
        env=env, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "driver resting" in done.stdout
    from hopper_rt.mcaplog import log_info

    info = log_info(log)
    assert info.complete and info.driver == "resting" and info.topics["/command"] >= 290
