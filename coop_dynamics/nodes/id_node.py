"""id_node: closed-chain inverse dynamics of the arm team, one command set per joint-state set.

Subscribes to every arm's ``/<arm>/joint_states`` and to the object reference; each time every
arm has delivered a fresh joint state since the last command, it runs
:meth:`coop_dynamics.control.controller.Controller.step` (object-level computed torque + the chosen
distribution) and publishes the torques, the internal wrench and, from a timer, diagnostics.
No math here: the physics is :mod:`coop_dynamics.control.controller`, the message glue :mod:`msg_adapters`.

Parameters (``ros2 run coop_dynamics id_node --ros-args --params-file config/id_node.yaml``):
    config (string, read-only): system YAML; default
        :func:`coop_dynamics.model.config.default_config_path` (the installed paper.yaml).
    distribution (string, ``zero_internal``): ``zero_internal`` | ``optimal``.
    joint_weights (double[N], all ones): diagonal of Q for ``optimal`` (one per joint, > 0).
    kp (double or double[6], 100.0): task-space stiffness, 1/s^2, axes x, y, z, rx, ry, rz
        (world frame); 0 = pure feed-forward.
    kd (double or double[6], 20.0): task-space damping, 1/s (critically damped with kp 100).
    input_timeout (double, 0.1 s): a set whose joint-state stamps differ by more than this
        is dropped (``stale``; the on_invalid_input policy applies); an arm whose last
        message arrived longer ago than this (wall clock) is stale (see "Bad input" below).
    max_condition (double, 1e8): arm Jacobian condition number above which a state is
        treated as singular (no torques computed; counted as ``singular``; the condition
        number is logged and reported on /diagnostics). There is no damped solution: a
        singular state is refused and on_invalid_input applies.
    loop_tolerance (double, 1e-3): largest loop-closure error of a joint-state set (object
        pose through each arm against arm 1's, m and rad; velocities not included); beyond it
        the set is refused (``loop_closure``; on_invalid_input applies). 0 = no check.
    envelope_policy (string, ``report``): torques outside the motor torque-speed envelope
        (:func:`coop_dynamics.load.envelope.torque_envelope` at the joint rates): ``report``
        (published as computed, counted and listed on /diagnostics), ``saturate`` (each torque
        clipped into the envelope, then published; /object/internal_wrench stays that of the
        computed torques) or ``refuse`` (nothing computed is published: ``envelope``,
        on_invalid_input applies).
    payload (string, from the config): ``object`` | ``point``, for the capacity service.
    reference_topic (string, read-only, ``/object/reference``).
    on_invalid_input (string, ``hold_last``): what to publish on ``/<arm>/effort_commands``
        when an input or a computation is rejected: ``hold_last`` (the last valid command
        set again, nothing if there is none yet), ``zero`` (zeros), ``stop`` (nothing).
    wait_for_reference (bool, false): compute nothing until a reference has been accepted
        (instead of holding the current pose); for deterministic lockstep runs, see below.
    diagnostics_period (double, read-only, 0.5 s).
Runtime changes (``ros2 param set``) go through one validating callback; a refused change
keeps the old value and the reason says why.

Bad input never stops the node and never makes it publish a non-finite value. Every rejected
input is logged (a warning, at most one line per second per reason), counted on /diagnostics
(``id_node: inputs``: ``rejected.<reason>``) and answered by ``on_invalid_input``:
    joint states (``rejected.joint_state.<field>``, see
        :meth:`msg_adapters.JointStateMapper.convert`): empty message, missing, duplicate or
        non-string names (``name``: a message that lacks a configured joint is refused, names
        of other joints are ignored), position/velocity/effort lengths that differ from the
        names, NaN/Inf or implausible values (|q| > 1e3 rad, |dq| > 1e4 rad/s), a bad stamp
        or one earlier than the arm's previous message (``header.stamp``; after more than
        input_timeout of silence an arm may restart its clock);
    sets (``rejected.stale``, ``rejected.loop_closure``, ``rejected.singular``,
        ``rejected.envelope``, ``rejected.core_error``, ``rejected.non_finite_torque``).
Not rejections, but counted per arm on /diagnostics: ``<arm>.unpaired`` (a joint state replaced
by the same arm's next one before every other arm had sent one: only one command per complete
set is computed; logged, throttled) and ``<arm>.input_timeouts`` (the arm sent nothing for more
than input_timeout while the node was running, checked every 50 ms: logged once per silence;
``zero`` publishes one zero command set, ``hold_last`` and ``stop`` publish nothing, so the
drivers keep the last command). References (``id_node: reference``: ``rejected.reference.<field>``:
non-unit or NaN quaternions, no points, non-increasing times, a bad header, or
``reference.ik`` when the closed-chain IK of a trajectory or setpoint fails) are refused before
they are used; the previous reference stays.

Topics:
    /<arm>/joint_states (sensor_msgs/JointState, in; reliable, depth 100): matched by joint
        name (any order, extra joints ignored); positions and velocities required.
    <reference_topic> (trajectory_msgs/MultiDOFJointTrajectory, in; reliable,
        transient-local, depth 1): one point = a setpoint; more = a trajectory, sampled by time.
    /<arm>/effort_commands (std_msgs/Float64MultiArray, out): configured joint order.
    /object/internal_wrench (geometry_msgs/WrenchStamped, out): the first internal wrench
        F_I (eq. 8; for two arms (W_2 F_2 - W_1 F_1) / 2), world axes, frame ``world``;
        planar: force x, y and torque z. For r > 2 arms all of F_I is on /diagnostics.
    /diagnostics (diagnostic_msgs/DiagnosticArray, out): every diagnostics_period.
Service ``~/query_capacity`` (std_srvs/Trigger): ``message`` is the JSON of
``coop-dynamics capacity --json --config <config> --method <distribution>
--weights <joint_weights> --payload <payload>`` for the IK joint trajectory of the current
whole-trajectory reference (``success`` False if there is none). Answers are cached per
(reference, distribution, joint_weights, payload); a query that arrives while a new reference's
IK runs is answered once it is done, for the reference accepted then. The service's request
queue holds 100 queries (reliable, keep-last 100).

Time base of a trajectory reference: it is sampled at ``t_ref = t_js - t0`` on its
``time_from_start`` axis, where ``t_js`` is the newest header stamp of the joint-state set
(always the stamp, also when it is 0: a plant's sim time starts there; publishers must
stamp their joint states) and ``t0`` is the reference's ``header.stamp`` if non-zero, else
``t_js`` of the first set computed after the reference was accepted (so an unstamped
trajectory starts at its first point). A reference (trajectory or setpoint) is accepted once
its closed-chain IK has succeeded; until then (and if it fails) the previous reference stays.
Before any reference the object pose of the first complete joint-state set is held as a
setpoint (zero twist and acceleration). The node clock (``use_sim_time`` follows /clock) stamps
/diagnostics; input ages and rates are wall-clock (``time.monotonic``).
/object/internal_wrench carries ``t_js``.

Lockstep: exactly one command per arm per complete set of fresh joint states (plus, with
``hold_last``/``zero``, one per rejected input); nothing is published without new input.
A trajectory becomes active only after its IK (about 3 ms per point, in a worker process), so
with ``wait_for_reference: false`` a lockstep plant advances under the initial hold for a
wall-time-dependent number of steps first. For a reproducible run set
``wait_for_reference: true``: the node stays silent (the plant keeps republishing state 0)
until the trajectory is accepted, and an unstamped trajectory then starts at state 0's stamp.
(With ``on_invalid_input: zero`` the stale-input zeros described above can step a lockstep
plant whose states come more than input_timeout apart; use ``hold_last`` there.)

The closed-chain IK of a reference and the capacity computation run in one worker process
(``python -c ... worker_main()``, started at the first reference, in the node's process
group), so they do not hold this process's GIL while joint states are being served; if the
worker cannot start they run in a job thread of this process.

Executor: one single-threaded executor runs every callback: rclpy's
``rclpy.experimental.EventsExecutor`` (C++; in a benchmark on this project's 2-core machines a
bare echo node answers 100 % of 2 kHz joint-state sets at 0.3 ms CPU each under it, against
56-70 % at 0.6-0.8 ms under the SingleThreadedExecutor, which rebuilds its wait set in Python
for every message), else the ``SingleThreadedExecutor`` (if rclpy has no EventsExecutor, or
with the environment variable ``COOP_ID_NODE_EXECUTOR=single``; rclpy 7.1.6's
MultiThreadedExecutor adds tens of milliseconds of latency to a 1 kHz stream and now and then
seconds). /diagnostics (``id_node: control``, ``executor``) says which one runs. The
EventsExecutor of rclpy 7.1.6 is experimental, and the node works around what it lacks:
    * its ``spin()`` busy-waits (a wait without deadline) and starves the middleware threads
      (nothing is answered, SIGINT neither): the node spins it in bounded waits
      (``spin_until_future_complete`` of a "kick" future, 1 s at a time);
    * it calls coroutine callbacks without awaiting them (subscriptions; services even send
      the coroutine as the response and fail), ignores callback groups, and resumes a task
      blocked on a future only after some later event: the reference subscription and the
      capacity service are therefore plain callbacks that start a task (:meth:`_serialized`),
      the tasks run one after the other in arrival order (what their mutually exclusive
      callback group did before), the capacity response is sent by its task, and whatever
      completes a task's future (the job thread, a finished task) kicks the executor.
Each reference or capacity task hands its job to a job thread (which waits for the worker
process) and awaits it, so the executor keeps serving joint states, parameters and timers
meanwhile. A joint-state callback also takes what the arms' queues already hold, one message
per arm in turn (:meth:`IdNode._on_joint_states`): the EventsExecutor delivers a whole burst
of one arm's messages before the other's, which would leave most of them unpaired.
"""
from __future__ import annotations

import json
import math
from array import array
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future, Task
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from coop_dynamics.load.envelope import torque_envelope
from coop_dynamics.load.report import capacity_report
from coop_dynamics.control.controller import Controller
from coop_dynamics.errors import CoopDynamicsError, SingularConfigurationError
from coop_dynamics.model.kinematics import loop_closure_error, object_pose
from coop_dynamics.model.system import System
from coop_dynamics.model.config import default_config_path, load_system
from coop_dynamics.nodes._executors import executor_choice, shutdown_executor
from coop_dynamics.nodes._executors import make_executor as _make_executor
from coop_dynamics.nodes._startup import run_node, set_up_or_destroy
from coop_dynamics.dynamics.kernel import workspace_for
from coop_dynamics.model.rotations import quaternion_to_matrix
from coop_dynamics.dynamics.simulation import Trajectory
from coop_dynamics.dynamics.trajectory import ObjectPath, closed_chain_ik
from msg_adapters import (
    InvalidJointState,
    InvalidReference,
    JointStateMapper,
    ObjectReference,
    diagnostic_array,
    diagnostic_status,
    effort_command_msg,
    reference_from_msg,
)

NODE_NAME = 'id_node'
POLICIES = ('hold_last', 'zero', 'stop')
ENVELOPE_POLICIES = ('report', 'saturate', 'refuse')
#: s between the checks for silent arms (input_timeout)
WATCHDOG_PERIOD = 0.05
PAYLOADS = ('object', 'point')
DEFAULT_KP = 100.0
DEFAULT_KD = 20.0
#: compute times kept for the p50/p99 on /diagnostics
TIMING_WINDOW = 2000
#: environment variable choosing the executor: ``events`` (default) or ``single``
EXECUTOR_ENV = 'COOP_ID_NODE_EXECUTOR'
#: s per bounded EventsExecutor wait (a kick or the context's shutdown ends one earlier)
EVENTS_SPIN_PERIOD = 1.0
#: joint-state messages one subscription callback takes from the arms' queues (besides its own)
#: before it returns to the executor (timers, parameters, the reference)
DRAIN_LIMIT = 40

_RELIABLE_10 = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: joint states: a reader history of 100 sets (0.1 s at 1 kHz). A KEEP_LAST reader drops its
#: oldest sample when full: with 10, a 10-20 ms hiccup of this process (seen under load on two
#: cores) lost 10-16 sets at 1 kHz; the node answers them late instead, within input_timeout
_JOINT_STATE_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: publishers: a writer history of 1000 (a reliable KEEP_LAST writer drops its oldest sample when
#: full, acknowledged or not: with 10, a recorder 10 sets behind lost commands; see plant_node)
_RELIABLE_PUB = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: like reference_node's publisher (and /robot_description): a late joiner still gets it
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
#: the capacity service: a burst of queries waits in the queue instead of being dropped
SERVICE_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)


class StartupError(CoopDynamicsError):
    """The node cannot start (bad config file or parameter); the message is one line."""



# ------------------------------------------------------------------------------- helpers
def _ik_job(system: System, path: ObjectPath, q_start: np.ndarray, max_condition: float) -> Trajectory:
    return closed_chain_ik(system, path, q_start, max_condition=max_condition)


_JOBS = {'ik': _ik_job, 'capacity': capacity_report}


def _run_job(name: str, *args: Any) -> tuple[bool, Any]:
    """``(True, result)`` or ``(False, message)``: exceptions travel as text (some of the
    library's exception classes do not survive pickling)."""
    try:
        return True, _JOBS[name](*args)
    except (CoopDynamicsError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        return False, str(exc)


def worker_main() -> None:
    """The job worker process: pickled ``(name, args)`` on stdin -> pickled result on stdout.

    Started by :class:`_Worker` with SIGINT ignored (the node ends it) and at nice +10 (below
    the control path on a machine with few cores); exits at end of input. Anything the
    library prints goes to stderr, so stdout carries only results.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    results = os.fdopen(os.dup(1), 'wb')
    os.dup2(2, 1)
    jobs = sys.stdin.buffer
    while True:
        try:
            name, args = pickle.load(jobs)
        except EOFError:
            return
        pickle.dump(_run_job(name, *args), results, protocol=pickle.HIGHEST_PROTOCOL)
        results.flush()


class _Worker:
    """One long-lived child process running :func:`worker_main` (started on first use)."""

    COMMAND = ('import os, signal; signal.signal(signal.SIGINT, signal.SIG_IGN); os.nice(10); '
               'from coop_dynamics.nodes.id_node import worker_main; worker_main()')

    def __init__(self) -> None:
        self._proc: subprocess.Popen | None = None
        self._lock = threading.Lock()
        self.closed = False

    def call(self, name: str, *args: Any) -> tuple[bool, Any]:
        """Run a job; raises OSError/EOFError/pickle errors if the worker cannot run it."""
        with self._lock:
            if self.closed:
                raise EOFError('the node is shutting down')
            if self._proc is None or self._proc.poll() is not None:
                self._proc = subprocess.Popen(
                    [sys.executable, '-c', self.COMMAND], stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE, close_fds=True)
            proc = self._proc
        pickle.dump((name, args), proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
        proc.stdin.flush()
        return pickle.load(proc.stdout)

    def close(self) -> None:
        """End the worker now (a running job is abandoned)."""
        self.closed = True
        proc = self._proc
        if proc is None:
            return
        try:
            proc.stdin.close()
        except OSError:
            pass
        if proc.poll() is None:
            proc.terminate()
        try:
            proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class JobError(Exception):
    """A reference or capacity job failed; the message is the library's."""


class _Deferred:
    """What the capacity service's callback returns: the response is sent later, by a task."""

    __slots__ = ('request',)

    def __init__(self, request: Any) -> None:
        self.request = request

    @classmethod
    def marker(cls, request: Any, response: Any) -> '_Deferred':
        """The service callback (plain: rclpy 7.1.6's EventsExecutor cannot await one)."""
        return cls(request)


def _defer_responses(service: Any, start: Any) -> None:
    """Let ``service`` answer later: when its callback returns a :class:`_Deferred`, the
    executor's ``send_response(response, header)`` (both executors call the service's
    attribute) calls ``start(request, reply)`` instead, and ``reply(response)`` sends it."""
    send = service.send_response

    def send_response(response: Any, header: Any) -> None:
        if isinstance(response, _Deferred):
            start(response.request, lambda reply: send(reply, header))
        else:
            send(response, header)

    service.send_response = send_response


def _unit_quaternion_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """:func:`coop_dynamics.model.rotations.quaternion_to_matrix` of one quaternion (normalised the
    same way), on Python floats: ~3 us instead of ~100 us, once per joint-state set."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not n >= 1e-12 or not math.isfinite(n):
        return quaternion_to_matrix(np.array([x, y, z, w]))  # raises its ValueError
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def object_path_of(ref: ObjectReference) -> ObjectPath:
    """The :class:`ObjectPath` (what :func:`closed_chain_ik` follows) of a reference's points."""
    return ObjectPath(
        np.array(ref.t), np.array(ref.position), quaternion_to_matrix(ref.quaternion),
        np.hstack([ref.linear_velocity, ref.angular_velocity]),
        np.hstack([ref.linear_acceleration, ref.angular_acceleration]))


def _numbers(name: str, value: Any) -> float | list[float]:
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


def _positive(name: str, value: Any, minimum: float = 0.0) -> float:
    v = _numbers(name, value)
    if isinstance(v, list) or not (math.isfinite(v) and v > minimum):
        raise ValueError(f'{name} must be one finite number > {minimum:g}, got {value!r}')
    return v


def _gains(name: str, value: Any) -> float | list[float]:
    v = _numbers(name, value)
    if not all(math.isfinite(x) and x >= 0.0 for x in (v if isinstance(v, list) else [v])):
        raise ValueError(f'{name} must be finite and >= 0, got {v!r}')
    return v


def _nonnegative(name: str, value: Any) -> float:
    v = _numbers(name, value)
    if isinstance(v, list) or not (math.isfinite(v) and v >= 0.0):
        raise ValueError(f'{name} must be one finite number >= 0, got {value!r}')
    return v


def _choice(name: str, value: Any, choices: Sequence[str]) -> str:
    if value not in choices:
        raise ValueError(f'{name} must be one of {", ".join(choices)}, got {value!r}')
    return value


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


@dataclass
class _Reference:
    """A reference as the control path uses it.

    ``fixed`` holds (position, rotation, twist, acceleration) for a setpoint or the initial
    hold; a trajectory is sampled from ``ref``; ``trajectory`` is its IK joint trajectory.
    """

    kind: str  # 'hold' | 'setpoint' | 'trajectory'
    ref: ObjectReference | None = None
    stamp: float = 0.0
    fixed: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    trajectory: Trajectory | None = None
    ik_seconds: float = 0.0


# ---------------------------------------------------------------------------------- node
class IdNode(Node):
    """The inverse-dynamics node (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        set_up_or_destroy(self, self._setup)

    # ------------------------------------------------------------------ set-up
    def _declare(self, name: str, default: Any, description: str, *, read_only: bool = False,
                 dynamic: bool = False, constraints: str = '') -> Any:
        descriptor = ParameterDescriptor(description=description, read_only=read_only,
                                         dynamic_typing=dynamic, additional_constraints=constraints)
        try:
            return self.declare_parameter(name, default, descriptor).value
        except Exception as exc:  # rclpy's InvalidParameterTypeException and friends
            raise StartupError(f'parameter {name}: {exc}') from None

    def _setup(self) -> None:
        try:
            default_config = str(default_config_path())
        except FileNotFoundError:
            default_config = ''
        config = self._declare('config', default_config,
                               'system YAML file (arms, object, motors); read at start only',
                               read_only=True)
        if not config:
            raise StartupError("no system config: set the 'config' parameter to a YAML file")
        try:
            system = load_system(config)
        except CoopDynamicsError as exc:
            raise StartupError(f'config: {exc}') from None
        self.system: System = system
        self.config_path = config
        n = system.dof

        values = {
            'distribution': self._declare(
                'distribution', 'zero_internal', 'force distribution among the arms',
                constraints='zero_internal | optimal'),
            'joint_weights': self._declare(
                'joint_weights', [1.0] * n, 'diagonal of Q for optimal, one per joint (config order), > 0',
                dynamic=True, constraints=f'{n} numbers > 0'),
            'kp': self._declare(
                'kp', DEFAULT_KP, 'task-space stiffness 1/s^2 (x, y, z, rx, ry, rz, world axes); 0 = feed-forward',
                dynamic=True, constraints='one number or 6 numbers >= 0'),
            'kd': self._declare(
                'kd', DEFAULT_KD, 'task-space damping 1/s (x, y, z, rx, ry, rz, world axes)',
                dynamic=True, constraints='one number or 6 numbers >= 0'),
            'input_timeout': self._declare(
                'input_timeout', 0.1, 's: max stamp spread within a joint-state set; older input is stale',
                dynamic=True, constraints='> 0'),
            'max_condition': self._declare(
                'max_condition', 1e8, 'arm Jacobian condition number treated as singular',
                dynamic=True, constraints='> 1'),
            'payload': self._declare(
                'payload', system.payload, 'what the capacity service calls payload',
                constraints='object | point'),
            'on_invalid_input': self._declare(
                'on_invalid_input', 'hold_last', 'effort commands published when an input is rejected',
                constraints='hold_last | zero | stop'),
            'wait_for_reference': self._declare(
                'wait_for_reference', False, 'publish nothing until a reference is accepted (no initial hold)'),
            'loop_tolerance': self._declare(
                'loop_tolerance', 1e-3, 'largest loop-closure error (m, rad) of a joint-state set; 0 = no check',
                dynamic=True, constraints='>= 0'),
            'envelope_policy': self._declare(
                'envelope_policy', 'report', 'torques outside the motor envelope: report, saturate or refuse',
                constraints='report | saturate | refuse'),
        }
        reference_topic = self._declare(
            'reference_topic', '/object/reference', 'object reference topic (latched)', read_only=True)
        diagnostics_period = self._declare(
            'diagnostics_period', 0.5, 's between /diagnostics messages', read_only=True, dynamic=True)
        try:
            diagnostics_period = _positive('diagnostics_period', diagnostics_period)
            self._controller = Controller(system)
            self._controller.warm_up()  # every method once now: switching at run time never stalls
            self._settings = self._validate(values)
        except ValueError as exc:
            raise StartupError(f'parameter {exc}') from None
        self._param_values = values

        # --- control-path state (owned by the default callback group) ---------------------
        arms = system.arms
        self._r = len(arms)
        self._mappers = [JointStateMapper(arm.joint_names, monotonic=True) for arm in arms]
        self._q = np.zeros(n)
        self._dq = np.zeros(n)
        self._q_views = [self._q[sl] for sl in system.arm_slices]
        self._dq_views = [self._dq[sl] for sl in system.arm_slices]
        self._slices = system.arm_slices
        self._fresh = [False] * self._r
        self._n_fresh = 0
        self._stamps = [0.0] * self._r
        self._stamp_msgs: list[Any] = [None] * self._r  # header.stamp of each arm's current state
        self._rx = [0] * self._r
        self._rx_time = [0.0] * self._r  # time.monotonic() of the last message, s
        self._silent = [False] * self._r  # input_timeout passed since the arm's last message
        self._timeouts = [0] * self._r
        self._unpaired = [0] * self._r
        self._ref: _Reference | None = None
        self._ref_source: _Reference | None = None
        self._t0 = 0.0
        self._t_ref = float('nan')
        self._q_last: np.ndarray | None = None
        self._last_tau = np.zeros(n)
        self._have_command = False
        self._rejected: dict[str, int] = {}
        self._warned: dict[str, tuple[float, int]] = {}  # key -> (time of the last line, lines held back)
        self._sets = 0
        self._waiting = 0
        self._commands = 0
        self._held = 0
        self._saturated_sets = 0
        self._last_saturated = self._no_saturation = np.zeros(n, dtype=bool)
        self._last_out: Any = None
        self._last_singular: SingularConfigurationError | None = None
        self._last_loop_error = float('nan')
        loop_ws = workspace_for(system)  # the compiled kernel's loop_closure_error, if built
        self._loop_error = loop_ws.loop_error if loop_ws is not None else (lambda q: loop_closure_error(system, q))
        self._times = np.zeros(TIMING_WINDOW)
        self._step_times = np.zeros(TIMING_WINDOW)
        self._n_times = 0
        self._stall = system.stall_torques
        self._task_rows = list(system.task_rows)
        self._d = system.task_dim
        self._wrench6 = [0.0] * 6
        self._arm_bounds = [(sl.start, sl.stop) for sl in system.arm_slices]
        self._diag_prev = (time.monotonic(), [0] * self._r, 0, 0)

        # --- reference / capacity state (owned by the service callback group) -------------
        self._latest_ref: _Reference | None = None  # the accepted reference; read by control
        self._ref_rejected: dict[str, int] = {}
        self._ref_received = 0
        self._ik_running = False
        self._ik_error = ''
        self._capacity_status: DiagnosticStatus | None = None
        self._capacity_cache: tuple[Any, tuple[Any, ...], str] | None = None  # (reference, settings, JSON)
        self._worker = _Worker()
        self._worker_failed = False
        self._job_thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix='id_node_jobs')

        # --- interfaces ----------------------------------------------------------------------
        self.executor_kind = 'single'  # set by main() / run_executor()
        self._kick_future: Future | None = None  # EventsExecutor: done = end the current wait
        self._serial_tail: Future | None = None  # done when the last started task has finished
        self._cmd_msgs: list[Float64MultiArray] = []
        self._cmd_pubs = []
        for arm in arms:
            self._cmd_pubs.append(self.create_publisher(
                Float64MultiArray, f'/{arm.name}/effort_commands', _RELIABLE_PUB))
            self._cmd_msgs.append(effort_command_msg(np.zeros(arm.dof)))
        self._zero_msgs = [effort_command_msg(np.zeros(arm.dof)) for arm in arms]
        self._wrench_pub = self.create_publisher(WrenchStamped, '/object/internal_wrench', _RELIABLE_PUB)
        self._wrench_msg = WrenchStamped()
        self._wrench_msg.header.frame_id = 'world'
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', _RELIABLE_10)
        # control path: the default (mutually exclusive) group, shared with the parameter
        # services and the diagnostics timer, so settings never change mid-step
        self._js_subs = [
            self.create_subscription(JointState, f'/{arm.name}/joint_states',
                                     lambda msg, k=k: self._on_joint_states(k, msg), _JOINT_STATE_QOS)
            for k, arm in enumerate(arms)]
        self._drain = True  # False if this rclpy's subscriptions cannot be read directly
        self.create_subscription(MultiDOFJointTrajectory, reference_topic,
                                 lambda msg: self._serialized(self._on_reference, msg), LATCHED)
        service = self.create_service(Trigger, '~/query_capacity', _Deferred.marker,
                                      qos_profile=SERVICE_QOS)
        _defer_responses(service, lambda request, reply: self._serialized(
            self._answer_capacity, request, reply))
        self.create_timer(diagnostics_period, self._publish_diagnostics)
        self.create_timer(WATCHDOG_PERIOD, self._watchdog)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        s = self._settings
        self.get_logger().info(
            f'ready: {system.name} ({self._r} arms, {n} joints, {system.workspace}) from {config}; '
            f'distribution {s.method}, kp {s.kp.tolist()}, kd {s.kd.tolist()}; '
            f'joint states on {", ".join(f"/{a.name}/joint_states" for a in arms)}, reference on '
            f'{reference_topic}; until a reference arrives: '
            f'{"no output" if s.wait_for_reference else "holding the current object pose"}')

    # ------------------------------------------------------------------ parameters
    def _validate(self, values: dict[str, Any]) -> Settings:
        """Settings from parameter values; applies the controller part atomically.

        Raises:
            ValueError: the first bad value, its message naming the parameter.
        """
        policy = _choice('on_invalid_input', values['on_invalid_input'], POLICIES)
        wait = values['wait_for_reference']
        if not isinstance(wait, bool):
            raise ValueError(f'wait_for_reference must be true or false, got {wait!r}')
        payload = _choice('payload', values['payload'], PAYLOADS)
        timeout = _positive('input_timeout', values['input_timeout'])
        max_cond = _positive('max_condition', values['max_condition'], 1.0)
        kp = _gains('kp', values['kp'])
        kd = _gains('kd', values['kd'])
        weights = _numbers('joint_weights', values['joint_weights'])
        if not isinstance(weights, list):
            weights = [weights]
        method = values['distribution']
        if not isinstance(method, str):
            raise ValueError(f'distribution must be a string, got {method!r}')
        loop_tolerance = _nonnegative('loop_tolerance', values['loop_tolerance'])
        envelope = _choice('envelope_policy', values['envelope_policy'], ENVELOPE_POLICIES)
        c = self._controller
        c.configure(method=method, weights=weights, kp=kp, kd=kd)  # atomic; ValueError names it
        c.max_condition = max_cond
        return Settings(c.method, c.weights, c.kp, c.kd, timeout, max_cond, payload, policy, wait,
                        loop_tolerance, envelope)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        values = dict(self._param_values)
        for p in params:
            if p.name in ('config', 'reference_topic', 'diagnostics_period'):
                return SetParametersResult(
                    successful=False, reason=f'{p.name} is read-only at runtime: restart the node to change it')
            if p.name in values:
                if p.type_ == Parameter.Type.NOT_SET:
                    return SetParametersResult(successful=False, reason=f'{p.name} cannot be undeclared')
                values[p.name] = p.value
        try:
            settings = self._validate(values)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        old = self._settings
        self._settings = settings
        self._param_values = values
        changed = ', '.join(p.name for p in params)
        if settings.method != old.method or not np.array_equal(settings.kp, old.kp) \
                or not np.array_equal(settings.kd, old.kd):
            self.get_logger().info(
                f'{changed} set: distribution {settings.method}, kp {settings.kp.tolist()}, kd {settings.kd.tolist()}')
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ control path
    def _on_joint_states(self, k: int, msg: JointState) -> None:
        """Subscription callback: arm ``k``'s message, then what the arms' queues already hold,
        one message per arm in turn (at most DRAIN_LIMIT).

        The EventsExecutor hands over every queued message of one subscription before the
        next's: after a burst (a publisher that stalled) arm 1's states would all replace each
        other before arm 2's first arrived, and one set in ten would be computed. Taking the
        queues in turn pairs them as they were sent (as the SingleThreadedExecutor, which takes
        one message per ready subscription per wake-up, does), and saves an executor round
        per message. What is taken here is not delivered again (the executor's take finds an
        empty queue).
        """
        self._on_joint_state(k, msg)
        if not self._drain:
            return
        subs, r = self._js_subs, self._r
        j, empty, budget = k, 0, DRAIN_LIMIT
        while budget > 0 and empty < r:
            j = j + 1 if j + 1 < r else 0
            sub = subs[j]
            try:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
            except InvalidHandle:  # destroyed: shutting down
                return
            except (AttributeError, TypeError) as exc:  # another rclpy: one message per callback
                self._drain = False
                self.get_logger().warn(f'joint-state queues cannot be read directly ({exc!r}); '
                                       'one message per executor callback')
                return
            if taken is None:
                empty += 1
                continue
            empty = 0
            budget -= 1
            self._on_joint_state(j, taken[0])

    def _on_joint_state(self, k: int, msg: JointState) -> None:
        t_start = time.perf_counter()
        now = time.monotonic()
        if self._silent[k] or (self._rx[k] and now - self._rx_time[k] > self._settings.input_timeout):
            self._silent[k] = False
            self._mappers[k].reset_stamp()  # after a silence the stream may restart its clock
        self._rx[k] += 1
        self._rx_time[k] = now
        try:
            q, dq, _, stamp = self._mappers[k].convert(msg)
        except InvalidJointState as exc:
            if self._fresh[k]:
                self._fresh[k] = False
                self._n_fresh -= 1
            self._reject('joint_state.' + exc.field, f'{self.system.arms[k].name}: {exc}')
            return
        np.copyto(self._q_views[k], q)
        np.copyto(self._dq_views[k], dq)
        self._stamps[k] = stamp
        self._stamp_msgs[k] = msg.header.stamp
        if not self._fresh[k]:
            self._fresh[k] = True
            self._n_fresh += 1
            if self._n_fresh == self._r:
                self._compute(t_start)
        else:
            self._unpaired[k] += 1
            arms = self.system.arms
            waiting = [arms[j].name for j in range(self._r) if not self._fresh[j]]
            self._warn(f'unpaired.{k}',
                       f'{arms[k].name}: joint state replaced by the next one before {", ".join(waiting)} sent one '
                       f'({self._unpaired[k]} so far); one command per complete set')

    def _compute(self, t_start: float) -> None:
        """One control step on the complete set in ``self._q``, ``self._dq``."""
        stamps = self._stamps
        t_js = max(stamps)
        self._fresh = [False] * self._r
        self._n_fresh = 0
        if t_js - min(stamps) > self._settings.input_timeout:
            self._reject('stale', 'joint states of one set are more than input_timeout apart '
                         f'(stamps {stamps}); waiting for a consistent set')
            return
        q, dq = self._q, self._dq
        accepted = self._latest_ref
        if accepted is None and self._settings.wait_for_reference:
            self._waiting += 1
            return
        tol = self._settings.loop_tolerance
        if tol > 0.0:
            err = self._last_loop_error = self._loop_error(q)
            if not err <= tol:
                self._reject('loop_closure', f'the joint states do not close the loop through the object: '
                             f'error {err:.3g} (m, rad) > loop_tolerance {tol:g} (stamp {t_js:.9f} s)')
                return
        self._sets += 1
        if accepted is not self._ref_source or self._ref is None:
            self._switch_reference(accepted, q, t_js)
        ref = self._ref
        if ref.fixed is not None:
            pos, rot, vel, acc = ref.fixed
        else:
            t_ref = t_js - self._t0
            self._t_ref = t_ref
            v = ref.ref.sample(t_ref).vector
            pos, rot, vel, acc = v[0:3], _unit_quaternion_matrix(*v[3:7].tolist()), v[7:13], v[13:19]
        t_step = time.perf_counter()
        try:
            out = self._controller.step(q, dq, pos, rot, vel, acc)
        except (CoopDynamicsError, ArithmeticError, np.linalg.LinAlgError) as exc:
            if isinstance(exc, SingularConfigurationError):
                self._last_singular = exc
            self._reject('singular' if isinstance(exc, ArithmeticError) else 'core_error', str(exc))
            return
        t_step = time.perf_counter() - t_step
        res = out.result
        tau = res.tau
        taul = tau.tolist()  # the checks and messages on Python floats (cheaper than numpy for N ~ 6)
        if not all(map(math.isfinite, taul)):
            self._reject('non_finite_torque', f'the step gave non-finite torques {taul}')
            return
        lo, hi = torque_envelope(self.system, dq)
        sat = self._no_saturation
        if any(t > h or t < l for t, l, h in zip(taul, lo.tolist(), hi.tolist())):
            sat = (tau > hi) | (tau < lo)
            self._saturated_sets += 1
            envelope = self._settings.envelope_policy
            if envelope != 'report':
                if envelope == 'refuse':
                    self._last_saturated = sat
                    names = [j for j, flag in zip(self.system.joint_names, sat) if flag]
                    self._reject('envelope', f'torques outside the motor envelope at {", ".join(names)} '
                                 f'(envelope_policy refuse): {tau[sat].tolist()} N m')
                    return
                tau = np.clip(tau, lo, hi)
                taul = tau.tolist()
        # --- publish ---------------------------------------------------------------------
        for msg, pub, (a, b) in zip(self._cmd_msgs, self._cmd_pubs, self._arm_bounds):
            msg.data = array('d', taul[a:b])  # an array('d') is taken as is (a list is checked per item)
            pub.publish(msg)
        iw = res.internal_wrench.tolist()
        if iw and all(map(math.isfinite, iw)):
            w6 = self._wrench6
            for row, value in zip(self._task_rows, iw[:self._d]):
                w6[row] = value
            wm = self._wrench_msg
            wm.header.stamp = self._stamp_msgs[stamps.index(t_js)]  # the newest state's own stamp
            f, m = wm.wrench.force, wm.wrench.torque
            f.x, f.y, f.z, m.x, m.y, m.z = w6
            self._wrench_pub.publish(wm)
        # --- book-keeping (no allocation beyond the copies kept for diagnostics) -------------
        self._commands += 1
        self._have_command = True
        np.copyto(self._last_tau, tau)
        self._q_last = q.copy()
        self._last_out = out
        self._last_saturated = sat
        i = self._n_times % TIMING_WINDOW
        self._step_times[i] = t_step
        self._times[i] = time.perf_counter() - t_start
        self._n_times += 1

    def _switch_reference(self, accepted: _Reference | None, q: np.ndarray, t_js: float) -> None:
        """Make ``accepted`` the active reference (or the initial hold, if None) at this set."""
        self._ref_source = accepted
        if accepted is None:
            pos, rot = object_pose(self.system, q)
            self._ref = _Reference('hold', fixed=(np.array(pos), np.array(rot), np.zeros(6), np.zeros(6)))
            return
        self._ref = accepted
        self._t0 = accepted.stamp if accepted.stamp != 0.0 else t_js

    def _warn(self, key: str, text: str) -> None:
        """A warning, at most one per second per ``key`` (the others are counted into the next)."""
        now = time.monotonic()
        last = self._warned.get(key)
        if last is not None and now - last[0] < 1.0:
            self._warned[key] = (last[0], last[1] + 1)
            return
        self._warned[key] = (now, 0)
        more = f' [{last[1]} more since the last such line]' if last is not None and last[1] else ''
        self.get_logger().warn(text + more)

    def _reject(self, reason: str, text: str) -> None:
        """Count, warn (throttled) and apply the on_invalid_input policy."""
        self._rejected[reason] = self._rejected.get(reason, 0) + 1
        self._warn(reason, f'rejected input ({reason}): {text}')
        policy = self._settings.on_invalid_input
        if policy == 'stop':
            return
        if policy == 'zero':
            msgs = self._zero_msgs
        elif self._have_command:
            msgs = self._cmd_msgs  # still hold the last valid command
        else:
            return
        for msg, pub in zip(msgs, self._cmd_pubs):
            pub.publish(msg)
        self._held += 1

    def _watchdog(self) -> None:
        """Report every arm that has been silent for more than input_timeout (once per silence)."""
        now = time.monotonic()
        timeout = self._settings.input_timeout
        arms = self.system.arms
        quiet = [not self._rx[k] or now - self._rx_time[k] > timeout for k in range(self._r)]
        for k in range(self._r):
            if self._silent[k] or not self._rx[k] or not quiet[k]:
                continue
            self._silent[k] = True
            self._timeouts[k] += 1
            # (its last state still pairs with the others' if their stamps agree: sets are
            # judged by stamps, see input_timeout)
            alive = [arms[j].name for j in range(self._r) if not quiet[j]]
            policy = self._settings.on_invalid_input
            self._warn(f'timeout.{k}',
                       f'{arms[k].name}: no joint state for {now - self._rx_time[k]:.3f} s '
                       f'(input_timeout {timeout:g} s)'
                       + (f' while {", ".join(alive)} still send' if alive else '')
                       + '; no command until it resumes'
                       + ('; publishing zero torques (on_invalid_input zero)' if policy == 'zero' else ''))
            if policy == 'zero':
                for msg, pub in zip(self._zero_msgs, self._cmd_pubs):
                    pub.publish(msg)
                self._held += 1

    # ------------------------------------------------------------------ reference (service group)
    async def _on_reference(self, msg: MultiDOFJointTrajectory) -> None:
        self._ref_received += 1
        try:
            ref = reference_from_msg(msg)
        except InvalidReference as exc:
            key = 'reference.' + exc.field
            self._ref_rejected[key] = self._ref_rejected.get(key, 0) + 1
            self._warn(key, f'rejected reference: {exc}; keeping the previous reference')
            return
        # a setpoint's pose, like every point of a trajectory, must be reachable: closed-chain IK
        # (in the worker) before it is accepted, so an unreachable reference is refused up front
        q_start = self._q_last if self._q_last is not None else self.system.initial_positions
        self._ik_running = True
        t = time.perf_counter()
        try:
            traj = await self._job_async('ik', self.system, object_path_of(ref), np.array(q_start),
                                         self._settings.max_condition)
        except JobError as exc:
            if self._worker.closed:
                return
            self._ik_error = str(exc)
            self._ref_rejected['reference.ik'] = self._ref_rejected.get('reference.ik', 0) + 1
            what = 'setpoint' if len(ref) == 1 else f'trajectory of {len(ref)} points'
            self.get_logger().error(
                f'reference {what} rejected, closed-chain IK failed: {exc}; '
                'keeping the previous reference')
            self._diag_pub.publish(diagnostic_array(
                [self._reference_status()], self.get_clock().now()))
            return
        finally:
            self._ik_running = False
        seconds = time.perf_counter() - t
        self._ik_error = ''
        if len(ref) == 1:
            fixed = (ref.position[0].copy(), quaternion_to_matrix(ref.quaternion[0]),
                     np.concatenate([ref.linear_velocity[0], ref.angular_velocity[0]]),
                     np.concatenate([ref.linear_acceleration[0], ref.angular_acceleration[0]]))
            self._latest_ref = _Reference('setpoint', ref, ref.stamp, fixed, None, seconds)
            self.get_logger().info(f'setpoint reference: position {fixed[0].tolist()}')
            return
        self._latest_ref = _Reference('trajectory', ref, ref.stamp, None, traj, seconds)
        self.get_logger().info(
            f'trajectory reference: {len(ref)} points over {ref.duration:.3f} s '
            f'(t0 = {"header stamp " + format(ref.stamp, ".9f") if ref.stamp else "first joint-state set"}), '
            f'IK in {seconds:.2f} s')

    async def _answer_capacity(self, request: Trigger.Request, reply: Any) -> None:
        """The capacity service's task: compute (or take from the cache), then send the response."""
        try:
            response = await self._on_query_capacity(request, Trigger.Response())
        except Exception as exc:  # noqa: BLE001 - the client still gets an answer
            response = Trigger.Response(success=False,
                                        message=f'capacity computation failed: {type(exc).__name__}: {exc}')
            self.get_logger().error(response.message)
        try:
            reply(response)
        except Exception as exc:  # noqa: BLE001 - the client is gone, or the node is shutting down
            if self.context.ok():
                self.get_logger().warn(f'capacity response not sent: {exc}')

    async def _on_query_capacity(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        ref = self._latest_ref
        if ref is None or ref.trajectory is None:
            what = 'no reference has arrived' if ref is None else 'the current reference is a one-point setpoint'
            response.success = False
            response.message = (f'no whole-trajectory reference yet ({what}): publish a trajectory '
                                f'of two or more points on the reference topic')
            return response
        s = self._settings
        key = (s.method, tuple(s.weights.tolist()), s.payload)
        cached = self._capacity_cache
        if cached is not None and cached[0] is ref and cached[1] == key:
            response.success = True
            response.message = cached[2]
            return response
        try:
            report = await self._job_async('capacity', self.system, ref.trajectory, s.method, s.weights,
                                           s.payload)
        except JobError as exc:
            response.success = False
            response.message = f'capacity computation failed: {exc}'
            return response
        response.success = True
        response.message = json.dumps(report, sort_keys=True)
        self._capacity_cache = (ref, key, response.message)
        cap = report.get('capacity_kg')
        if report.get('feasible') and cap is not None:
            level, text = 'OK', (f"{cap:.6g} kg ({s.method}, payload {s.payload}), limited by "
                                 f"{report.get('limiting_joint')} at t = {report.get('limiting_time_s')} s")
        elif report.get('feasible'):
            level, text = 'OK', f'unbounded ({s.method}): {report.get("reason", "")}'
        else:
            level, text = 'WARN', f'no feasible payload ({s.method}): {report.get("reason", "")}'
        status = diagnostic_status(f'{NODE_NAME}: capacity', level, text, {'json': response.message})
        self._capacity_status = status
        self._diag_pub.publish(diagnostic_array([status], self.get_clock().now()))
        return response

    def _job(self, name: str, *args: Any) -> Any:
        """Run a job in the worker process (in this thread if it cannot start); JobError on failure."""
        worker = self._worker
        if self._worker_failed:
            ok, result = _run_job(name, *args)
        else:
            try:
                ok, result = worker.call(name, *args)
            except (OSError, EOFError, pickle.PickleError) as exc:
                if worker.closed:
                    raise JobError('the node is shutting down') from None
                self._worker_failed = True
                self.get_logger().warn(
                    f'worker process failed ({exc!r}); IK and capacity now run in a thread of this process')
                ok, result = _run_job(name, *args)
        if not ok:
            raise JobError(result)
        return result

    def _job_async(self, name: str, *args: Any) -> Future:
        """:meth:`_job` in the job thread; a Future to await (the executor is woken when it is done)."""
        future = Future()  # no executor: nothing is scheduled on it, the awaiting task polls it

        def run() -> None:
            try:
                future.set_result(self._job(name, *args))
            except JobError as exc:
                future.set_exception(exc)
            except Exception as exc:  # noqa: BLE001 - a bug must not end the node: the job fails
                future.set_exception(JobError(f'unexpected {type(exc).__name__}: {exc}'))
            self._wake_executor()

        self._job_thread.submit(run)
        return future

    def _wake_executor(self) -> None:
        """Make the executor look at its blocked tasks again (any thread)."""
        try:
            kick = self._kick_future
            if kick is not None:  # EventsExecutor: end the current bounded wait
                if not kick.done():
                    kick.set_result(None)
                return
            executor = self.executor
            if executor is not None:
                executor.wake()
        except Exception:  # noqa: BLE001 - the executor is gone (shutdown)
            pass

    def _serialized(self, coroutine_function: Any, *args: Any) -> Task | None:
        """Run ``coroutine_function(*args)`` as an executor task after every task started before.

        The reference subscription and the capacity service go through here: a query that
        arrives while a new reference's IK runs is answered once it is done. The task never
        raises (an exception would stop the executor): a bug is logged.
        """
        executor = self.executor
        if executor is None:
            return None
        previous, mine = self._serial_tail, Future()
        self._serial_tail = mine

        async def run() -> None:
            try:
                if previous is not None:
                    await previous
                await coroutine_function(*args)
            except Exception as exc:  # noqa: BLE001 - a bug must not end the node
                self.get_logger().error(
                    f'{getattr(coroutine_function, "__name__", "task")} failed: {type(exc).__name__}: {exc}')
            finally:
                mine.set_result(None)
                self._wake_executor()  # the next task may go on

        return executor.create_task(run)

    @property
    def joint_states_received(self) -> tuple[int, ...]:
        """Joint-state messages taken so far, per arm (config order), valid or not."""
        return tuple(self._rx)

    @property
    def commands_published(self) -> int:
        """Command sets published so far (one ``effort_commands`` message per arm each)."""
        return self._commands

    def destroy_node(self) -> None:
        worker = getattr(self, '_worker', None)
        if worker is not None:
            worker.close()
        jobs = getattr(self, '_job_thread', None)
        if jobs is not None:
            jobs.shutdown(wait=False, cancel_futures=True)
        super().destroy_node()

    # ------------------------------------------------------------------ diagnostics
    def _reference_status(self) -> DiagnosticStatus:
        acc = self._latest_ref
        active = self._ref
        values: dict[str, Any] = {
            'active': active.kind if active is not None else 'none (no joint states yet)',
            'accepted': acc.kind if acc is not None else 'none',
            'received': self._ref_received,
            'ik_running': self._ik_running,
        }
        if acc is not None and acc.ref is not None:
            values['points'] = len(acc.ref)
            values['duration_s'] = acc.ref.duration
            values['header_stamp_s'] = acc.stamp
        if active is not None and active.kind == 'trajectory':
            values['t0_s'] = self._t0
            values['t_ref_s'] = self._t_ref
        if acc is not None and acc.kind == 'trajectory':
            values['ik_seconds'] = acc.ik_seconds
        for key, count in sorted(dict(self._ref_rejected).items()):
            values[f'rejected.{key}'] = count
        if self._ik_error:
            values['ik_error'] = self._ik_error
            return diagnostic_status(f'{NODE_NAME}: reference', 'ERROR',
                                     f'last trajectory rejected: {self._ik_error}', values)
        return diagnostic_status(f'{NODE_NAME}: reference', 'OK',
                                 values['active'] if active is not None else 'waiting for joint states', values)

    def _publish_diagnostics(self) -> None:
        now_mono = time.monotonic()
        now = self.get_clock().now()
        s = self._settings
        prev_t, prev_rx, prev_cmds, prev_sets = self._diag_prev
        dt = max(now_mono - prev_t, 1e-9)
        self._diag_prev = (now_mono, list(self._rx), self._commands, self._sets)

        # inputs
        values: dict[str, Any] = {}
        stale = []
        for k, arm in enumerate(self.system.arms):
            values[f'{arm.name}.rate_hz'] = (self._rx[k] - prev_rx[k]) / dt
            values[f'{arm.name}.received'] = self._rx[k]
            age = now_mono - self._rx_time[k] if self._rx[k] else float('inf')
            values[f'{arm.name}.age_s'] = age
            values[f'{arm.name}.input_timeouts'] = self._timeouts[k]
            values[f'{arm.name}.unpaired'] = self._unpaired[k]
            if age > s.input_timeout:
                stale.append(arm.name)
        values['sets_computed'] = self._sets
        values['sets_waiting_for_reference'] = self._waiting
        values['command_rate_hz'] = (self._commands - prev_cmds) / dt
        values['commands'] = self._commands
        values['policy_publishes'] = self._held
        rejected = dict(self._rejected)
        values['rejected'] = sum(rejected.values())
        for key, count in sorted(rejected.items()):
            values[f'rejected.{key}'] = count
        if stale:
            level, text = 'WARN', f'stale input from {", ".join(stale)} (older than input_timeout {s.input_timeout:g} s)'
        elif rejected:
            level, text = 'OK', f'{sum(rejected.values())} inputs rejected so far'
        else:
            level, text = 'OK', 'all inputs fresh'
        inputs = diagnostic_status(f'{NODE_NAME}: inputs', level, text, values)

        # control
        values = {'distribution': s.method, 'kp': s.kp, 'kd': s.kd,
                  'on_invalid_input': s.on_invalid_input, 'envelope_policy': s.envelope_policy,
                  'loop_tolerance': s.loop_tolerance, 'loop_closure_error': self._last_loop_error,
                  'commands': self._commands, 'executor': self.executor_kind}
        singular = self._last_singular
        if singular is not None:
            values['singular.last_matrix'] = singular.what
            values['singular.last_condition'] = singular.condition_number
        n = min(self._n_times, TIMING_WINDOW)
        if n:
            last = (self._n_times - 1) % TIMING_WINDOW
            times = self._times[:n] * 1e6
            steps = self._step_times[:n] * 1e6
            values['compute_us.last'] = float(times[last])
            values['compute_us.p50'] = float(np.percentile(times, 50))
            values['compute_us.p99'] = float(np.percentile(times, 99))
            values['compute_us.max'] = float(times.max())
            values['step_us.p50'] = float(np.percentile(steps, 50))
            values['step_us.p99'] = float(np.percentile(steps, 99))
            values['timing_window'] = n
        out = self._last_out
        level, text = 'OK', 'no command computed yet'
        if out is not None:
            err = out.error
            values['jacobian_condition'] = out.jacobian_condition
            values['tracking_error'] = err
            values['position_error_m'] = float(np.linalg.norm(err[:3]))
            values['rotation_error_rad'] = float(np.linalg.norm(err[3:]))
            values['tau'] = self._last_tau
            values['internal_wrench'] = out.result.internal_wrench
            sat = self._last_saturated
            names = [j for j, flag in zip(self.system.joint_names, sat) if flag]
            values['saturated_joints'] = ', '.join(names) if names else 'none'
            values['saturated_commands'] = self._saturated_sets  # sets outside the envelope, any policy
            values['max_torque_ratio'] = float(np.max(np.abs(self._last_tau) / self._stall))
            level, text = 'OK', f'{s.method}, position error {values["position_error_m"]:.3g} m'
            if names:
                done = {'report': '', 'saturate': ' (saturated)', 'refuse': ' (refused)'}[s.envelope_policy]
                level, text = 'WARN', f'torque outside the motor envelope at {", ".join(names)}{done}'
            elif out.jacobian_condition > s.max_condition / 100.0:
                level, text = 'WARN', f'near a singularity (Jacobian condition {out.jacobian_condition:.3g})'
        control = diagnostic_status(f'{NODE_NAME}: control', level, text, values)
        statuses = [inputs, control, self._reference_status()]
        if self._capacity_status is not None:
            statuses.append(self._capacity_status)
        self._diag_pub.publish(diagnostic_array(statuses, now))


def main(args: list[str] | None = None) -> int:
    """Run id_node until SIGINT/SIGTERM; 0 on a clean stop, 1 (one error line) if it cannot start."""
    choice: list[str] = []

    def make() -> IdNode:
        try:
            choice.append(executor_choice(EXECUTOR_ENV))
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        return IdNode()

    def spin(node: IdNode) -> int:
        executor = make_executor(node, choice[0])
        try:
            run_executor(node, executor)
        finally:
            shutdown_executor(executor)
        return 0

    return run_node(NODE_NAME, make, spin, setup_errors=(StartupError,), error_exit=1, args=args)


def make_executor(node: IdNode, choice: str = 'events') -> Any:
    """The executor for ``node`` (added to it): EventsExecutor if asked for and available."""
    executor, node.executor_kind = _make_executor(node, choice)
    return executor


def run_executor(node: IdNode, executor: Any) -> None:
    """Spin until the context shuts down (then ExternalShutdownException, or KeyboardInterrupt).

    An EventsExecutor spins in bounded waits (its ``spin()`` busy-waits in rclpy 7.1.6, see
    the module docstring): each ends after EVENTS_SPIN_PERIOD or when ``node`` kicks it, and
    the next one starts with the tasks that were blocked.
    """
    if node.executor_kind != 'events':
        executor.spin()
        return
    try:
        while True:
            kick = Future()
            node._kick_future = kick
            executor.spin_until_future_complete(kick, timeout_sec=EVENTS_SPIN_PERIOD)
    finally:
        node._kick_future = None


if __name__ == '__main__':
    sys.exit(main())
