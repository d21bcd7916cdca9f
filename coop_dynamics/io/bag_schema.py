"""rosbag2's message definitions, type hashes and QoS profiles, as a bag stores them (no ROS import).

* Schema data: the *complete* message definition exactly as
  ``rosbag2_cpp::LocalMessageDefinitionSource`` builds it: the root ``.msg`` file verbatim, then
  for every nested type (depth first, dependencies of each definition in sorted order, each
  type once) ``"\\n" + "=" * 80 + "\\nMSG: pkg/Type\\n"`` and that type's ``.msg`` text
  (:func:`message_definition`). The ``.msg`` files come from ``<prefix>/share/<pkg>/msg/`` of the
  prefixes in ``AMENT_PREFIX_PATH`` and of this interpreter's prefix (where the ROS wheels put
  them), see :func:`share_prefixes`.
* Channel metadata ``topic_type_hash``: the ``RIHS01_...`` hash from
  ``share/<pkg>/msg/<Type>.json`` (:func:`type_hash`).
* Channel metadata ``offered_qos_profiles``: a YAML string of the publishers' QoS list,
  version-9 spelling: ``keep_last``, ``reliable``, ... (:func:`qos_profiles`, :func:`qos_yaml`).

rosbags' jazzy typestore is the fallback for definitions and type hashes of types whose
``.msg``/``.json`` files are not installed.
"""

from __future__ import annotations

import json
import os
import re
import sys
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from coop_dynamics.errors import ConfigError
from coop_dynamics.model.safe_yaml import load_yaml

__all__ = [
    "DEFAULT_QOS",
    "DEFINITION_DELIMITER",
    "MAX_QOS_YAML_BYTES",
    "QosMetadataError",
    "message_definition",
    "qos_profiles",
    "qos_yaml",
    "share_prefixes",
    "to_yaml",
    "type_hash",
]

#: delimiter line between the definitions of a complete ``ros2msg`` definition
DEFINITION_DELIMITER = "=" * 80
_INFINITE = {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE


# --------------------------------------------------------------------------------------------
# Message definitions and type hashes, as rosbag2 finds them
# --------------------------------------------------------------------------------------------

# rosbag2_cpp local_message_definition_source.cpp: field types of a .msg, #include of an .idl
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_IDL_INCLUDE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)')
_PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 string".split()
)
_ROS_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_2 = re.compile(rf"^({_ROS_NAME})/({_ROS_NAME})$")
_TYPE_3 = re.compile(rf"^({_ROS_NAME})/({_ROS_NAME})/({_ROS_NAME})$")


class _DefinitionNotFound(Exception):
    pass


def share_prefixes() -> list[Path]:
    """Install prefixes searched for ``share/<pkg>/``: ``AMENT_PREFIX_PATH``, then ``sys.prefix``."""
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for p in (Path(sys.prefix), Path(sys.base_prefix)):
        if p not in prefixes:
            prefixes.append(p)
    return prefixes


def _split_type(msgtype: str) -> tuple[str, str, str]:
    """``pkg/Type`` or ``pkg/ns/Type`` -> (pkg, ns, Type); ValueError otherwise."""
    if m := _TYPE_2.match(msgtype):
        return m[1], "msg", m[2]
    if m := _TYPE_3.match(msgtype):
        return m[1], m[2], m[3]
    raise ValueError(f"invalid message type name {msgtype!r}")


def _interface_file(msgtype: str, ext: str, prefixes: tuple[Path, ...]) -> Path | None:
    pkg, ns, name = _split_type(msgtype)
    for prefix in prefixes:
        candidate = prefix / "share" / pkg / ns / f"{name}{ext}"
        if candidate.is_file():
            return candidate
    return None


def _full_text(root: str, fmt: str, prefixes: tuple[Path, ...]) -> str:
    """rosbag2's ``LocalMessageDefinitionSource::get_full_text`` for one format (msg or idl)."""
    seen: set[str] = set()
    cache: dict[str, tuple[str, list[str]]] = {}

    def load(type_name: str) -> tuple[str, list[str]]:
        if type_name not in cache:
            path = _interface_file(type_name, f".{fmt}", prefixes)
            if path is None:
                raise _DefinitionNotFound(type_name)
            text = path.read_text(encoding="utf-8")
            if fmt == "msg":
                pkg = _split_type(type_name)[0]
                deps = {t if "/" in t else f"{pkg}/{t}" for t in _MSG_FIELD_TYPE.findall(text) if t not in _PRIMITIVES}
            else:
                deps = set(_IDL_INCLUDE.findall(text))
            cache[type_name] = (text, sorted(deps))
        return cache[type_name]

    def append(type_name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"definition of {root} nests too deeply")
        text, deps = load(type_name)
        out = [text]
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                out.append(f"\n{DEFINITION_DELIMITER}\n{fmt.upper()}: {dep}\n")
                out.append(append(dep, depth - 1))
        return "".join(out)

    result = append(root, 50)
    if fmt == "idl":
        result = f"{DEFINITION_DELIMITER}\nIDL: {root}\n" + result
    return result


@lru_cache(maxsize=None)
def _message_definition(msgtype: str, prefixes: tuple[Path, ...]) -> tuple[str, str]:
    for fmt, encoding in (("msg", "ros2msg"), ("idl", "ros2idl")):
        try:
            return encoding, _full_text(msgtype, fmt, prefixes)
        except ValueError:  # type name not understood
            break
        except (_DefinitionNotFound, OSError, UnicodeDecodeError, RecursionError):
            continue
    try:  # not installed here: rosbags' copy of the jazzy interfaces (comments stripped)
        text, _ = _typestore().generate_msgdef(msgtype, ros_version=2)
        return "ros2msg", text
    except Exception:
        return "unknown", ""  # what rosbag2 writes when it finds no definition


def message_definition(msgtype: str) -> tuple[str, str]:
    """Complete message definition of ``msgtype`` as rosbag2 would store it.

    Args:
        msgtype: ``pkg/msg/Type``.

    Returns:
        ``(encoding, text)``: ``("ros2msg", root .msg + "\\n" + "="*80 + "\\nMSG: pkg/Type\\n" +
        nested .msg ...)``; ``("ros2idl", ...)`` when only ``.idl`` files are installed;
        rosbags' generated text when neither is installed but rosbags knows the type;
        ``("unknown", "")`` otherwise.
    """
    return _message_definition(msgtype, tuple(share_prefixes()))


@lru_cache(maxsize=None)
def _type_hash(msgtype: str, prefixes: tuple[Path, ...]) -> str:
    try:
        path = _interface_file(msgtype, ".json", prefixes)
    except ValueError:
        return ""
    if path is not None:
        try:
            pkg, ns, name = _split_type(msgtype)
            full = f"{pkg}/{ns}/{name}"
            for entry in json.loads(path.read_text(encoding="utf-8")).get("type_hashes", []):
                if entry.get("type_name") == full and str(entry.get("hash_string", "")).startswith("RIHS01_"):
                    return str(entry["hash_string"])
        except (OSError, ValueError, AttributeError):
            pass
    try:
        return str(_typestore().hash_rihs01(msgtype))
    except Exception:
        return ""


def type_hash(msgtype: str) -> str:
    """``RIHS01_<sha256>`` type hash of ``msgtype`` (``""`` when it cannot be found).

    Read from ``share/<pkg>/msg/<Type>.json`` (written by rosidl with the interface package);
    falls back to rosbags' computation from its jazzy typestore.
    """
    return _type_hash(msgtype, tuple(share_prefixes()))


@lru_cache(maxsize=1)
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


# --------------------------------------------------------------------------------------------
# QoS profiles (rosbag2 metadata version 9 spelling)
# --------------------------------------------------------------------------------------------

_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available"}
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available"}
_LIVELINESS = {
    0: "system_default",
    1: "automatic",
    2: "manual_by_node",
    3: "manual_by_topic",
    4: "unknown",
    5: "best_available",
}

#: what a ROS publisher created with the default profile offers (depth 10, reliable, volatile)
DEFAULT_QOS: dict[str, Any] = {
    "history": "keep_last",
    "depth": 10,
    "reliability": "reliable",
    "durability": "volatile",
    "deadline": dict(_INFINITE),
    "lifespan": dict(_INFINITE),
    "liveliness": "automatic",
    "liveliness_lease_duration": dict(_INFINITE),
    "avoid_ros_namespace_conventions": False,
}


def _policy(value: Any, names: Mapping[int, str]) -> str:
    if isinstance(value, str):
        return value.lower()
    name = getattr(value, "name", None)  # rclpy / rosbags enums
    if isinstance(value, int) or hasattr(value, "value"):
        number = int(getattr(value, "value", value))
        if number in names:
            return names[number]
    return str(name).lower() if name else "unknown"


def _duration(value: Any) -> dict[str, int]:
    if isinstance(value, Mapping):
        return {"sec": int(value["sec"]), "nsec": int(value["nsec"])}
    if hasattr(value, "nanoseconds"):  # rclpy Duration (Infinite = 2**63 - 1 ns)
        ns = int(value.nanoseconds)
    elif hasattr(value, "sec") and hasattr(value, "nsec"):  # rosbags QosTime
        return {"sec": int(value.sec), "nsec": int(value.nsec)}
    else:
        ns = int(value)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _qos_dict(q: Any) -> dict[str, Any]:
    get = (lambda k, d=None: q.get(k, d)) if isinstance(q, Mapping) else (lambda k, d=None: getattr(q, k, d))
    out = dict(DEFAULT_QOS)
    out["history"] = _policy(get("history", out["history"]), _HISTORY)
    out["depth"] = int(get("depth", out["depth"]))
    out["reliability"] = _policy(get("reliability", out["reliability"]), _RELIABILITY)
    out["durability"] = _policy(get("durability", out["durability"]), _DURABILITY)
    for key in ("deadline", "lifespan", "liveliness_lease_duration"):
        out[key] = _duration(get(key, out[key]))
    out["liveliness"] = _policy(get("liveliness", out["liveliness"]), _LIVELINESS)
    out["avoid_ros_namespace_conventions"] = bool(get("avoid_ros_namespace_conventions", False))
    return out


class QosMetadataError(ValueError):
    """Offered-QoS metadata that is not rosbag2's YAML list of profiles (callers add the path)."""


#: largest ``offered_qos_profiles`` string parsed, bytes (a profile is ~400 bytes)
MAX_QOS_YAML_BYTES = 1 << 20


def qos_profiles(qos: Any) -> list[dict[str, Any]]:
    """Normalise offered QoS to rosbag2's version-9 list of dicts.

    Args:
        qos: ``None`` (one :data:`DEFAULT_QOS` profile), a YAML string as found in a bag, a
            mapping with rosbag2's keys, an object with rclpy ``QoSProfile`` / rosbags ``Qos``
            attributes, or a sequence of these (one entry per publisher).

    Raises:
        QosMetadataError: a string that is not YAML (within :mod:`coop_dynamics.model.safe_yaml`'s
            limits), or a profile with a missing or malformed entry.
    """
    if qos is None:
        return [dict(DEFAULT_QOS)]
    try:
        if isinstance(qos, (str, bytes)):
            text = qos.decode("utf-8") if isinstance(qos, bytes) else qos
            loaded = load_yaml(text, "offered_qos_profiles", max_bytes=MAX_QOS_YAML_BYTES) if text.strip() else []
            if loaded is None:
                return []
            if not isinstance(loaded, list):
                raise QosMetadataError(f"is a YAML {type(loaded).__name__}, not a list of profiles")
            if not all(isinstance(q, Mapping) for q in loaded):
                raise QosMetadataError("holds an entry that is not a QoS profile mapping")
            return [_qos_dict(q) for q in loaded]
        if isinstance(qos, Mapping) or hasattr(qos, "reliability") or not isinstance(qos, Sequence):
            return [_qos_dict(qos)]  # one profile (rosbags' Qos is a NamedTuple, hence the attribute test)
        return [_qos_dict(q) for q in qos]
    except QosMetadataError:
        raise
    except ConfigError as exc:
        raise QosMetadataError(str(exc).removeprefix("offered_qos_profiles: <file>: ")) from None
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError, UnicodeDecodeError) as exc:
        raise QosMetadataError(f"holds a malformed QoS profile ({type(exc).__name__}: {str(exc)[:120]})") from None


def to_yaml(data: Any) -> str:
    """YAML as rosbag2 writes it (block style, keys in the given order)."""
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False, allow_unicode=True)


def qos_yaml(profiles: list[dict[str, Any]]) -> str:
    """The ``offered_qos_profiles`` channel metadata string (yaml-cpp's ``Dump`` has no final newline)."""
    return to_yaml(profiles).rstrip("\n")
