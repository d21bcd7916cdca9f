"""What decides a study's results, as hashes: the code, the kernel build, the system's files, the spec.

A study's fingerprint (:func:`study_identity`) is a mapping of named parts, each a short
SHA-256: ``code`` (the package version and the content of every Python file of the package,
:func:`code_version`), ``kernel`` (the compiled kernel's file, or ``numpy`` without one),
``config`` (the system YAML's bytes), ``urdf:<file>`` (every URDF file the config reads) and
``spec`` (the parsed spec minus presentation and scheduling). ``--resume`` compares them part by
part, so a refusal names what changed (:func:`changed_parts`), and the combined hash
(:func:`combined`) is written into every part file of the study. Paths are not hashed: moving a
study or its config does not change its identity, editing a file does.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, replace
from functools import lru_cache
from pathlib import Path
from typing import Any  # (a spec is a coop_dynamics.load.study.StudySpec: that module imports this one)

#: spec fields that do not decide any result (presentation, scheduling, run limits)
PRESENTATION_FIELDS = ("batch_size", "name", "references", "levels", "map_scale", "task_timeout_s", "config")
_PACKAGE = Path(__file__).resolve().parents[1]


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:16]


@lru_cache(maxsize=1)
def code_version() -> str:
    """``<version>+<hash>``: the package version and a hash of every ``.py`` file of the package.

    Computed once per process (a few ms); what the workers of a cluster must share with the driver.
    The same for the source tree and an installed copy of it (which holds the compiled kernel but
    not its C source: the kernel's build is :func:`kernel_build`'s).
    """
    from coop_dynamics import __version__

    h = hashlib.sha256()
    for path in sorted(_PACKAGE.rglob("*")):
        if path.suffix == ".py" and "__pycache__" not in path.parts:
            h.update(str(path.relative_to(_PACKAGE)).encode())
            h.update(path.read_bytes())
    return f"{__version__}+{h.hexdigest()[:12]}"


@lru_cache(maxsize=1)
def kernel_build() -> str:
    """A hash of the compiled kernel this process loads, or ``numpy`` (no compiled kernel)."""
    try:
        from coop_dynamics.dynamics import _chain_kernel
    except ImportError:
        return "numpy"
    path = getattr(_chain_kernel, "__file__", None)
    return _digest(Path(path).read_bytes()) if path else "builtin"


def config_sources(config: str | Path) -> list[Path]:
    """The system YAML and every URDF file its arms read (``urdf: {file: ...}``, ``package://`` resolved)."""
    from coop_dynamics.model.safe_yaml import load_yaml_file
    from coop_dynamics.model.urdf import PACKAGE_SCHEME, resolve_package_uri

    config = Path(config)
    out = [config]
    data = load_yaml_file(config)
    arms = data.get("arms") if isinstance(data, dict) else None
    for k, arm in enumerate(arms if isinstance(arms, list) else []):
        urdf = arm.get("urdf") if isinstance(arm, dict) else None
        file = urdf.get("file") if isinstance(urdf, dict) else None
        if not isinstance(file, str):
            continue
        if file.startswith(PACKAGE_SCHEME):
            path = resolve_package_uri(file, f"arms[{k}].urdf.file", str(config))
        else:
            path = Path(file) if Path(file).is_absolute() else config.resolve().parent / file
        if path not in out:
            out.append(path)
    return out


def spec_digest(spec: Any) -> str:
    """A hash of the spec's fields that decide results (not its name, figures, scheduling or config path)."""
    d = asdict(replace(spec))
    for key in PRESENTATION_FIELDS:
        d.pop(key, None)
    return _digest(json.dumps(d, sort_keys=True, default=str).encode())


def study_identity(spec: Any) -> dict[str, str]:
    """The named hashes that decide a study's results (module docstring)."""
    ident = {"code": code_version(), "kernel": kernel_build(), "spec": spec_digest(spec)}
    for k, path in enumerate(config_sources(spec.config)):
        try:
            data = path.read_bytes()
        except OSError as exc:
            from coop_dynamics.errors import ConfigError

            raise ConfigError("config", f"cannot read {path} ({exc.strerror or exc})") from None
        ident["config" if k == 0 else f"urdf:{path.name}"] = _digest(data)
    return ident


def combined(identity: dict[str, Any]) -> str:
    """One hash of the whole identity (what each part file carries)."""
    return _digest(json.dumps(identity, sort_keys=True).encode())


def changed_parts(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """The names whose hash differs (or that one side lacks), sorted: what a refused resume names."""
    return sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
