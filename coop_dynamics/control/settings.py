"""The id_node's parameters: one table (name, default, description, constraints) and one validator.

The node declares exactly :data:`PARAMETERS` (its descriptors come from here) and checks every
change with :func:`validate_settings`, so a refused value names the parameter and the old
settings stay. No ROS here: values are plain Python (what rclpy hands over).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from coop_dynamics.control.controller import Controller
from coop_dynamics.control.lifecycle import LIFECYCLE_PARAMETERS, ON_DEACTIVATE, deactivation_zero
from coop_dynamics.load.distribution import METHODS
from coop_dynamics.model.ranges import Range
from coop_dynamics.model.system import System

POLICIES = ("hold_last", "zero", "stop")
HOLD_TIMEOUT_POLICIES = ("zero", "stop")
ENVELOPE_POLICIES = ("report", "saturate", "refuse")
PAYLOADS = ("object", "point")
JOINT_STATE_QOS_CHOICES = ("reliable", "sensor_data")
DEFAULT_KP = 100.0
DEFAULT_KD = 20.0


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: its default (a function of the system), what it means and what it accepts.

    ``range`` (numbers): the descriptor's FloatingPointRange; for a list parameter (joint_weights,
    kp, kd given as 6 numbers) every element's, checked by :func:`validate_settings` (rcl applies
    a range to a single double only). ``constraints`` says the rest (the descriptor's
    additional_constraints, with the range appended).
    """

    name: str
    default: Callable[[System], Any]  # None: a string array, unset by default
    description: str
    constraints: str = ""
    read_only: bool = False
    dynamic_typing: bool = False  # a number or a list of numbers (kp, kd), or an int given for a double
    range: Range | None = None
    #: the default comes from the system (joint_weights: one per joint; payload: the config's): a parameter
    #: file meant for every system leaves it out (config/id_node.yaml)
    per_system: bool = False


#: bounds that keep the arithmetic finite (a weight of 1e308 made every set "singular"):
#: joint weights within [MIN_WEIGHT, MAX_WEIGHT], gains at most MAX_KP (1/s^2), MAX_KD (1/s)
MIN_WEIGHT, MAX_WEIGHT = 1e-9, 1e9
MAX_KP, MAX_KD = 1e8, 1e5
#: s: the longest timeout, tolerance or period a parameter takes (an hour)
MAX_PERIOD = 3600.0

#: every id_node parameter besides ``config`` (which names the system), in declaration order
PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        "distribution",
        lambda s: "zero_internal",
        "how the arms share the load: zero_internal (no internal force, paper eq. 30), optimal "
        "(min 1/2 tau^T Q tau, eqs. 31-35), zero_internal_inertial (inertia-weighted split), "
        "bounded (optimal within the motor envelopes)",
        " | ".join(METHODS),
    ),
    ParameterSpec(
        "joint_weights",
        lambda s: [1.0] * s.dof,
        "diagonal of Q for optimal and bounded, one per joint (config order); only the ratios matter; "
        "or the preset motor: Q = diag(1 / stall_torque^2)",
        "N numbers | motor",
        dynamic_typing=True,
        range=Range(MIN_WEIGHT, MAX_WEIGHT),
        per_system=True,
    ),
    ParameterSpec(
        "kp",
        lambda s: DEFAULT_KP,
        "task-space stiffness 1/s^2 (x, y, z, rx, ry, rz, world axes); 0 = feed-forward",
        "one number or 6 numbers",
        dynamic_typing=True,
        range=Range(0.0, MAX_KP),
    ),
    ParameterSpec(
        "kd",
        lambda s: DEFAULT_KD,
        "task-space damping 1/s (x, y, z, rx, ry, rz, world axes)",
        "one number or 6 numbers",
        dynamic_typing=True,
        range=Range(0.0, MAX_KD),
    ),
    ParameterSpec(
        "input_timeout",
        lambda s: 0.1,
        "s: max stamp spread within a joint-state set; an arm silent this long is stale",
        dynamic_typing=True,
        range=Range(1e-6, 1e6),
    ),  # (a large one: never stale, as a fuzz test wants)
    ParameterSpec(
        "pairing_tolerance",
        lambda s: 7.5e-4,
        "s: the largest stamp spread of a set (3/4 of a period at 1 kHz: above the half period the nearest "
        "states of two drivers can be apart, below the period, so a synchronised team never pairs "
        "across it): the arms' states pair like "
        "message_filters' approximate time (each state once, the smallest spread, taken as soon as no "
        "later state can beat it) and are brought to the newest stamp with their own velocities "
        "(q + dq dt); a state no other arm can match within it is dropped (docs/pairing.md)",
        dynamic_typing=True,
        range=Range(0.0, MAX_PERIOD),
    ),
    ParameterSpec(
        "max_condition",
        lambda s: 1e8,
        "arm Jacobian condition number above which a state is singular",
        dynamic_typing=True,
        range=Range(1.0, 1e16),
    ),
    ParameterSpec(
        "payload",
        lambda s: s.payload,
        "what the capacity service calls payload (default: the config's)",
        " | ".join(PAYLOADS),
        per_system=True,
    ),
    ParameterSpec(
        "on_invalid_input",
        lambda s: "hold_last",
        "when an input is refused: hold_last (nothing is re-sent: the drivers keep the last command, "
        "for at most hold_timeout), zero (one zero set when the refusals begin) or stop (nothing)",
        " | ".join(POLICIES),
    ),
    ParameterSpec(
        "hold_timeout",
        lambda s: 0.5,
        "s: hold_last holds the last command at most this long without a new computed one (refused "
        "inputs or a silence), then gives up (on_hold_timeout)",
        dynamic_typing=True,
        range=Range(1e-3, MAX_PERIOD),
    ),
    ParameterSpec(
        "on_hold_timeout",
        lambda s: "zero",
        "when hold_last gives up: zero (one zero command set) or stop (nothing more)",
        " | ".join(HOLD_TIMEOUT_POLICIES),
    ),
    ParameterSpec(
        "wait_for_reference", lambda s: False, "publish nothing until a reference is accepted (no initial hold)"
    ),
    ParameterSpec(
        "loop_tolerance",
        lambda s: 1e-3,
        "largest loop-closure error (m, rad) of a joint-state set; 0 = no check",
        dynamic_typing=True,
        range=Range(0.0, 1e3),
    ),
    ParameterSpec(
        "envelope_policy",
        lambda s: "report",
        "torques outside the motor envelope: report, saturate or refuse",
        " | ".join(ENVELOPE_POLICIES),
    ),
    ParameterSpec(
        "max_stamp_jump",
        lambda s: 1.0,
        "s: a joint state stamped more than this ahead of its arm's last one is refused by itself "
        "unless the node's clock vouches for it (never followed, however many agree); 0 = no check",
        dynamic_typing=True,
        range=Range(0.0, 1e9),
    ),
    ParameterSpec(
        "max_torque_ratio",
        lambda s: 2.0,
        "a torque beyond this multiple of its motor's stall torque is never published (refused as "
        "non_physical_torque, whatever envelope_policy says); 2 = the envelope's extreme (a motor "
        "braking at its no-load speed)",
        dynamic_typing=True,
        range=Range(1.0, 1e6),
    ),
    ParameterSpec(
        "reference_topic",
        lambda s: "object/reference",
        "object reference topic (latched; relative: moved by the namespace)",
        read_only=True,
    ),
    ParameterSpec(
        "joint_states_topic",
        lambda s: "",
        "one topic carrying every arm's joint states (e.g. joint_states, what ros2_control's "
        "joint_state_broadcaster publishes); '' = one topic per arm, <arm>/joint_states",
        read_only=True,
    ),
    ParameterSpec(
        "effort_controllers",
        lambda s: None,
        "names of the ros2_control effort forward_command_controllers, one per arm (config order): "
        "commands go to <name>/commands (config joint order); unset = <arm>/effort_commands",
        "one name per arm",
        read_only=True,
    ),
    ParameterSpec(
        "joint_state_qos",
        lambda s: "sensor_data",
        "joint-state subscriptions: sensor_data (best effort: matches reliable and best-effort publishers; "
        "a sample lost in transport is not resent) or reliable (matches reliable publishers only; "
        "lost samples are resent); the qos_overrides parameters of the topic apply on top",
        " | ".join(JOINT_STATE_QOS_CHOICES),
        read_only=True,
    ),
    ParameterSpec(
        "world_frame",
        lambda s: "world",
        "the frame every reference must be given in (header.frame_id; another frame is refused)",
        read_only=True,
    ),
    ParameterSpec(
        "diagnostics_period",
        lambda s: 0.5,
        "s between /diagnostics messages",
        read_only=True,
        dynamic_typing=True,
        range=Range(1e-3, MAX_PERIOD),
    ),
    ParameterSpec(
        "autostart",
        lambda s: LIFECYCLE_PARAMETERS["autostart"].default,
        LIFECYCLE_PARAMETERS["autostart"].description,
        read_only=True,
    ),
    ParameterSpec(
        "on_deactivate",
        lambda s: LIFECYCLE_PARAMETERS["on_deactivate"].default,
        LIFECYCLE_PARAMETERS["on_deactivate"].description,
        " | ".join(ON_DEACTIVATE),
    ),
)
READ_ONLY = ("config",) + tuple(p.name for p in PARAMETERS if p.read_only)
#: the range of every numeric parameter, by name
RANGES: dict[str, Range] = {p.name: p.range for p in PARAMETERS if p.range is not None}


@dataclass(frozen=True)
class Settings:
    """The validated runtime settings (replaced as a whole on a parameter change)."""

    method: str
    weights: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    input_timeout: float
    max_condition: float
    payload: str
    on_invalid_input: str
    wait_for_reference: bool
    loop_tolerance: float
    envelope_policy: str
    max_torque_ratio: float
    max_stamp_jump: float
    pairing_tolerance: float
    hold_timeout: float
    on_hold_timeout: str
    deactivate_zero: bool = True  # on_deactivate zero: one zero command set on the deactivate transition


def numbers(name: str, value: Any) -> float | list[float]:
    """A parameter value that must be a number or a list of numbers, as floats."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        raise ValueError(f"{name} must be a number or a list of numbers, got {value!r}")
    if isinstance(value, (int, float)):
        return float(value)
    try:
        out = [float(v) for v in value if not isinstance(v, (bool, str))]
    except TypeError:
        raise ValueError(f"{name} must be a number or a list of numbers, got {value!r}") from None
    if len(out) != len(value):
        raise ValueError(f"{name} must hold numbers only, got {list(value)!r}")
    return out


def in_range(name: str, value: Any) -> float:
    """One number within the parameter's range (:data:`RANGES`)."""
    v = numbers(name, value)
    if isinstance(v, list):
        raise ValueError(f"{name} must be one number, got {value!r}")
    RANGES[name].check(name, v)
    return v


def each_in_range(name: str, value: Any) -> float | list[float]:
    """A number or a list of numbers, each within the parameter's range (:data:`RANGES`)."""
    v = numbers(name, value)
    RANGES[name].check(name, v)
    return v


def choice(name: str, value: Any, choices: Sequence[str]) -> str:
    """One of ``choices``."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(choices)}, got {value!r}")
    return value


def validate_settings(controller: Controller, values: dict[str, Any]) -> Settings:
    """Settings from parameter values; applies the controller's part (method, weights, gains) atomically.

    Raises:
        ValueError: the first bad value, its message naming the parameter (nothing is changed then).
    """
    policy = choice("on_invalid_input", values["on_invalid_input"], POLICIES)
    wait = values["wait_for_reference"]
    if not isinstance(wait, bool):
        raise ValueError(f"wait_for_reference must be true or false, got {wait!r}")
    payload = choice("payload", values["payload"], PAYLOADS)
    timeout = in_range("input_timeout", values["input_timeout"])
    max_cond = in_range("max_condition", values["max_condition"])
    kp = each_in_range("kp", values["kp"])
    kd = each_in_range("kd", values["kd"])
    weights = values["joint_weights"]
    if isinstance(weights, str):  # a preset: 'motor', Q = diag(1 / stall_torque^2)
        from coop_dynamics.load.distribution import preset_weights

        weights = preset_weights(controller.system, weights).tolist()
    weights = each_in_range("joint_weights", weights)  # (only their ratios matter)
    if not isinstance(weights, list):
        weights = [weights]
    torque_ratio = in_range("max_torque_ratio", values["max_torque_ratio"])
    stamp_jump = in_range("max_stamp_jump", values["max_stamp_jump"])
    pairing = in_range("pairing_tolerance", values["pairing_tolerance"])
    hold_timeout = in_range("hold_timeout", values["hold_timeout"])
    on_hold_timeout = choice("on_hold_timeout", values["on_hold_timeout"], HOLD_TIMEOUT_POLICIES)
    method = values["distribution"]
    if not isinstance(method, str):
        raise ValueError(f"distribution must be a string, got {method!r}")
    loop_tolerance = in_range("loop_tolerance", values["loop_tolerance"])
    envelope = choice("envelope_policy", values["envelope_policy"], ENVELOPE_POLICIES)
    deactivate_zero = deactivation_zero(values.get("on_deactivate", "zero"))
    controller.configure(method=method, weights=weights, kp=kp, kd=kd)  # atomic; ValueError names it
    controller.max_condition = max_cond
    return Settings(
        controller.method,
        controller.weights,
        controller.kp,
        controller.kd,
        timeout,
        max_cond,
        payload,
        policy,
        wait,
        loop_tolerance,
        envelope,
        torque_ratio,
        stamp_jump,
        pairing,
        hold_timeout,
        on_hold_timeout,
        deactivate_zero,
    )
