"""The example backend outside the package (``examples/backend-skeleton``, a recorded
log played back as a rig) passes the contract kit and runs ``hopper-rt run --driver
replay-rig`` through its entry point, registered by its own pyproject's metadata alone."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from drivers.errors import DriverError
from drivers.testing import CONTRACT, check_contract
from hopper_rt.config import load_config
from hopper_rt.mcaplog import read_messages

ROOT = Path(__file__).resolve().parents[1]
SKELETON = ROOT / "examples" / "backend-skeleton"
SAMPLE = ROOT / "logs" / "sample.mcap"
CONFIG = load_config()


@pytest.fixture(scope="module")
def replay_rig():
    sys.path.insert(0, str(SKELETON))
    try:
        import replay_rig

        yield replay_rig
    finally:
        sys.path.remove(str(SKELETON))


def _rig(module, **settings):
    return module.ReplayRig(CONFIG, settings=module.ReplayRigSettings(**settings))


@pytest.mark.parametrize("rule", list(CONTRACT))
def test_the_skeleton_keeps_the_contract(rule, replay_rig):
    check_contract(lambda: _rig(replay_rig, log=str(SAMPLE)), rule)


def test_it_plays_the_recorded_samples_back_bit_for_bit(replay_rig):
    recorded = [m for _, _, m in read_messages(SAMPLE, topics=("/sensors/raw",))][:50]
    with _rig(replay_rig, log=str(SAMPLE)) as rig:
        played = [rig.read() for _ in recorded]
    assert [(s.board_time_us, s.seq, s.hip_counts, s.knee_counts, s.stringpot_counts,
             s.accel_counts) for s in played] == [
        (m["board_time_us"], m["seq"], m["hip_counts"], m["knee_counts"],
         m["stringpot_counts"], m["accel_counts"]) for m in recorded]


def test_the_end_of_the_log_is_a_fault_unless_it_repeats(replay_rig):
    with _rig(replay_rig, log=str(SAMPLE)) as rig:
        count = len(rig._samples)
        for _ in range(count):
            rig.read()
        with pytest.raises(DriverError, match=f"the log's {count} samples ended"):
            rig.read()
    with _rig(replay_rig, log=str(SAMPLE), repeat=True) as rig:
        last = [rig.read() for _ in range(count)][-1]
        again = rig.read()
    assert again.board_time_us > last.board_time_us and again.seq == last.seq + 1
    assert again.hip_counts == rig._samples[0].hip_counts


def test_no_log_or_a_log_without_samples_is_one_line(replay_rig, tmp_path):
    with pytest.raises(DriverError, match=r"^replay-rig: name the recorded log: "
                                          r"--driver-option log=RUN\.mcap or log in "):
        _rig(replay_rig)
    text = tmp_path / "notes.txt"
    text.write_text("not a log\n")
    with pytest.raises(DriverError, match="not an MCAP file"):
        _rig(replay_rig, log=str(text)).__enter__()


def _installed(tmp_path: Path) -> dict:
    """What ``pip install examples/backend-skeleton`` leaves for importlib.metadata: its
    dist-info with the entry points its pyproject declares, the module on the path."""
    project = tomllib.loads((SKELETON / "pyproject.toml").read_text())["project"]
    info = tmp_path / f"{project['name'].replace('-', '_')}-{project['version']}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {project['name']}\n"
                                   f"Version: {project['version']}\n")
    points = project["entry-points"]["hopper_rt.backends"]
    (info / "entry_points.txt").write_text("[hopper_rt.backends]\n" + "".join(
        f"{name} = {target}\n" for name, target in points.items()))
    return dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(tmp_path), str(SKELETON), os.environ.get("PYTHONPATH", "")]))


def test_hopper_rt_run_drives_it_through_its_entry_point(tmp_path):
    log = tmp_path / "dry.mcap"
    done = subprocess.run(
        [sys.executable, "-m", "hopper_rt", "run", "--driver", "replay-rig",
         "--driver-option", f"log={SAMPLE}", "--fast", "--duration", "4", "--json",
         "--config", str(SKELETON / "dry-run.toml"), "--log", str(log)],
        env=_installed(tmp_path), capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["driver"] == "replay-rig" and summary["ticks"] == 4000
    assert summary["hops"] >= 6  # the recording's hops: 13 in its 6 s
    played = [m["seq"] for _, _, m in read_messages(log, topics=("/sensors/raw",))]
    recorded = [m["seq"] for _, _, m in read_messages(SAMPLE, topics=("/sensors/raw",))]
    assert played == recorded[:4000]


def test_without_the_dry_run_overlay_the_safety_net_stops_it(tmp_path):
    """The recorded leg does not answer the commands: the frozen-encoder rule sees that,
    and the run ends in the safe state with its log finished."""
    log = tmp_path / "wet.mcap"
    done = subprocess.run(
        [sys.executable, "-m", "hopper_rt", "run", "--driver", "replay-rig",
         "--driver-option", f"log={SAMPLE}", "--fast", "--duration", "4",
         "--log", str(log)],
        env=_installed(tmp_path), capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 1
    assert "sensor frozen" in done.stderr and "valves nulled and disarmed" in done.stderr
    from hopper_rt.mcaplog import log_info

    assert log_info(log).complete


def _run(tmp_path, *args):
    return subprocess.run(
        [sys.executable, "-m", "hopper_rt", "run", "--driver", "replay-rig", "--fast", *args],
        env=_installed(tmp_path), capture_output=True, text=True, timeout=300, cwd=tmp_path)


def test_its_own_table_in_the_config_sets_what_driver_options_can(tmp_path):
    """[backends.replay-rig] in a --config file, validated by the backend's dataclass:
    here the log played twice over (the sample's 6 s, in an 8 s run)."""
    overlay = tmp_path / "rig.toml"
    overlay.write_text((SKELETON / "dry-run.toml").read_text()
                       + f'\n[backends.replay-rig]\nlog = "{SAMPLE}"\nrepeat = true\n')
    done = _run(tmp_path, "--duration", "8", "--json", "--config", str(overlay),
                "--log", str(tmp_path / "twice.mcap"))
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["ticks"] == 8000


@pytest.mark.parametrize(("args", "table", "message"), [
    (["--driver-option", "repeat=3"], "",
     "--driver-option repeat: backends.replay-rig.repeat = 3: must be true or false"),
    ([], "[backends.replay-rig]\nlogg = 'x.mcap'\n",
     "unknown key backends.replay-rig.logg; allowed in [backends.replay-rig]: log, repeat"),
    (["--driver-option", "speed=2"], "",
     "driver 'replay-rig' takes no option 'speed'; its options: log, repeat"),
])
def test_a_bad_setting_is_one_line(tmp_path, args, table, message):
    overlay = tmp_path / "bad.toml"
    overlay.write_text(table)
    done = _run(tmp_path, "--duration", "1", "--config", str(overlay), *args,
                "--log", str(tmp_path / "bad.mcap"))
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and message in lines[-1], done.stderr
    assert not (tmp_path / "bad.mcap").exists()
