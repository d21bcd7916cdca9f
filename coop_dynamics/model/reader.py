"""Typed reading of a config mapping: every bad value is a :class:`ConfigError` naming its key path.

Shared by the YAML loader (:mod:`coop_dynamics.model.config`) and the URDF reader.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from coop_dynamics.errors import ConfigError
from coop_dynamics.model.rotations import rpy_to_matrix
from coop_dynamics.model.system import Motor


def _finite(value: int | float) -> float | None:
    """``float(value)`` when finite; None for inf, nan and integers beyond the float range."""
    try:
        number = float(value)
    except OverflowError:  # an integer of hundreds of digits
        return None
    return number if math.isfinite(number) else None


def _short(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters (a 400-digit number or a huge list stays one line)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**limit:
        return f"an integer of {len(str(abs(value)))} digits"
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class Reader:
    """Typed access to a nested mapping, raising :class:`ConfigError` with the key path."""

    def __init__(self, data: Any, path: str, source: str | None) -> None:
        self.data, self.path, self.source = data, path, source

    def error(self, message: str, key: str | None = None) -> ConfigError:
        where = self.path if key is None else (f"{self.path}.{key}" if self.path else key)
        return ConfigError(where or "<root>", message, self.source)

    def child(self, key: str | int) -> "Reader":
        if isinstance(key, int):
            return Reader(self.data[key], f"{self.path}[{key}]", self.source)
        return Reader(self.get(key), f"{self.path}.{key}" if self.path else key, self.source)

    def check_keys(self, allowed: Sequence[str]) -> None:
        """Reject keys not in ``allowed`` (a typo must not be silently ignored)."""
        self.require_mapping()
        for k in self.data:
            if k not in allowed:
                raise self.error(f"unknown key (expected one of {', '.join(sorted(allowed))})", str(k))

    def has(self, key: str) -> bool:
        return isinstance(self.data, Mapping) and key in self.data

    def items(self, what: str, count: int | None = None) -> list["Reader"]:
        """The children of a list, else a ConfigError "must be a list of <what>" (of ``count`` when given)."""
        if not isinstance(self.data, list) or (count is not None and len(self.data) != count):
            raise self.error(f"must be a list of {what}")
        return [self.child(i) for i in range(len(self.data))]

    def require_mapping(self) -> None:
        if not isinstance(self.data, Mapping):
            raise self.error(f"must be a mapping, got {type(self.data).__name__}")

    def get(
        self,
        key: str,
        default: Any = ...,
    ) -> Any:
        self.require_mapping()
        if key not in self.data:
            if default is ...:
                raise self.error("missing required key", key)
            return default
        return self.data[key]

    def number(self, key: str, default: Any = ..., positive: bool = False, nonneg: bool = False) -> float:
        value = self.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(f"must be a number, got {_short(value)}", key)
        value = _finite(value)
        if value is None:
            raise self.error(f"must be a finite number, got {_short(self.get(key, default))}", key)
        if positive and value <= 0:
            raise self.error(f"must be > 0, got {value!r}", key)
        if nonneg and value < 0:
            raise self.error(f"must be >= 0, got {value!r}", key)
        return value

    def vector(self, key: str, length: int | None, default: Any = ...) -> np.ndarray:
        value = self.get(key, default)
        if not isinstance(value, (list, tuple)) or isinstance(value, str):
            raise self.error(f"must be a list of numbers, got {_short(value)}", key)
        if length is not None and len(value) != length:
            raise self.error(f"must have {length} entries, got {len(value)}", key)
        out = []
        for item in value:
            if isinstance(item, bool) or not isinstance(item, (int, float)):
                raise self.error(f"must hold numbers only, got {_short(item)}", key)
            number = _finite(item)
            if number is None:
                raise self.error(f"must hold finite numbers, got {_short(item)}", key)
            out.append(number)
        return np.array(out)

    def string(self, key: str, default: Any = ..., choices: Sequence[str] | None = None) -> str:
        value = self.get(key, default)
        if not isinstance(value, str):
            raise self.error(f"must be a string, got {_short(value)}", key)
        if choices is not None and value not in choices:
            raise self.error(f"must be one of {', '.join(choices)}; got {value!r}", key)
        return value


def read_motors(r: Reader, n: int | None = None) -> list[Motor]:
    """``motors``: one ``{stall_torque, no_load_speed}`` per joint (``n`` of them when given)."""
    what = f"{n} motors (one per joint)" if n is not None else "motors (one per joint)"
    motors = []
    for m in r.child("motors").items(what, n):
        m.check_keys(("stall_torque", "no_load_speed"))
        motors.append(Motor(m.number("stall_torque", positive=True), m.number("no_load_speed", positive=True)))
    return motors


def read_pose(r: Reader, key: str) -> tuple[np.ndarray, np.ndarray]:
    """Read ``{xyz: [...], rpy: [...]}`` (both optional) as (position, rotation)."""
    if not r.has(key):
        return np.zeros(3), np.eye(3)
    p = r.child(key)
    p.require_mapping()
    for k in p.data:
        if k not in ("xyz", "rpy", "rpy_deg"):
            raise p.error("unknown key (expected xyz, rpy or rpy_deg)", str(k))
    xyz = p.vector("xyz", 3, [0.0, 0.0, 0.0])
    if p.has("rpy_deg"):
        rpy = np.radians(p.vector("rpy_deg", 3))
    else:
        rpy = p.vector("rpy", 3, [0.0, 0.0, 0.0])
    return xyz, rpy_to_matrix(rpy)


def box_inertia(mass: float, dims: np.ndarray) -> np.ndarray:
    """Inertia tensor of a uniform box about its centre, axes along its edges, kg m^2."""
    a, b, c = dims
    return mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


def read_inertia(r: Reader, key: str) -> np.ndarray:
    vals = r.vector(key, None)
    if len(vals) == 3:
        tensor = np.diag(vals)
    elif len(vals) == 6:
        ixx, iyy, izz, ixy, ixz, iyz = vals
        tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    else:
        raise r.error("must be [ixx, iyy, izz] or [ixx, iyy, izz, ixy, ixz, iyz]", key)
    eig = np.linalg.eigvalsh(tensor)
    if eig[0] < -1e-12:
        raise r.error("is not positive semi-definite", key)
    if eig[0] + eig[1] < eig[2] - 1e-9 * max(1.0, eig[2]):
        raise r.error("violates the triangle inequality of principal moments (physically impossible)", key)
    return tensor


def read_mass_properties(
    r: Reader, default_density: float | None, length: float | None
) -> tuple[float, np.ndarray, np.ndarray, tuple | None]:
    """mass, com, inertia (about COM) from explicit values or a box shape + density."""
    if r.has("box"):
        dims = r.vector("box", 3)
        if np.any(dims <= 0):
            raise r.error("box dimensions must be > 0", "box")
        if r.has("density"):
            density = r.number("density", positive=True)
        elif default_density is not None:
            density = default_density
        else:
            raise r.error("a box needs a density (here or at the top level)", "density")
        mass = density * float(np.prod(dims))
        if r.has("mass"):
            raise r.error("give either mass or box + density, not both", "mass")
        default_com = [length / 2.0, 0.0, 0.0] if length is not None else [0.0, 0.0, 0.0]
        com = r.vector("com", 3, default_com)
        return mass, com, box_inertia(mass, dims), tuple(float(x) for x in dims)
    mass = r.number("mass", positive=True)
    com = r.vector("com", 3, [length / 2.0, 0.0, 0.0] if length is not None else ...)  # (...: required)
    inertia = read_inertia(r, "inertia")
    return mass, com, inertia, None


def read_angles(r: Reader, key: str, n: int) -> np.ndarray | None:
    if r.has(key + "_deg"):
        return np.radians(r.vector(key + "_deg", n))
    if r.has(key):
        return r.vector(key, n)
    return None


def read_limits(r: Reader, n: int) -> np.ndarray | None:
    """An arm's joint position limits ``(n, 2)``, rad: ``limits`` (rad) or ``limits_deg``, one ``[lower, upper]``
    per joint (``null`` for a side without a limit); None when the arm gives none.

    Raises:
        ConfigError: not n pairs of numbers (or null), or a lower limit above its upper one.
    """
    key = "limits_deg" if r.has("limits_deg") else "limits" if r.has("limits") else None
    if key is None:
        return None
    data = r.get(key)
    if not isinstance(data, list) or len(data) != n:
        raise r.error(f"must be a list of {n} [lower, upper] pairs (one per joint)", key)
    out = np.empty((n, 2))
    for i, pair in enumerate(data):
        if not isinstance(pair, list) or len(pair) != 2:
            raise r.error(f"entry {i} must be a [lower, upper] pair, got {_short(pair)}", key)
        for j, v in enumerate(pair):
            if v is None:
                out[i, j] = -np.inf if j == 0 else np.inf
            elif isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v):
                out[i, j] = float(v)
            else:
                raise r.error(f"entry {i} must hold numbers (or null), got {_short(pair)}", key)
        if out[i, 0] > out[i, 1]:
            raise r.error(f"entry {i}: lower {pair[0]} > upper {pair[1]}", key)
    return np.radians(out) if key == "limits_deg" else out
