"""YAML parsing with limits: every YAML file the package reads goes through :func:`load_yaml`.

``yaml.safe_load`` builds no arbitrary objects, but it has no limits: a 1.7 kB "billion laughs"
alias bomb (anchors nested in anchors) took 50 s and 3.4 GB once anything walked the result,
a deeply nested document overflows the stack, and a 5000-digit integer raises ``ValueError``
from the constructor. :func:`load_yaml` refuses, with a :class:`ConfigError` naming the file:

* a document over ``max_bytes`` (:data:`MAX_YAML_BYTES` by default);
* more than ``max_aliases`` aliases (``*name``, :data:`MAX_YAML_ALIASES`);
* more than :data:`MAX_YAML_NODES` nodes once aliases are expanded, or nesting deeper than
  :data:`MAX_YAML_DEPTH`;
* a key given twice in one mapping (PyYAML keeps the last silently; issue 25);
* a file that is not a regular file (a FIFO hung the reader), read by :func:`load_yaml_file`;
* anything else PyYAML cannot parse or construct (the line and column, when known).
"""

from __future__ import annotations

import os
from typing import Any

import yaml

from coop_dynamics.errors import ConfigError
from coop_dynamics.model.files import read_regular_file

__all__ = ["MAX_YAML_ALIASES", "MAX_YAML_BYTES", "MAX_YAML_DEPTH", "MAX_YAML_NODES", "load_yaml", "load_yaml_file"]

#: largest YAML document read, bytes (config/paper.yaml is 3 kB)
MAX_YAML_BYTES = 1 << 20
#: most aliases (``*anchor``) in one document (the shipped configs use none)
MAX_YAML_ALIASES = 64
#: most nodes (scalars, sequences, mappings) of a document with every alias expanded
MAX_YAML_NODES = 200_000
#: deepest nesting of sequences and mappings
MAX_YAML_DEPTH = 64


class _Refused(Exception):
    pass


class _LimitedLoader(yaml.SafeLoader):
    """``SafeLoader`` that counts aliases and nesting while it composes the node graph."""

    max_aliases = MAX_YAML_ALIASES

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._aliases = 0
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > self.max_aliases:
                raise _Refused(f"has more than {self.max_aliases} YAML aliases (*anchor references)")
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                raise _Refused(f"nests deeper than {MAX_YAML_DEPTH} levels")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def _expanded_size(root: yaml.Node, limit: int) -> int:
    """Nodes of the graph with every alias expanded (shared nodes counted at each use), up to ``limit``."""
    memo: dict[int, int] = {}

    def size(node: yaml.Node) -> int:
        key = id(node)
        if key in memo:
            return memo[key]
        memo[key] = limit + 1  # a cycle (a recursive alias) expands forever
        if isinstance(node, yaml.SequenceNode):
            total = 1 + sum(size(child) for child in node.value)
        elif isinstance(node, yaml.MappingNode):
            total = 1 + sum(size(k) + size(v) for k, v in node.value)
        else:
            total = 1
        total = min(total, limit + 1)
        memo[key] = total
        return total

    return size(root)


def _refuse_duplicate_keys(root: yaml.Node) -> None:
    """Raise :class:`_Refused` at the first mapping that repeats a scalar key (merge keys ``<<`` aside)."""
    seen: set[int] = set()
    stack = [root]
    while stack:
        node = stack.pop()
        if id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, yaml.MappingNode):
            keys: set[str] = set()
            for k, v in node.value:
                if isinstance(k, yaml.ScalarNode) and k.tag != "tag:yaml.org,2002:merge":
                    if k.value in keys:
                        raise _Refused(
                            f"repeats the key {k.value[:40]!r} in one mapping (line {k.start_mark.line + 1})"
                        )
                    keys.add(k.value)
                stack.extend((k, v))
        elif isinstance(node, yaml.SequenceNode):
            stack.extend(node.value)


def load_yaml(
    text: str, source: str | None = None, *, max_bytes: int = MAX_YAML_BYTES, max_aliases: int = MAX_YAML_ALIASES
) -> Any:
    """Parse one YAML document within the limits above (``None`` for an empty document).

    Raises:
        ConfigError: key ``<file>``, naming ``source`` and the limit or the parse error.
    """
    size = len(text.encode("utf-8", "surrogatepass")) if len(text) * 4 > max_bytes else len(text)
    if size > max_bytes:
        raise ConfigError("<file>", f"is {size} bytes; YAML documents over {max_bytes} bytes are refused", source)
    loader: _LimitedLoader | None = None
    try:
        loader = _LimitedLoader(text)  # (its Reader raises on a non-printable character)
        loader.max_aliases = int(max_aliases)
        node = loader.get_single_node()
        if node is None:
            return None
        if _expanded_size(node, MAX_YAML_NODES) > MAX_YAML_NODES:
            raise _Refused(f"expands to more than {MAX_YAML_NODES} YAML nodes (through aliases)")
        _refuse_duplicate_keys(node)
        return loader.construct_document(node)
    except _Refused as exc:
        raise ConfigError("<file>", str(exc), source) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise ConfigError("<file>", f"is not valid YAML{where}", source) from None
    except (ValueError, OverflowError, RecursionError, TypeError) as exc:  # e.g. an integer of > 4300 digits
        raise ConfigError(
            "<file>", f"holds a value YAML cannot represent ({type(exc).__name__}: {str(exc)[:120]})", source
        ) from None
    finally:
        if loader is not None:
            loader.dispose()


def load_yaml_file(
    path: str | os.PathLike[str], *, max_bytes: int = MAX_YAML_BYTES, max_aliases: int = MAX_YAML_ALIASES
) -> Any:
    """Read (at most ``max_bytes`` + 1 bytes of) a UTF-8 file and :func:`load_yaml` it.

    Raises:
        ConfigError: unreadable, not UTF-8, too large, or refused by :func:`load_yaml`.
    """
    source = os.fspath(path)
    raw = read_regular_file(source, max_bytes)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError("<file>", "is not a UTF-8 text file", source) from None
    return load_yaml(text.removeprefix("\ufeff"), source, max_bytes=max_bytes, max_aliases=max_aliases)
