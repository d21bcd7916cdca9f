"""Exception classes of coop_dynamics.

Every error raised on purpose by the library is one of these, with a message that
names the offending key, field or quantity, so that command-line tools and nodes can
print one clear line instead of a traceback.
"""

from __future__ import annotations

import os


class CoopDynamicsError(Exception):
    """Base class of every error raised on purpose by coop_dynamics."""


class ConfigError(CoopDynamicsError, ValueError):
    """A system description (YAML file or dict) is missing a key or holds a bad value.

    Attributes:
        key: dotted path of the offending key, e.g. ``arms[1].links[0].mass``.
        message: what is wrong with it.
        source: file the description came from, if any.
    """

    def __init__(self, key: str, message: str, source: str | None = None) -> None:
        self.key = key
        self.source = source
        self.message = message
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{key}: {message}")


class RobotDescriptionRequired(ConfigError):
    """A system description takes an arm's URDF from the ``robot_description`` topic
    (``urdf: {source: robot_description}``) and no URDF text was given: a node then waits for it."""


class SingularConfigurationError(CoopDynamicsError, ArithmeticError):
    """A matrix that must be inverted is singular (or too ill-conditioned) at a state.

    Attributes:
        what: name of the matrix (e.g. ``"J[arm1]"``).
        condition_number: its 2-norm condition number (``inf`` when exactly singular).
        sample: index of the trajectory sample, when a whole trajectory was processed.
    """

    def __init__(self, what: str, condition_number: float, sample: int | None = None) -> None:
        self.what = what
        self.condition_number = float(condition_number)
        self.sample = sample
        at = f" at sample {sample}" if sample is not None else ""
        super().__init__(
            f"{what} is singular{at} (condition number {self.condition_number:.3g}); "
            "the configuration is at or near a kinematic singularity"
        )


class LoopClosureError(CoopDynamicsError, ValueError):
    """Joint positions do not close the kinematic loop through the object."""


class TrajectoryError(CoopDynamicsError, ValueError):
    """A trajectory (CSV, reference or joint path) is malformed or cannot be followed."""


class NonFiniteError(CoopDynamicsError, ArithmeticError):
    """A result came out inf or NaN: an input (velocity, acceleration, weight, ...) is beyond the
    range where the arithmetic is meaningful. Nothing is written from such a result."""


class OutputFileError(CoopDynamicsError, OSError):
    """An output file cannot be written (disk full, permissions, ...); no partial file is left.

    Attributes:
        path: the file that was to be written.
    """

    def __init__(self, path: str | os.PathLike[str], exc: OSError) -> None:
        self.path = str(path)
        reason = exc.strerror or str(exc)
        super().__init__(f"{self.path}: cannot write the file ({reason}); nothing was written")
        self.errno = exc.errno
        self.strerror = exc.strerror
        self.filename = self.path

    def __str__(self) -> str:
        return self.args[0]


class RecordingError(CoopDynamicsError, OSError):
    """A bag cannot be created, written, read or recovered.

    Attributes:
        path: the bag folder or file concerned.
        errno: the OS error number when an OS call failed, else ``None``.
    """

    def __init__(self, path: str | os.PathLike[str], message: str, err: int | None = None) -> None:
        self.path = str(path)
        text = f"{self.path}: {message}"
        if err is not None:
            text += f" ({os.strerror(err)})"
        super().__init__(text)
        self.errno = err
        self.strerror = os.strerror(err) if err is not None else None
        self.filename = self.path

    def __str__(self) -> str:  # OSError's __str__ would print "[Errno ...]" forms
        return self.args[0]

    @classmethod
    def from_os_error(cls, path: str | os.PathLike[str], action: str, exc: OSError) -> "RecordingError":
        """Wrap an ``OSError`` of ``action`` (e.g. ``"cannot create the bag folder"``)."""
        if exc.errno is not None:
            return cls(path, action, exc.errno)
        return cls(path, f"{action} ({exc})")
