"""The robot of a generated dataset: which robots ``gen`` can label, and how a dataset folder keeps a
robot file so its records reload without reading anything outside the folder.

:func:`gen_robot` is the one check every entry point makes before any work (``DatasetConfig``, hence
``unilm-nav gen``, ``unilm-nav episode`` and ``data_gen.bench``): a registered name or a robot file's
path (``.toml``), read by the engine's one loader (an unknown name or a bad file is the registry's or
the loader's one-line error), whose arm is of a kind the generator handles (``GEN_ARM_KINDS``).

Why a list of kinds here and not "every kind the engine knows": the MuJoCo robot model
(``robot_model.add_robot``), the stow pose and arm motions (``motion_check``) and the IK-based
labelling each switch on the kind. Today they handle every kind the loader accepts (telescoping and
serial); a kind added to ``engine.robots.ARM_KINDS`` without them is refused here by name, rather
than failing inside a worker with an ``unknown arm kind`` traceback.

A robot file is copied into the dataset's ``robot/`` (with its serial arm's URDF) when the folder is
prepared (:func:`copy_robot_into_dataset`); each record's ``robot`` column and ``config.json``'s and
``dataset.json``'s top-level ``robot`` then say ``robot/<file name>`` (:func:`robot_reference`), which
:func:`load_dataset_robot` reads back relative to the folder. A registered robot is recorded by its
name, as before, so a dataset of a registered robot is byte-identical to one written before files.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from unilm_nav.errors import UserError

GEN_ARM_KINDS = ("telescoping", "serial")
DATASET_ROBOT_FOLDER = "robot"  # inside a dataset folder: the copied robot file and its URDF


class DatasetRobotError(UserError, ValueError):
    """A robot ``gen`` cannot generate for (its arm kind), or a dataset's robot copy that does not match."""


def gen_robot(name_or_path: str | os.PathLike):
    """The ``RobotConfig`` of a registered name or a robot file, refused unless ``gen`` can label its arm.

    Raises the registry's ``UnknownRobotError`` (with "did you mean"), the loader's ``RobotFileError``
    (file and field), or :class:`DatasetRobotError` naming the arm kind and the kinds supported.
    """
    from unilm_nav.engine.robots import get_robot, is_robot_file

    robot = get_robot(name_or_path)
    if robot.arm.kind not in GEN_ARM_KINDS:
        where = f"{name_or_path}: arm.kind" if is_robot_file(name_or_path) else f"robot {name_or_path!r}"
        raise DatasetRobotError(
            f"{where}: a {robot.arm.kind!r} arm cannot be generated for: unilm-nav gen supports the arm kinds "
            f"{', '.join(GEN_ARM_KINDS)} (its MuJoCo robot model, arm motions and IK labelling know only these)"
        )
    return robot


def robot_reference(name_or_path: str | os.PathLike) -> str:
    """What a dataset records as its robot: a registered name as it is, a robot file as
    ``robot/<file name>``, its copy's path relative to the dataset folder."""
    from unilm_nav.engine.robots import is_robot_file

    if is_robot_file(name_or_path):
        return f"{DATASET_ROBOT_FOLDER}/{Path(name_or_path).name}"
    return str(name_or_path)


def copy_robot_into_dataset(name_or_path: str | os.PathLike, out: str | Path) -> str:
    """Copy a robot file (and its URDF) into ``out/robot/``; return :func:`robot_reference`.

    A registered name copies nothing. On a resumed dataset the copy is already there: a file that
    differs from the one given now is refused (the records so far were made with the other robot).
    """
    from unilm_nav.engine.robot_file import robot_file_parts
    from unilm_nav.engine.robots import is_robot_file

    if not is_robot_file(name_or_path):
        return str(name_or_path)
    source = Path(name_or_path).expanduser()
    folder = Path(out) / DATASET_ROBOT_FOLDER
    for part in robot_file_parts(source):
        src, dst = source.parent / part, folder / part
        if dst.exists():
            if dst.resolve() != src.resolve() and dst.read_bytes() != src.read_bytes():
                raise DatasetRobotError(
                    f"{dst}: differs from {src}: the robot changed since this dataset was started; use "
                    "another --out, or the robot file the dataset was made with to resume"
                )
            continue
        dst.parent.mkdir(parents=True, exist_ok=True)
        tmp = dst.with_name(dst.name + ".tmp")
        shutil.copyfile(src, tmp)
        tmp.replace(dst)
    return robot_reference(name_or_path)


def load_dataset_robot(folder: str | Path, reference: str):
    """The ``RobotConfig`` a dataset's ``robot`` value names: a registered name, or a robot file relative
    to the dataset ``folder`` that must resolve inside it (:class:`DatasetRobotError` otherwise)."""
    from unilm_nav.engine.robots import get_robot, is_robot_file

    if not is_robot_file(reference):
        return get_robot(reference)
    root = Path(folder).resolve()
    target = (root / reference).resolve()
    if Path(reference).is_absolute() or not target.is_relative_to(root):
        raise DatasetRobotError(
            f"{folder}: robot: {reference!r} must be a robot file inside the dataset folder {root} "
            "(a path relative to it)"
        )
    return get_robot(target)


__all__ = [
    "DATASET_ROBOT_FOLDER",
    "GEN_ARM_KINDS",
    "DatasetRobotError",
    "copy_robot_into_dataset",
    "gen_robot",
    "load_dataset_robot",
    "robot_reference",
]
