"""The wheel works alone, on a Python where pybullet has no wheel.

A non-editable wheel is built from a copy of the checkout and installed, with its
dependencies, into a fresh Python 3.12 venv outside the checkout (once per session).
There the daemon must check its packaged default config, list its plugins, refuse
the simulator parts in one line naming ``grasp-daemon[sim]``, and answer frames from
the protocol's minimal publisher with poses.
"""

from __future__ import annotations

import fcntl
import fnmatch
import glob
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import tomllib
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

from conftest import REPO, Collector, free_port
from grasp_daemon.config import ZenohSettings
from grasp_daemon.transport import open_session

# The oldest Python that pybullet publishes no wheel for; GRASP_DAEMON_CORE_PYTHON=3.13 tries another.
CORE_PYTHON = os.environ.get("GRASP_DAEMON_CORE_PYTHON", "3.12")
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
PACKAGE_DATA_GLOBS = PYPROJECT["tool"]["setuptools"]["package-data"]["*"]


def find_python(version: str) -> str | None:
    """A working interpreter of ``version``: on PATH, or one that pyenv keeps off it."""
    candidates = [shutil.which(f"python{version}")]
    pyenv_root = os.environ.get("PYENV_ROOT", str(Path.home() / ".pyenv"))
    candidates += sorted(glob.glob(f"{pyenv_root}/versions/{version}*/bin/python{version}"), reverse=True)
    for candidate in filter(None, candidates):
        run = subprocess.run([candidate, "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                             capture_output=True, text=True)
        if run.returncode == 0 and run.stdout.strip() == version:
            return candidate
    return None


def _copy_ignoring(directory: str, names: list[str]) -> set[str]:
    # build/ and *.egg-info could carry stale files into the wheel; venvs and caches are not source.
    skip = {".git", "build", "dist", "__pycache__", ".pytest_cache"}
    return {name for name in names if name in skip or name.startswith(".venv") or name.endswith(".egg-info")}


@pytest.fixture(scope="session")
def wheel(tmp_path_factory) -> Path:
    """A non-editable wheel built (with build isolation) from a copy of the checkout."""
    root = tmp_path_factory.mktemp("wheel")
    source = root / "source"
    shutil.copytree(REPO, source, ignore=_copy_ignoring)
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(root / "dist"), str(source)],
                           capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr[-3000:]
    (built,) = (root / "dist").glob("grasp_daemon-*.whl")
    return built


@dataclass(frozen=True)
class Venv:
    root: Path
    workdir: Path  # outside the checkout, so nothing can be read from it by a relative path

    def run(self, *args: str, timeout: float = 180) -> subprocess.CompletedProcess:
        return subprocess.run([str(self.root / "bin" / args[0]), *args[1:]], capture_output=True, text=True,
                              cwd=self.workdir, timeout=timeout, env=_clean_env())

    def python(self, code: str) -> str:
        run = self.run("python", "-c", code)
        assert run.returncode == 0, run.stderr
        return run.stdout.strip()


def _clean_env() -> dict[str, str]:
    # Nothing from this test's own environment (its venv, its sys.path) may leak into the new one.
    return {key: value for key, value in os.environ.items()
            if key not in ("VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME", "PYTEST_CURRENT_TEST")}


@pytest.fixture(scope="session")
def core_venv(tmp_path_factory, wheel) -> Venv:
    """A fresh Python 3.12 venv with the wheel and its dependencies (no extras) installed."""
    python = find_python(CORE_PYTHON)
    if python is None:
        pytest.skip(f"no Python {CORE_PYTHON} on this machine")
    root = tmp_path_factory.mktemp("core-venv")
    subprocess.run([python, "-m", "venv", str(root / "venv")], check=True, timeout=120)
    venv = Venv(root / "venv", root)
    _install_with_dependencies(venv, wheel)
    return venv


def _install_with_dependencies(venv: Venv, wheel: Path) -> None:
    """``pip install`` of the wheel and its dependencies from a wheelhouse kept between sessions:
    pip's own HTTP cache stays empty here (the index's answers are not cacheable), and
    downloading open3d and the rest again would cost minutes.  The wheelhouse is filled (only
    what is missing) whenever the offline install cannot resolve, e.g. after a new dependency."""
    wheelhouse = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "grasp-daemon-tests" / f"wheels-py{CORE_PYTHON}"
    wheelhouse.mkdir(parents=True, exist_ok=True)
    with open(wheelhouse / ".lock", "w") as lock:  # test sessions running at once share the wheelhouse
        fcntl.flock(lock, fcntl.LOCK_EX)
        _install_from(wheelhouse, venv, wheel)


def _install_from(wheelhouse: Path, venv: Venv, wheel: Path) -> None:
    # --no-compile: byte-compiling open3d, scipy and the rest would take longer than unpacking them
    offline = ("pip", "install", "-q", "--no-compile", "--no-index", "--find-links", str(wheelhouse), str(wheel))
    if venv.run(*offline, timeout=900).returncode == 0:
        return
    fill = venv.run("pip", "wheel", "-q", "--find-links", str(wheelhouse), "-w", str(wheelhouse), str(wheel), timeout=900)
    assert fill.returncode == 0, fill.stderr[-3000:]
    for own in wheelhouse.glob("grasp_daemon-*.whl"):
        own.unlink()  # this checkout's wheel is installed by its path, never from the cache
    install = venv.run(*offline, timeout=900)
    assert install.returncode == 0, install.stderr[-3000:]


def _expected_wheel_path(path: Path) -> str | None:
    """Where a checkout file must be inside the wheel, or None when it is not shipped."""
    relative = path.relative_to(REPO)
    top, rest = relative.parts[0], Path(*relative.parts[1:])
    data = any(fnmatch.fnmatch(path.name, pattern.rsplit("/", 1)[-1]) for pattern in PACKAGE_DATA_GLOBS)
    if top == "grasp_daemon" and (path.suffix == ".py" or data):
        return relative.as_posix()
    if top == "plugins" and (path.suffix == ".py" or data):
        return f"grasp_daemon_plugins/{rest.as_posix()}"
    if top == "config" and path.suffix == ".yaml":
        return f"grasp_daemon/data/config/{rest.as_posix()}"
    if relative.parts[:2] == ("docs", "schemas") and path.suffix == ".json":
        return f"grasp_daemon/data/schemas/{Path(*relative.parts[2:]).as_posix()}"
    if relative.parts[:3] == ("ros2", "grasp_daemon_msgs", "msg") and path.suffix == ".msg":
        return f"grasp_daemon/data/ros2_msgs/{Path(*relative.parts[3:]).as_posix()}"
    if relative.parts[:2] == ("ros2", "launch") and path.name.endswith(".launch.py"):
        return f"grasp_daemon/data/ros2_launch/{Path(*relative.parts[2:]).as_posix()}"
    return None


def test_wheel_carries_every_module_config_schema_and_model(wheel):
    shipped = set(zipfile.ZipFile(wheel).namelist())
    expected = {}
    for top in ("grasp_daemon", "plugins", "config", "docs/schemas", "ros2"):
        for path in (REPO / top).rglob("*"):
            if path.is_file() and "__pycache__" not in path.parts and (inside := _expected_wheel_path(path)):
                expected[inside] = path
    missing = sorted(str(path.relative_to(REPO)) for inside, path in expected.items() if inside not in shipped)
    assert not missing, f"not in the wheel (a package missing from pyproject's packages?): {missing}"
    assert "grasp_daemon/data/config/default.yaml" in shipped and "grasp_daemon_plugins/detector_pca.py" in shipped


def test_core_installs_without_pybullet_and_lists_the_simulator_plugin_as_unavailable(core_venv):
    assert core_venv.run("python", "-c", "import pybullet").returncode != 0
    listing = core_venv.run("grasp-daemon", "plugins")
    assert listing.returncode == 0, listing.stderr
    rows = {tuple(line.split()[:2]) for line in listing.stdout.splitlines()}
    assert {("detector", "pca"), ("executor", "publish"), ("segmentation", "tabletop"), ("background", "mog2")} <= rows
    assert ("executor", "pybullet") not in rows
    unavailable = [line for line in listing.stdout.splitlines() if line.startswith("unavailable")]
    # only the executor that runs grasps in PyBullet may need it: a detector importing
    # grasp_daemon.sim at module level would be lost on this Python (import it in `train` instead)
    assert len(unavailable) == 1, unavailable
    assert "grasp_daemon_plugins.executor_pybullet" in unavailable[0] and "grasp-daemon[sim]" in unavailable[0]


def test_packaged_default_config_and_schemas_are_in_the_installed_package(core_venv):
    site, config, schemas = core_venv.python(
        "import sysconfig; from grasp_daemon.install.resources import default_config_path, schema_dir; "
        "print(sysconfig.get_paths()['purelib'], default_config_path(), schema_dir())"
    ).split()
    assert config.startswith(site) and schemas.startswith(site), (site, config, schemas)
    checked = core_venv.run("grasp-daemon", "check-config", config)
    assert checked.returncode == 0, checked.stderr
    assert "ok (background mog2, segmentation tabletop, classifier none, detector pca, executor publish)" in checked.stdout
    for checkout_copy in (REPO / "docs" / "schemas").glob("*.json"):
        assert (Path(schemas) / checkout_copy.name).read_text() == checkout_copy.read_text()
    # The ROS 2 message hashes come from the .msg files the wheel carries.
    from grasp_daemon.ros2.messages import message_type

    installed_hash = core_venv.python("from grasp_daemon.ros2.messages import message_type; "
                                      "print(message_type('grasp_daemon_msgs/msg/GraspArray')[1])")
    assert installed_hash == message_type("grasp_daemon_msgs/msg/GraspArray")[1]


SIMULATOR_PARTS = [
    "demo",
    "sim-camera --frames 1",
    "benchmark --detector pca --objects random:0-9 --scenes 1",
    "dataset generate --objects random:0-9 --scenes 1 --out dataset",
    "check-config pybullet.yaml",
    "run --config pybullet.yaml",
    "calibrate --sim --mount to-hand",
]


@pytest.mark.parametrize("command", SIMULATOR_PARTS)
def test_simulator_parts_end_with_one_line_naming_the_extra(core_venv, command):
    config = yaml.safe_load((REPO / "config" / "default.yaml").read_text())
    config["executor"] = "pybullet"
    (core_venv.workdir / "pybullet.yaml").write_text(yaml.safe_dump(config))
    run = core_venv.run("grasp-daemon", *command.split(), timeout=120)
    assert run.returncode == 1
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in run.stderr, run.stderr
    assert "pip install 'grasp-daemon[sim]'" in lines[0] and f"no wheel for Python {CORE_PYTHON}" in lines[0]
    assert not (core_venv.workdir / "dataset").exists()  # refused before doing anything


def test_sim_extra_never_starts_a_pybullet_source_build_where_it_has_no_wheel(core_venv, wheel):
    dry_run = core_venv.run("pip", "install", "--dry-run", f"grasp-daemon[sim] @ {wheel.as_uri()}", timeout=300)
    assert dry_run.returncode == 0, dry_run.stderr[-2000:]
    assert "pybullet" not in dry_run.stdout.lower()


def _publisher_script(endpoint: str, box: bool) -> str:
    """docs/protocol.md's minimal publisher: its flat view (the background), or, as frame 1,
    the same view with a box 5 cm high and about 5 cm across on it."""
    doc = (REPO / "docs" / "protocol.md").read_text()
    code = re.search(r"### Minimal publisher.*?```python\n(.*?)```", doc, re.S).group(1)
    code = code.replace("tcp/127.0.0.1:7447", endpoint)
    if box:
        encode = "head = json.dumps(header).encode()"
        code = code.replace(encode, f'header["frame_id"] = 1\ndepth[108:132, 148:172] = 650\n{encode}')
    return code


def _wait_until_listening(daemon: subprocess.Popen, endpoint: str, timeout: float = 120) -> None:
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert daemon.poll() is None, f"the daemon ended: {daemon.communicate()[1]}"
        try:
            socket.create_connection((host, int(port)), timeout=1).close()
            return
        except OSError:
            time.sleep(0.2)
    raise AssertionError(f"the daemon did not listen on {endpoint} within {timeout} s")


def _answers_from_daemon(venv: Venv, detector: str) -> dict[int, dict]:
    """Run ``grasp-daemon run`` from the venv with ``detector``; the grasp messages answering
    the minimal publisher's background frame (0) and box frame (1)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = yaml.safe_load((REPO / "config" / "default.yaml").read_text())
    config["zenoh"] = {"mode": "peer", "listen": [endpoint], "connect": [], "multicast_scouting": False}
    config["detector"] = detector
    (venv.workdir / "daemon.yaml").write_text(yaml.safe_dump(config))
    (venv.workdir / "background.py").write_text(_publisher_script(endpoint, box=False))
    (venv.workdir / "box.py").write_text(_publisher_script(endpoint, box=True))
    daemon = subprocess.Popen([str(venv.root / "bin" / "grasp-daemon"), "run", "--config", "daemon.yaml"],
                              cwd=venv.workdir, env=_clean_env(), stderr=subprocess.PIPE, text=True)
    _wait_until_listening(daemon, endpoint)
    session = open_session(ZenohSettings(connect=[endpoint]))
    answers = {}
    try:
        grasps = Collector(session, "grasp_daemon/grasps")
        Collector(session, "grasp_daemon/status").next(timeout=60)  # the daemon is up and hears us
        # one frame at a time: the daemon keeps only the latest frame while it is busy
        for script, frame_id in (("background.py", 0), ("box.py", 1)):
            publisher = venv.run("python", script, timeout=60)
            assert publisher.returncode == 0, publisher.stderr
            answers[frame_id] = grasps.next(timeout=60, where=lambda m, wanted=frame_id: m["frame_id"] == wanted)
    finally:
        session.close()
        daemon.send_signal(signal.SIGTERM)
        _, log = daemon.communicate(timeout=30)
    assert daemon.returncode == 0, log
    return answers


def test_daemon_from_the_wheel_answers_the_minimal_publisher_with_poses_from_every_detector(core_venv):
    listing = core_venv.run("grasp-daemon", "plugins").stdout.splitlines()
    detectors = [line.split()[1] for line in listing if line.startswith("detector ")]
    assert "pca" in detectors
    for detector in detectors:
        answers = _answers_from_daemon(core_venv, detector)
        assert answers[0]["poses"] == [], detector  # the empty table
        assert answers[1]["detector"] == detector
        assert answers[1]["poses"], f"detector {detector} found no grasp on a 5 cm box"
        pose = answers[1]["poses"][0]
        # on the box's top: under the camera's optical axis (x 0.5, y 0), ~5 cm across, top at 1.3 - 0.65 m
        assert pose["position"][:2] == pytest.approx([0.5, 0.0], abs=0.025), detector
        assert pose["width"] <= 0.08, detector  # never wider than the opening (blind opens fully by design)
        if detector == "pca":
            assert pose["position"][2] == pytest.approx(0.63, abs=0.02)
            assert 0.045 < pose["width"]


def test_foxglove_view_without_its_extra_is_refused_with_one_line_naming_the_extra(core_venv):
    config = yaml.safe_load((REPO / "config" / "default.yaml").read_text())
    assert core_venv.run("python", "-c", "import foxglove").returncode != 0  # the core leaves foxglove-sdk out
    config["foxglove"] = {"enabled": True}
    (core_venv.workdir / "foxglove.yaml").write_text(yaml.safe_dump(config))
    for command in ("check-config foxglove.yaml", "run --config foxglove.yaml"):
        run = core_venv.run("grasp-daemon", *command.split(), timeout=120)
        assert run.returncode == 1 and "Traceback" not in run.stderr, run.stderr
        assert "foxglove.enabled needs foxglove" in run.stderr and "pip install 'grasp-daemon[foxglove]'" in run.stderr
