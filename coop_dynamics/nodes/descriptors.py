"""Parameter descriptors of the nodes, built from their ROS-free parameter tables, and the one helper that
declares a table entry (:func:`declare_entry`: plant_node's, recorder_node's and reference_node's tables).

A table entry's :class:`~coop_dynamics.model.ranges.Range` becomes the descriptor's
``FloatingPointRange`` (or ``IntegerRange``), so rcl itself refuses an out-of-range value of
the declared type, at start-up (``-p``, ``--params-file``) and at run time (``ros2 param set``),
with a reason naming the parameter; the range is also written into ``additional_constraints``
for a reader of ``ros2 param describe``. :func:`range_of` reads it back (the tests compare the
descriptors a running node serves with the tables).
"""

from __future__ import annotations

from typing import Any, Callable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.parameter import Parameter

from coop_dynamics.model.ranges import Range


def descriptor(
    description: str,
    *,
    read_only: bool = False,
    dynamic_typing: bool = False,
    constraints: str = "",
    range: Range | None = None,
) -> ParameterDescriptor:  # noqa: A002 (the table's field name)
    """The descriptor of one parameter (``range``: its numeric bounds, or None)."""
    if range is not None:
        constraints = f"{constraints}, within {range.text()}" if constraints else f"within {range.text()}"
    d = ParameterDescriptor(
        description=description, read_only=read_only, dynamic_typing=dynamic_typing, additional_constraints=constraints
    )
    if range is not None:
        if range.integer:
            d.integer_range = [
                IntegerRange(from_value=int(range.minimum), to_value=int(range.maximum), step=int(range.step))
            ]
        else:
            d.floating_point_range = [
                FloatingPointRange(
                    from_value=float(range.minimum), to_value=float(range.maximum), step=float(range.step)
                )
            ]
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


def declare_entry(
    node: Any,
    name: str,
    default: Any,
    description: str,
    *,
    range: Range | None = None,  # noqa: A002
    error: Callable[[str], Exception] = ValueError,
    any_number: bool = False,
    read_only: bool = True,
    dynamic_typing: bool | None = None,
    check_range: bool = True,
) -> Any:
    """Declare one parameter of a table and return its value; every problem is one ``error`` naming it.

    ``any_number``: a number parameter takes ints and floats alike (``1`` or ``1.0``: dynamic typing, then the
    value must be a number, and a whole one if the default is an int). ``dynamic_typing`` (default: as
    ``any_number`` says) may be set for any parameter whose values the caller checks itself. With ``check_range``
    a value outside ``range`` is refused here too (rcl range-checks only values of the declared type).
    """
    number = any_number and isinstance(default, (int, float)) and not isinstance(default, bool)
    try:
        value = node.declare_parameter(
            name,
            default,
            descriptor(
                description,
                read_only=read_only,
                dynamic_typing=number if dynamic_typing is None else dynamic_typing,
                range=range,
            ),
        ).value
    except Exception as exc:  # rclpy's InvalidParameterTypeException and friends
        raise error(f"parameter {name}: {exc}") from None
    if number:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise error(f"parameter {name}: expected a number, got {value!r}")
        if isinstance(default, int) and not float(value).is_integer():
            raise error(f"parameter {name}: expected a whole number, got {value!r}")
    if check_range and range is not None and value is not None and not range.contains(value):
        raise error(f"parameter {name}: {value!r} is out of range ({range.text()})")
    return value


def declare_table(node: Any, entries: Any, **options: Any) -> dict[str, Any]:
    """Declare every entry of a table (items with ``name``, ``default``, ``description``, ``range``) with
    :func:`declare_entry` (``options``: its ``error``, ``any_number``); returns name -> value."""
    return {e.name: declare_entry(node, e.name, e.default, e.description, range=e.range, **options) for e in entries}


def declare_once(
    node: Any,
    name: str,
    default: Any,
    description: str,
    *,
    error: Callable[[str], Exception] = ValueError,
    constraints: str = "",
    read_only: bool = False,
    dynamic: bool = False,
    value_range: Range | None = None,
) -> Any:
    """A managed node's parameter: declared at its first configure, its value read back at a later one (a
    lifecycle node keeps its parameters through cleanup); ``default`` None declares an unset string array
    (read back as None). Every problem is one ``error`` naming the parameter."""
    if node.has_parameter(name):  # declared by an earlier configure (or ManagedNode: autostart)
        return node.get_parameter_or(name, Parameter(name, value=None)).value  # (an unset one: None)
    desc = descriptor(
        description, read_only=read_only, dynamic_typing=dynamic, constraints=constraints, range=value_range
    )
    try:
        if default is None:  # a string array, unset by default
            return node.declare_parameter(name, Parameter.Type.STRING_ARRAY, desc).value
        return node.declare_parameter(name, default, desc).value
    except Exception as exc:  # rclpy's InvalidParameterTypeException and friends
        raise error(f"parameter {name}: {exc}") from None
