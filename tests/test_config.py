"""Config checking: a bad config is refused at start with a message naming file, field and problem."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from grasp_daemon.config import ConfigError, load_and_resolve
from grasp_daemon.plugins import make_plugin_manager, registered_stages
from conftest import DEFAULT_CONFIG

CLI = [sys.executable, "-m", "grasp_daemon.cli"]


@pytest.fixture(scope="module")
def registry():
    return registered_stages(make_plugin_manager())


def variant(tmp_path: Path, edit) -> Path:
    config = yaml.safe_load(DEFAULT_CONFIG.read_text())
    edit(config)
    path = tmp_path / "variant.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


def test_default_config_selects_the_builtin_stages(registry):
    resolved = load_and_resolve(DEFAULT_CONFIG, registry)
    assert {kind: stage.spec.name for kind, stage in resolved.stages.items()} == {
        "background": "mog2", "segmentation": "tabletop", "classifier": "none", "detector": "pca", "executor": "publish",
    }


@pytest.mark.parametrize(
    "edit, field, problem",
    [
        (lambda c: c.update(detector="pcaa"), "detector", "unknown detector plugin 'pcaa' (installed: "),
        (lambda c: c.update(max_posess=3), "max_posess", "unknown field"),
        (lambda c: c["gripper"].update(max_opening=-1), "gripper.max_opening", "greater than 0"),
        (lambda c: c["grasp_filter"].update(max_approach_angle_deg=500), "grasp_filter.max_approach_angle_deg", "less than or equal to 180 (got 500)"),
        (lambda c: c["params"]["detector"]["pca"].update(marginn=0.1), "params.detector.pca.marginn", "unknown field"),
        (lambda c: c["params"]["segmentation"]["tabletop"].update(th_points=-5), "params.segmentation.tabletop.th_points", "greater than or equal to 1 (got -5)"),
        (lambda c: c["params"].update(detectors={}), "params", "unknown stage kind 'detectors'"),
        (lambda c: c["params"]["detector"].update(nosuch={}), "params.detector.nosuch", "no detector plugin named"),
        (lambda c: c["zenoh"].update(mode="satellite"), "zenoh.mode", "Input should be 'peer', 'client' or 'router' (got 'satellite')"),
        (lambda c: c.update(depth_filter={"spatial": {"alpah": 0.5}}), "depth_filter.spatial.alpah", "unknown field"),
        (lambda c: c.update(depth_filter={"spatial": {"alpha": 0}}), "depth_filter.spatial.alpha", "greater than 0 (got 0)"),
        (lambda c: c.update(depth_filter={"temporal": {"persistence_valid": 5, "persistence_frames": 4}}), "depth_filter.temporal",
         "persistence_valid (5) must be at most persistence_frames (4)"),
        (lambda c: c.update(depth_filter={"hole_filling": {"mode": "up"}}), "depth_filter.hole_filling.mode",
         "Input should be 'nearest', 'farthest' or 'left' (got 'up')"),
    ],
)
def test_bad_config_names_file_field_and_problem(tmp_path, registry, edit, field, problem):
    path = variant(tmp_path, edit)
    with pytest.raises(ConfigError) as caught:
        load_and_resolve(path, registry)
    text = str(caught.value)
    assert f"{path}: {field}: " in text
    assert problem in text


def test_check_config_cli_reports_every_problem_and_fails(tmp_path):
    path = variant(tmp_path, lambda c: c.update(detector="nope", status_period_s=0))
    run = subprocess.run([*CLI, "check-config", str(path)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 1
    assert f"{path}: detector: unknown detector plugin 'nope'" in run.stderr
    assert f"{path}: status_period_s: " in run.stderr


def test_check_config_cli_accepts_default():
    run = subprocess.run([*CLI, "check-config", str(DEFAULT_CONFIG)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "ok" in run.stdout


def test_yaml_syntax_error_names_the_line(tmp_path, registry):
    path = tmp_path / "broken.yaml"
    path.write_text("detector: pca\nparams: [unclosed\n")
    with pytest.raises(ConfigError, match=r"broken.yaml: line \d+: not valid YAML"):
        load_and_resolve(path, registry)


def test_run_refuses_bad_config_at_start(tmp_path):
    path = variant(tmp_path, lambda c: c.update(segmentation="nosuch"))
    run = subprocess.run([*CLI, "run", "--config", str(path)], capture_output=True, text=True, timeout=120)
    assert run.returncode != 0
    assert f"{path}: segmentation: unknown segmentation plugin 'nosuch'" in run.stderr


def test_empty_config_is_refused_naming_every_required_section(tmp_path, registry):
    path = tmp_path / "empty.yaml"
    path.write_text("")
    with pytest.raises(ConfigError) as caught:
        load_and_resolve(path, registry)
    for section in ("zenoh", "keys", "gripper", "grasp_filter"):
        assert f"{path}: {section}: missing section" in str(caught.value)


def test_partial_section_is_refused_naming_the_missing_setting(tmp_path, registry):
    path = variant(tmp_path, lambda c: c["grasp_filter"].pop("workspace_max"))
    with pytest.raises(ConfigError, match=r"grasp_filter.workspace_max: missing"):
        load_and_resolve(path, registry)


def test_check_config_cli_refuses_an_empty_file(tmp_path):
    path = tmp_path / "empty.yaml"
    path.write_text("")
    run = subprocess.run([*CLI, "check-config", str(path)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 1
    assert f"{path}: grasp_filter: missing section" in run.stderr
