"""Plain-array files: ``.npz`` that ``np.load(..., allow_pickle=False)`` reads, byte-identical for the
same arrays.  Used by datasets and by every shipped model, so it lives in the core (no simulator).

A model's JSON carries a ``training`` block (:class:`TrainingRecord`): the objects and scene seeds
it was trained on and the command that trained it.  Loading checks the block and warns when it
names held-out objects (judged only where the simulator is installed: the judge knows
pybullet_data)."""

from __future__ import annotations

import functools
import io
import json
import logging
import zipfile
from pathlib import Path
from typing import Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from grasp_daemon.install.extras import simulator_available

log = logging.getLogger(__name__)

_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)  # np.savez stamps members with the current time; we do not


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` to ``path``; an object array is refused (it would need pickle)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, array in arrays.items():
            array = np.asarray(array)
            if array.dtype.hasobject:
                raise ValueError(f"{name}: object arrays would need pickle")
            buffer = io.BytesIO()
            np.lib.format.write_array(buffer, np.ascontiguousarray(array), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            archive.writestr(info, buffer.getvalue())


def write_model_files(path: Path | str, arrays: dict[str, np.ndarray], metadata: dict) -> tuple[Path, Path]:
    """A model as ``PATH.npz`` (plain arrays, :func:`write_npz`) and ``PATH.json`` (its metadata),
    the pair :func:`read_model_files` reads; returns both paths."""
    npz_path = Path(path).with_suffix(".npz")
    npz_path.parent.mkdir(parents=True, exist_ok=True)
    write_npz(npz_path, arrays)
    json_path = npz_path.with_suffix(".json")
    json_path.write_text(json.dumps(metadata, indent=2, sort_keys=True) + "\n")
    return npz_path, json_path


def check_arrays(arrays: dict[str, np.ndarray], spec: dict[str, tuple[str, int]]) -> None:
    """Each array named in ``spec`` (name: (dtype kind "i" or "f", number of dimensions)) is there,
    of that kind and rank, and finite if float; ``ValueError`` names the first that is not."""
    for name, (kind, ndim) in spec.items():
        if name not in arrays:
            raise ValueError(f"no array {name!r}")
        array = arrays[name]
        if array.dtype.kind != kind or array.ndim != ndim:
            raise ValueError(f"{name} is {array.dtype}{array.shape}, expected a {ndim}-d {'integer' if kind == 'i' else 'float'} array")
        if kind == "f" and not np.all(np.isfinite(array)):
            raise ValueError(f"{name} holds non-finite values")


EXACT_CELL = {"translation_m": 0.0, "rotation_deg": 0.0}  # the pose uncertainty of labels the simulator made


class TrainingRecord(BaseModel):
    """A model JSON's ``training`` block: what the model was trained on, and how."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    objects: str | None = Field(min_length=1, description="object SPEC of the training scenes; None: its data did not record them")
    seeds: tuple[Annotated[int, Field(ge=0)], ...] = Field(description="the training scenes' seeds")
    command: str = Field(pattern=r"^grasp-daemon ", description="the command that trained it")
    data_commands: tuple[str, ...] = Field(default=(), description="the commands that made the data it read, if not this one")
    pose_uncertainty: dict[str, Annotated[float, Field(ge=0)]] = Field(
        default_factory=lambda: dict(EXACT_CELL),
        description="the calibration accuracy its labels assumed (gripper.pose_uncertainty: translation_m, rotation_deg); "
                    "the simulator labels in an exact cell")

    @field_validator("pose_uncertainty")
    @classmethod
    def _uncertainty_fields(cls, value: dict[str, float]) -> dict[str, float]:
        if set(value) != set(EXACT_CELL):
            raise ValueError(f"needs exactly {', '.join(EXACT_CELL)}")
        return value


def check_training_record(metadata: dict, json_path: Path) -> TrainingRecord | None:
    """The ``training`` block of a model's metadata (None without one), checked; a warning names
    ``json_path`` and the held-out objects it was trained on.  ``ValueError`` says what is wrong."""
    if "training" not in metadata:
        return None
    try:
        record = TrainingRecord.model_validate(metadata["training"])
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(str(part) for part in error['loc']) or 'block'}: {error['msg']}" for error in exc.errors())
        raise ValueError(f"training {problems}") from None
    if record.objects is not None and simulator_available():
        _warn_if_held_out(str(json_path), record.objects)
    return record


@functools.lru_cache(maxsize=None)  # once per model file and process, however often it is loaded
def _warn_if_held_out(json_path: str, object_spec: str) -> None:
    from grasp_daemon.sim.held_out import held_out_objects

    try:
        held = held_out_objects(object_spec)
    except ValueError as exc:
        raise ValueError(f"training.objects: {exc}") from None
    if held:
        log.warning("%s: trained on held-out objects %s; its results on them do not count for acceptance", json_path, ", ".join(held))


def read_model_files(
    path: Path | str, *, label: str, model_format: str, spec: dict[str, tuple[str, int]], error: type[Exception]
) -> tuple[Path, dict[str, np.ndarray], dict]:
    """A shipped model's ``.npz`` (checked against ``spec``) and its ``.json`` metadata (whose
    ``format`` must be ``model_format``).  Every problem raises ``error`` naming ``label`` and the file."""
    npz_path = Path(path).with_suffix(".npz")
    json_path = npz_path.with_suffix(".json")
    for file in (npz_path, json_path):
        if not file.is_file():
            raise error(f"{label} {file}: missing")
    try:
        metadata = json.loads(json_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise error(f"{label} {json_path}: not JSON ({exc})") from None
    if not isinstance(metadata, dict) or metadata.get("format") != model_format:
        found = metadata.get("format") if isinstance(metadata, dict) else None
        raise error(f"{label} {json_path}: format is {found!r}, expected {model_format!r}")
    try:
        check_training_record(metadata, json_path)
    except ValueError as exc:
        raise error(f"{label} {json_path}: {exc}") from None
    try:
        with np.load(npz_path, allow_pickle=False) as archive:
            arrays = {name: archive[name] for name in archive.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise error(f"{label} {npz_path}: not a readable .npz without pickle ({exc})") from None
    try:
        check_arrays(arrays, spec)
    except ValueError as exc:
        raise error(f"{label} {npz_path}: {exc}") from None
    return npz_path, arrays, metadata
