"""The recorder_node's parameters: one table (name, description, range), ROS-free.

The node declares every entry read-only (read once at start) with a descriptor built from it
(:mod:`coop_dynamics.nodes.descriptors`); a range becomes the descriptor's IntegerRange /
FloatingPointRange and the node checks it too (a value given at start-up, of either type).
"""

from __future__ import annotations

from coop_dynamics.model.ranges import Range

#: name -> (description, range or None), in declaration order
RECORDER_PARAMETERS: dict[str, tuple[str, Range | None]] = {
    "output": ("bag folder to create (must not exist); '' = recordings/run_<YYYYmmdd_HHMMSS>", None),
    "topics": (
        "topics to record; unset = the system's: /<arm>/joint_states, /<arm>/effort_commands for every arm "
        "of config, /object/reference, /object/internal_wrench, /object/state, /diagnostics, /clock",
        None,
    ),
    "config": ("system YAML whose arm names give the per-arm topics ('' = the installed config/paper.yaml)", None),
    "record_all": ("also record every other topic as its publishers appear (hidden ones excepted)", None),
    "compression": ("chunk compression: zstd | none", None),
    "qos_depth": ("history depth of every subscription (messages)", Range(1, 1_000_000, 1, integer=True)),
    "chunk_size": (
        "MCAP chunk size, bytes (uncompressed) at which a chunk is written",
        Range(1, 1 << 30, 1, integer=True),
    ),
    "flush_interval": (
        "wall s between forced chunk flushes (bounds what a SIGKILL loses); 0 = only full chunks",
        Range(0.0, 3600.0),
    ),
    "discovery_period": ("wall s between polls of the ROS graph for new publishers", Range(0.01, 60.0)),
}
