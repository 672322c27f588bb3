"""A model's JSON says what it was trained on (its ``training`` block); loading checks the block and
warns, naming the file and the objects, when it says held-out objects were trained on."""

from __future__ import annotations

import json
import logging
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from grasp_daemon.formats.npz import TrainingRecord
from grasp_daemon_plugins.agile.classifier import SHIPPED_MODEL as AGILE_MODEL
from grasp_daemon_plugins.agile.classifier import GraspClassifier, ModelError, load_classifier
from grasp_daemon_plugins.haf.model import DEFAULT_MODEL as HAF_MODEL
from grasp_daemon_plugins.haf.model import load_model as load_haf
from grasp_daemon_plugins.rectangle.detector import DEFAULT_MODEL as RECTANGLE_MODEL
from grasp_daemon_plugins.rectangle.ranking import ModelFileError, RectangleModel
from grasp_daemon_plugins.shape_context.model import DEFAULT_MODEL as SHAPE_CONTEXT_MODEL
from grasp_daemon_plugins.shape_context.model import load_model as load_shape_context

TUNING_RECORD = {"objects": "random:0-399", "seeds": [3], "command": "grasp-daemon train agile --kind logistic"}


def logistic_model(folder: Path) -> Path:
    """A small logistic agile model (none ships) saved with a training block."""
    from grasp_daemon_plugins.agile.features import FEATURE_COUNT

    rng = np.random.default_rng(0)
    path = folder / "logistic.npz"
    GraspClassifier().fit(rng.uniform(size=(20, FEATURE_COUNT)), np.arange(20) % 2 == 0).save(path, {"training": TUNING_RECORD})
    return path


SHIPPED = {  # model path (npz) -> its loader
    RECTANGLE_MODEL.with_suffix(".npz"): RectangleModel.load,
    HAF_MODEL: load_haf,
    AGILE_MODEL: load_classifier,
    SHAPE_CONTEXT_MODEL: load_shape_context,
}


def copy_with_training(model: Path, folder: Path, **changes) -> Path:
    folder.mkdir(exist_ok=True)
    copy = folder / model.name
    shutil.copy(model, copy)
    metadata = json.loads(model.with_suffix(".json").read_text())
    copy.with_suffix(".json").write_text(json.dumps({**metadata, "training": {**metadata["training"], **changes}}))
    return copy


@pytest.mark.sim
@pytest.mark.parametrize("model", list(SHIPPED), ids=lambda path: path.stem)
def test_every_shipped_model_records_tuning_objects_its_scene_seeds_and_the_command(model):
    from grasp_daemon.sim.held_out import held_out_objects

    record = TrainingRecord.model_validate(json.loads(model.with_suffix(".json").read_text())["training"])
    assert record.objects and held_out_objects(record.objects) == []
    assert len(record.seeds) >= 50 and len(set(record.seeds)) == len(record.seeds)
    assert record.command.startswith("grasp-daemon train ")
    # Labelled by executing in the simulator, whose calibration is exact: said in the file.
    assert json.loads(model.with_suffix(".json").read_text())["training"]["pose_uncertainty"] == {
        "translation_m": 0.0, "rotation_deg": 0.0}


@pytest.mark.sim
def test_the_shipped_records_are_the_documented_recipes():
    from grasp_daemon.sim.benchmark import scene_seeds
    from grasp_daemon_plugins.haf.training import training_scene_seeds

    def record(model: Path) -> TrainingRecord:
        return TrainingRecord.model_validate(json.loads(model.with_suffix(".json").read_text())["training"])

    readme = (Path(__file__).parent.parent / "README.md").read_text()
    rectangle = record(RECTANGLE_MODEL)
    assert rectangle.seeds == tuple(scene_seeds(2000, 400))
    assert all(command.removeprefix("grasp-daemon ") in readme for command in (rectangle.command, *rectangle.data_commands))
    assert record(HAF_MODEL).seeds == tuple(training_scene_seeds(7, 72))
    assert record(AGILE_MODEL).seeds == tuple(scene_seeds(1, 50))


@pytest.mark.sim
@pytest.mark.parametrize("model", [*SHIPPED, "logistic"], ids=lambda path: getattr(path, "stem", path))
def test_loading_a_model_trained_on_held_out_objects_warns_naming_the_file_and_them(model, tmp_path, caplog):
    if model == "logistic":
        model, load = logistic_model(tmp_path), load_classifier
    else:
        load = SHIPPED[model]
    copy = copy_with_training(model, tmp_path / "held", objects="random:0-399,random:500-510")
    with caplog.at_level(logging.WARNING, logger="grasp_daemon.formats.npz"):
        load(copy)
    (warning,) = [record.getMessage() for record in caplog.records if record.levelno == logging.WARNING]
    assert str(copy.with_suffix(".json")) in warning and "random:500-510" in warning and "random:0-399" not in warning

    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="grasp_daemon.formats.npz"):
        load(model)
    assert not caplog.records


@pytest.mark.parametrize("model", [*SHIPPED, "logistic"], ids=lambda path: getattr(path, "stem", path))
def test_a_malformed_training_block_is_refused_naming_the_file_and_the_field(model, tmp_path):
    load = SHIPPED.get(model, load_classifier)
    model = logistic_model(tmp_path) if model == "logistic" else model
    copy = copy_with_training(model, tmp_path / "bad", seeds=[1, -2], command="python train.py")
    with pytest.raises((ModelError, ModelFileError, ValueError), match=rf"{re.escape(str(copy.with_suffix('.json')))}.*training seeds.1.*command"):
        load(copy)
    copy = copy_with_training(model, tmp_path / "unsure", pose_uncertainty={"translation_m": -0.003, "rotation_deg": 0.5})
    with pytest.raises((ModelError, ModelFileError, ValueError), match=r"training pose_uncertainty.translation_m"):
        load(copy)


@pytest.mark.sim
def test_train_rectangle_records_its_datasets_objects_seeds_and_commands(tmp_path):
    from grasp_daemon.cli import main
    from grasp_daemon.sim.benchmark import scene_seeds

    data, out = tmp_path / "data", tmp_path / "model" / "rectangle"
    generated = CliRunner().invoke(main, ["dataset", "generate", "--objects", "random:0-399", "--scenes", "1", "--seed", "5",
                                          "--grasps-per-object", "12", "--width", "320", "--height", "240",
                                          "--top-down-share", "1", "--out", str(data)])
    assert generated.exit_code == 0, generated.output
    trained = CliRunner().invoke(main, ["train", "rectangle", "--data", str(data), "--out", str(out), "--perturbations", "0"])
    assert trained.exit_code == 0, trained.output
    model = RectangleModel.load(out)
    record = TrainingRecord.model_validate(model.metadata["training"])
    assert record.objects == "random:0-399" and record.seeds == tuple(scene_seeds(5, 1))
    assert record.command.startswith(f"grasp-daemon train rectangle --data {data} --workers 1 --perturbations 0 ")
    (data_command,) = record.data_commands
    assert data_command.startswith(f"grasp-daemon dataset generate --objects random:0-399 --scenes 1 --out {data} --seed 5 ")
