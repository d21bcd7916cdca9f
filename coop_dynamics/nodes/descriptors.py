"""Parameter descriptors of the nodes, built from their ROS-free parameter tables.

A table entry's :class:`~coop_dynamics.model.ranges.Range` becomes the descriptor's
``FloatingPointRange`` (or ``IntegerRange``), so rcl itself refuses an out-of-range value of
the declared type, at start-up (``-p``, ``--params-file``) and at run time (``ros2 param set``),
with a reason naming the parameter; the range is also written into ``additional_constraints``
for a reader of ``ros2 param describe``. :func:`range_of` reads it back (the tests compare the
descriptors a running node serves with the tables).
"""
from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from coop_dynamics.model.ranges import Range


def descriptor(description: str, *, read_only: bool = False, dynamic_typing: bool = False, constraints: str = '',
               range: Range | None = None) -> ParameterDescriptor:  # noqa: A002 (the table's field name)
    """The descriptor of one parameter (``range``: its numeric bounds, or None)."""
    if range is not None:
        constraints = f'{constraints}, within {range.text()}' if constraints else f'within {range.text()}'
    d = ParameterDescriptor(description=description, read_only=read_only, dynamic_typing=dynamic_typing,
                            additional_constraints=constraints)
    if range is not None:
        if range.integer:
            d.integer_range = [IntegerRange(from_value=int(range.minimum), to_value=int(range.maximum),
                                            step=int(range.step))]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(range.minimum), to_value=float(range.maximum),
                                                         step=float(range.step))]
    return d


def range_of(d: ParameterDescriptor) -> Range | None:
    """The :class:`Range` a descriptor carries (None if it has none)."""
    if d.integer_range:
        r = d.integer_range[0]
        return Range(r.from_value, r.to_value, r.step, integer=True)
    if d.floating_point_range:
        f = d.floating_point_range[0]
        return Range(f.from_value, f.to_value, f.step)
    return None
