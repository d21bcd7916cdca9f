"""ROS 2 parameter files: which node-name keys apply to a node, as rcl matches them.

A parameter file maps node names to ``ros__parameters``. A key is a fully qualified node name
(``/team1/id_node``; a key without the leading slash gets one: ``id_node`` is ``/id_node``) in
which ``*`` stands for one name token and ``**`` for any number of them: ``/**`` applies to
every node, ``/**/id_node`` to an id_node in any namespace (rcl's rule: ``/*`` is ``(/\\w+)``,
``/**`` is ``(/\\w+)*``, matched against the whole name). The shipped files use ``/**:``, so a
namespace or a renamed node still gets them; a key that matches no node is what silently did
nothing before (``id_node:`` under ``namespace:=/team1``): :func:`unmatched_files` names it.

No ROS here: the nodes (``coop_dynamics.nodes._startup``) and the team plan call these.
"""

from __future__ import annotations

import re
from typing import Any, Iterable, Mapping

#: the key the shipped parameter files use: every node that reads the file
ANY_NODE = "/**"
PARAMETERS_KEY = "ros__parameters"


def key_pattern(key: str) -> re.Pattern[str]:
    """The regular expression of a node-name key (``*``: one token, ``**``: any number)."""
    name = key if key.startswith("/") else "/" + key
    out = []
    for token in name.split("/")[1:]:
        out.append(r"(/\w+)*" if token == "**" else r"(/\w+)" if token == "*" else "/" + re.escape(token))
    return re.compile("".join(out) or "/")


def key_matches(key: str, node_fqn: str) -> bool:
    """Whether the parameter-file key ``key`` applies to the node of fully qualified name ``node_fqn``."""
    return key_pattern(key).fullmatch(node_fqn) is not None


def node_parameters(data: Mapping[str, Any] | None, node_fqn: str) -> dict[str, Any]:
    """The ``ros__parameters`` of every key of a loaded parameter file that applies to ``node_fqn``, merged in
    file order (a later key wins, as in rcl)."""
    out: dict[str, Any] = {}
    for key, section in (data or {}).items():
        if isinstance(key, str) and isinstance(section, Mapping) and key_matches(key, node_fqn):
            params = section.get(PARAMETERS_KEY)
            if isinstance(params, Mapping):
                out.update(params)
    return out


def unmatched_files(files: Iterable[tuple[str, Mapping[str, Any] | None]], node_fqn: str) -> list[str]:
    """One line per parameter file (path, loaded data) of which no key applies to ``node_fqn``: its parameters are
    not this node's (rcl says nothing)."""
    out = []
    for path, data in files:
        keys = [k for k in (data or {}) if isinstance(k, str)]
        if keys and not any(key_matches(k, node_fqn) for k in keys):
            shown = ", ".join(repr(k) for k in keys[:4]) + (", ..." if len(keys) > 4 else "")
            out.append(
                f"--params-file {path}: no key applies to this node {node_fqn} (keys {shown}): none of its "
                f"parameters is used; key them '{ANY_NODE}' (every node) or '/**/{node_fqn.rsplit('/', 1)[-1]}' "
                "(this node in any namespace)"
            )
    return out


def any_node_file(parameters: Mapping[str, Any]) -> dict[str, Any]:
    """A parameter file's content giving ``parameters`` to every node that reads it (``/**:``)."""
    return {ANY_NODE: {PARAMETERS_KEY: dict(parameters)}}
