"""The system a CLI command works on: ``--config`` (default: the paper's) and ``--robot-description``."""

from __future__ import annotations

import argparse

import numpy as np

from coop_dynamics.model.config import default_config_path, load_system
from coop_dynamics.model.system import System

#: largest ratio of two ``--weights`` (Q's condition number)
MAX_WEIGHT_RATIO = 1e12


def config_options(sp: argparse.ArgumentParser) -> None:
    """Add ``--config`` and ``--robot-description`` to a subcommand."""
    sp.add_argument("--config", help="system YAML (default: the installed config/paper.yaml)")
    sp.add_argument(
        "--robot-description",
        metavar="URDF",
        help="URDF file of the arms given as urdf: {source: robot_description} in the config "
        "(what robot_state_publisher publishes to the nodes)",
    )


def load_config(args: argparse.Namespace) -> System:
    """The system of ``--config`` (default: the paper's), with ``--robot-description`` as the URDF text of arms
    given as ``urdf: {source: robot_description}`` (what robot_state_publisher would publish to a node)."""
    from coop_dynamics.errors import ConfigError, RobotDescriptionRequired
    from coop_dynamics.model.urdf_entry import robot_description_file

    path = getattr(args, "config", None) or default_config_path()
    urdf = getattr(args, "robot_description", None)
    text = None if urdf is None else robot_description_file(urdf)
    try:
        return load_system(path, robot_description=text)
    except RobotDescriptionRequired as exc:
        raise ConfigError(
            exc.key,
            "this arm takes its URDF from robot_description: give the URDF file with --robot-description FILE",
            exc.source,
        ) from None


def parse_weights(text: str | None, system: System) -> np.ndarray | None:
    """``--weights`` (comma-separated, one per joint, or a preset such as ``motor``), validated; None when not given."""
    if text is None:
        return None
    from coop_dynamics.load.distribution import WEIGHT_PRESETS, preset_weights

    if text.strip() in WEIGHT_PRESETS:  # e.g. motor: Q = diag(1 / stall_torque^2)
        return preset_weights(system, text.strip())
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--weights: expected comma-separated numbers, got {text!r}") from None
    from coop_dynamics.load.distribution import validate_weights

    w = validate_weights(system, vals)
    if w.max() / w.min() > MAX_WEIGHT_RATIO:
        raise ValueError(
            f"--weights: the largest weight is {w.max() / w.min():.3g} times the smallest; at most "
            f"{MAX_WEIGHT_RATIO:g} (beyond it Q is numerically singular)"
        )
    return w
