"""Type stub of the compiled closed-chain kernel (``_chain_kernel.c`` + ``csrc/``, built by setup.py; optional).

Every array argument is a C-contiguous float64 buffer of the size the C code checks (a wrong
size or type raises ValueError, TypeError or BufferError); ``*_out`` / ``out`` are written in
place. Singular matrices and non-finite values raise ArithmeticError ("singular:..." or
"nonfinite:..."; coop_dynamics.dynamics.kernel turns them into the package's errors).
"""

import numpy as np

def arm_terms(consts: np.ndarray, arm: int, q: np.ndarray, dq: np.ndarray, out: np.ndarray, /) -> None: ...
def forward_dynamics(
    consts: np.ndarray,
    obj: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    tau: np.ndarray,
    ddq_out: np.ndarray,
    wrenches_out: np.ndarray,
    /,
) -> None: ...
def rk4_step(
    consts: np.ndarray,
    obj: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    tau: np.ndarray,
    h: float,
    q_out: np.ndarray,
    dq_out: np.ndarray,
    /,
) -> float: ...
def plant_step(
    consts: np.ndarray,
    obj: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    tau: np.ndarray,
    h: float,
    trigger: float,
    tolerance: float,
    q_out: np.ndarray,
    dq_out: np.ndarray,
    info: np.ndarray,
    /,
) -> None: ...
def violation(consts: np.ndarray, q: np.ndarray, dq: np.ndarray, /) -> float: ...
def project(
    consts: np.ndarray,
    obj: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    tolerance: float,
    q_out: np.ndarray,
    dq_out: np.ndarray,
    /,
) -> bool: ...
def loop_error(consts: np.ndarray, q: np.ndarray, /) -> float: ...
def object_state(consts: np.ndarray, q: np.ndarray, dq: np.ndarray, out: np.ndarray, /) -> None: ...
def inverse_dynamics(
    consts: np.ndarray,
    objs: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    ddq: np.ndarray,
    method: int,
    weights: np.ndarray,
    bounds: np.ndarray,
    out: np.ndarray,
    /,
) -> None: ...
def capacity(
    consts: np.ndarray,
    objs: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    ddq: np.ndarray,
    method: int,
    weights: np.ndarray,
    bounds: np.ndarray,
    m_a: float,
    m_b: float,
    eps: float,
    out: np.ndarray,
    /,
) -> None: ...
def capacity_scan(
    consts: np.ndarray,
    taus: np.ndarray,
    method: int,
    dq: np.ndarray,
    m_a: float,
    m_b: float,
    eps: float,
    out: np.ndarray,
    /,
) -> None: ...
def control_step(
    consts: np.ndarray,
    obj: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    ref_position: np.ndarray,
    ref_rotation: np.ndarray,
    ref_twist: np.ndarray,
    ref_acceleration: np.ndarray,
    settings: np.ndarray,
    method: int,
    out: np.ndarray,
    warm: np.ndarray = ...,
    /,
) -> int: ...
def condition_number(matrix: np.ndarray, rows: int, cols: int, /) -> float: ...
def constants() -> dict[str, int]: ...
def id_layout(consts: np.ndarray, method: int, /) -> dict[str, tuple[int, int]]: ...
def control_layout(consts: np.ndarray, method: int, /) -> dict[str, tuple[int, int] | dict[str, tuple[int, int]]]: ...
def closed_chain_ik(
    consts: np.ndarray,
    t: np.ndarray,
    pos: np.ndarray,
    rot: np.ndarray,
    vel: np.ndarray,
    acc: np.ndarray,
    q_start: np.ndarray,
    settings: np.ndarray,
    q_out: np.ndarray,
    dq_out: np.ndarray,
    ddq_out: np.ndarray,
    info: np.ndarray,
    /,
) -> int: ...
def reach_pass(
    envelope: np.ndarray,
    x_max: np.ndarray,
    x_bar: np.ndarray,
    fixed: np.ndarray,
    delta: np.ndarray,
    hint: np.ndarray,
    settings: np.ndarray,
    active: np.ndarray,
    x_out: np.ndarray,
    sets_out: np.ndarray,
    info: np.ndarray,
    /,
) -> None: ...
