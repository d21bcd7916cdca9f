"""The id_node's parameters: one table (name, default, description, constraints) and one validator.

The node declares exactly :data:`PARAMETERS` (its descriptors come from here) and checks every
change with :func:`validate_settings`, so a refused value names the parameter and the old
settings stay. No ROS here: values are plain Python (what rclpy hands over).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from coop_dynamics.control.controller import Controller
from coop_dynamics.load.distribution import METHODS
from coop_dynamics.model.system import System

POLICIES = ('hold_last', 'zero', 'stop')
ENVELOPE_POLICIES = ('report', 'saturate', 'refuse')
PAYLOADS = ('object', 'point')
JOINT_STATE_QOS_CHOICES = ('reliable', 'sensor_data')
DEFAULT_KP = 100.0
DEFAULT_KD = 20.0


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: its default (a function of the system), what it means and what it accepts."""

    name: str
    default: Callable[[System], Any]  # None: a string array, unset by default
    description: str
    constraints: str = ''
    read_only: bool = False
    dynamic_typing: bool = False  # a number or a list of numbers (kp, kd), or an int given for a double


#: bounds that keep the arithmetic finite (a weight of 1e308 made every set "singular"):
#: joint weights within [MIN_WEIGHT, MAX_WEIGHT], gains at most MAX_KP (1/s^2), MAX_KD (1/s)
MIN_WEIGHT, MAX_WEIGHT = 1e-9, 1e9
MAX_KP, MAX_KD = 1e8, 1e5

#: every id_node parameter besides ``config`` (which names the system), in declaration order
PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('distribution', lambda s: 'zero_internal',
                  'how the arms share the load: zero_internal (no internal force, paper eq. 30), optimal '
                  '(min 1/2 tau^T Q tau, eqs. 31-35), zero_internal_inertial (inertia-weighted split), '
                  'bounded (optimal within the motor envelopes)', ' | '.join(METHODS)),
    ParameterSpec('joint_weights', lambda s: [1.0] * s.dof,
                  'diagonal of Q for optimal and bounded, one per joint (config order), > 0',
                  'N numbers > 0', dynamic_typing=True),
    ParameterSpec('kp', lambda s: DEFAULT_KP,
                  'task-space stiffness 1/s^2 (x, y, z, rx, ry, rz, world axes); 0 = feed-forward',
                  'one number or 6 numbers >= 0', dynamic_typing=True),
    ParameterSpec('kd', lambda s: DEFAULT_KD, 'task-space damping 1/s (x, y, z, rx, ry, rz, world axes)',
                  'one number or 6 numbers >= 0', dynamic_typing=True),
    ParameterSpec('input_timeout', lambda s: 0.1,
                  's: max stamp spread within a joint-state set; an arm silent this long is stale',
                  '> 0', dynamic_typing=True),
    ParameterSpec('pairing_tolerance', lambda s: 1e-3,
                  's: joint states of the arms pair into one set only if their stamps agree within this (one '
                  'control period at 1 kHz); an older state is dropped and the newer wait for partners', '>= 0',
                  dynamic_typing=True),
    ParameterSpec('max_condition', lambda s: 1e8, 'arm Jacobian condition number treated as singular',
                  '> 1', dynamic_typing=True),
    ParameterSpec('payload', lambda s: s.payload, 'what the capacity service calls payload',
                  ' | '.join(PAYLOADS)),
    ParameterSpec('on_invalid_input', lambda s: 'hold_last',
                  'effort commands published when an input is rejected', ' | '.join(POLICIES)),
    ParameterSpec('wait_for_reference', lambda s: False,
                  'publish nothing until a reference is accepted (no initial hold)'),
    ParameterSpec('loop_tolerance', lambda s: 1e-3,
                  'largest loop-closure error (m, rad) of a joint-state set; 0 = no check', '>= 0',
                  dynamic_typing=True),
    ParameterSpec('envelope_policy', lambda s: 'report',
                  'torques outside the motor envelope: report, saturate or refuse', ' | '.join(ENVELOPE_POLICIES)),
    ParameterSpec('max_stamp_jump', lambda s: 1.0,
                  's: a joint state stamped more than this ahead of its arm\'s last one is refused by itself '
                  '(a clock that really jumped is followed after 5 such messages); 0 = no check', '>= 0',
                  dynamic_typing=True),
    ParameterSpec('max_torque_ratio', lambda s: 100.0,
                  'a torque beyond this multiple of its motor\'s stall torque is never published (refused as '
                  'non_physical_torque, whatever envelope_policy says)', '> 1', dynamic_typing=True),
    ParameterSpec('reference_topic', lambda s: 'object/reference', 'object reference topic (latched; relative: moved by the namespace)',
                  read_only=True),
    ParameterSpec('joint_states_topic', lambda s: '',
                  "one topic carrying every arm's joint states (e.g. joint_states, what ros2_control's "
                  "joint_state_broadcaster publishes); '' = one topic per arm, <arm>/joint_states", read_only=True),
    ParameterSpec('effort_controllers', lambda s: None,
                  'names of the ros2_control effort forward_command_controllers, one per arm (config order): '
                  'commands go to <name>/commands (config joint order); unset = <arm>/effort_commands',
                  'one name per arm', read_only=True),
    ParameterSpec('joint_state_qos', lambda s: 'reliable',
                  'joint-state subscriptions: reliable (matches reliable publishers only; no set is lost) or '
                  'sensor_data (best effort: matches every publisher, as drivers using the sensor-data QoS need)',
                  ' | '.join(JOINT_STATE_QOS_CHOICES), read_only=True),
    ParameterSpec('world_frame', lambda s: 'world',
                  'the frame every reference must be given in (header.frame_id; another frame is refused)',
                  read_only=True),
    ParameterSpec('diagnostics_period', lambda s: 0.5, 's between /diagnostics messages', '> 0',
                  read_only=True, dynamic_typing=True),
)
READ_ONLY = ('config',) + tuple(p.name for p in PARAMETERS if p.read_only)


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


def numbers(name: str, value: Any) -> float | list[float]:
    """A parameter value that must be a number or a list of numbers, as floats."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        raise ValueError(f'{name} must be a number or a list of numbers, got {value!r}')
    if isinstance(value, (int, float)):
        return float(value)
    try:
        out = [float(v) for v in value if not isinstance(v, (bool, str))]
    except TypeError:
        raise ValueError(f'{name} must be a number or a list of numbers, got {value!r}') from None
    if len(out) != len(value):
        raise ValueError(f'{name} must hold numbers only, got {list(value)!r}')
    return out


def positive(name: str, value: Any, minimum: float = 0.0) -> float:
    """One finite number > ``minimum``."""
    v = numbers(name, value)
    if isinstance(v, list) or not (math.isfinite(v) and v > minimum):
        raise ValueError(f'{name} must be one finite number > {minimum:g}, got {value!r}')
    return v


def nonnegative(name: str, value: Any) -> float:
    """One finite number >= 0."""
    v = numbers(name, value)
    if isinstance(v, list) or not (math.isfinite(v) and v >= 0.0):
        raise ValueError(f'{name} must be one finite number >= 0, got {value!r}')
    return v


def gains(name: str, value: Any, maximum: float = math.inf) -> float | list[float]:
    """A number or a list of numbers, each finite, >= 0 and <= ``maximum``."""
    v = numbers(name, value)
    if not all(math.isfinite(x) and 0.0 <= x <= maximum for x in (v if isinstance(v, list) else [v])):
        raise ValueError(f'{name} must be finite, >= 0 and <= {maximum:g}, got {v!r}')
    return v


def choice(name: str, value: Any, choices: Sequence[str]) -> str:
    """One of ``choices``."""
    if value not in choices:
        raise ValueError(f'{name} must be one of {", ".join(choices)}, got {value!r}')
    return value


def validate_settings(controller: Controller, values: dict[str, Any]) -> Settings:
    """Settings from parameter values; applies the controller's part (method, weights, gains) atomically.

    Raises:
        ValueError: the first bad value, its message naming the parameter (nothing is changed then).
    """
    policy = choice('on_invalid_input', values['on_invalid_input'], POLICIES)
    wait = values['wait_for_reference']
    if not isinstance(wait, bool):
        raise ValueError(f'wait_for_reference must be true or false, got {wait!r}')
    payload = choice('payload', values['payload'], PAYLOADS)
    timeout = positive('input_timeout', values['input_timeout'])
    max_cond = positive('max_condition', values['max_condition'], 1.0)
    kp = gains('kp', values['kp'], MAX_KP)
    kd = gains('kd', values['kd'], MAX_KD)
    weights = numbers('joint_weights', values['joint_weights'])
    if not isinstance(weights, list):
        weights = [weights]
    if not all(MIN_WEIGHT <= w <= MAX_WEIGHT for w in weights):
        raise ValueError(f'joint_weights must lie within [{MIN_WEIGHT:g}, {MAX_WEIGHT:g}] (only their ratios '
                         f'matter), got {weights!r}')
    torque_ratio = positive('max_torque_ratio', values['max_torque_ratio'], 1.0)
    stamp_jump = nonnegative('max_stamp_jump', values['max_stamp_jump'])
    pairing = nonnegative('pairing_tolerance', values['pairing_tolerance'])
    method = values['distribution']
    if not isinstance(method, str):
        raise ValueError(f'distribution must be a string, got {method!r}')
    loop_tolerance = nonnegative('loop_tolerance', values['loop_tolerance'])
    envelope = choice('envelope_policy', values['envelope_policy'], ENVELOPE_POLICIES)
    controller.configure(method=method, weights=weights, kp=kp, kd=kd)  # atomic; ValueError names it
    controller.max_condition = max_cond
    return Settings(controller.method, controller.weights, controller.kp, controller.kd, timeout, max_cond,
                    payload, policy, wait, loop_tolerance, envelope, torque_ratio, stamp_jump, pairing)
