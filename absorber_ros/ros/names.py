"""The ROS names and the domain a rig runs under, checked before any node starts (issue 27, principle 3).

One home for the check that `absorber run`, `absorber record`, the launch file and the nodes' `main()` make:
`check_namespace(ns)` validates the namespace with rclpy's own validator (`rclpy.validate_namespace`) and every
name the rig creates under it (its topics, services and the nodes' parameter services) with
`rclpy.validate_full_topic_name`, so a namespace that passes also leaves room for the longest name (rcl allows
255 - 8 characters for a topic name, and less for a namespace). `check_domain_id(text, source)` is the
ROS_DOMAIN_ID rule (0-232: Fast DDS computes no port for higher domains; a non-number stops `rclpy.init`).

rclpy is imported inside `check_namespace` only, so the ROS-free core may import this module for the domain check.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from ..errors import AbsorberError
from ..topics import check_namespace as core_namespace
from ..topics import contract

DOMAIN_ID_MAX = 232
"""The largest ROS_DOMAIN_ID (ROS 2's "domain ID" rules: with the default port mapping the RTPS ports of higher
domains exceed 65535; Fast DDS then logs "Calculated port number is too high" and the node never connects)."""

NODE_NAMES = ("plant_node", "controller_node", "absorber_recorder")
"""The nodes a run puts into the rig's namespace."""
NODE_SERVICES = ("describe_parameters", "get_parameter_types", "get_parameters", "list_parameters",
                 "set_parameters", "set_parameters_atomically", "get_type_description", "get_state",
                 "change_state", "get_available_states", "get_available_transitions", "get_transition_graph",
                 "transition_event")
"""What rclpy creates under each node (parameter and type-description services; a lifecycle node's services and
transition topic): the longest names under the namespace."""
RIG_SERVICES = ("start_impact", "reset")


class RosNameError(AbsorberError, ValueError):
    """A namespace or a ROS_DOMAIN_ID that ROS would refuse: names what and why."""


def rig_names(ns: str) -> list[str]:
    """Every fully qualified name a rig in namespace `ns` (absolute) creates."""
    names = [t.name for t in contract(ns)]
    names += [f"{ns}/{s}" for s in RIG_SERVICES]
    names += [f"{ns}/{n}/{s}" for n in NODE_NAMES for s in NODE_SERVICES]
    return names


def check_namespace(namespace: str) -> str:
    """`namespace` as an absolute ROS namespace that rclpy accepts, with room for every name of the rig under it;
    else `RosNameError` with rclpy's reason."""
    from rclpy.exceptions import InvalidNamespaceException, InvalidTopicNameException
    from rclpy.validate_full_topic_name import validate_full_topic_name
    from rclpy.validate_namespace import validate_namespace

    shown = namespace if len(namespace) <= 60 else f"{namespace[:40]}... ({len(namespace)} characters)"
    ns = "/" + namespace.strip("/")
    try:
        validate_namespace(ns)
    except InvalidNamespaceException as exc:
        raise RosNameError(f"namespace {shown!r} is not a ROS namespace: {_reason(exc)}") from None
    longest = max(rig_names(ns), key=len)
    try:
        validate_full_topic_name(longest)
    except InvalidTopicNameException as exc:
        room = len(longest) - len(ns)
        raise RosNameError(f"namespace {shown!r} leaves no room for the rig's names: {_reason(exc)} (the longest, "
                           f"{longest[len(ns):]!r}, adds {room} characters)") from None
    return core_namespace(ns)


def _reason(exc: Exception) -> str:
    """rclpy's reason without its pointer lines (the name is shown shortened by the caller)."""
    text = str(exc).splitlines()[0]
    return text.split(": ", 1)[-1].rstrip(":")


def check_domain_id(value: str | int | None, source: str) -> int | None:
    """A ROS_DOMAIN_ID from `source` (a flag or the environment) as an int in [0, 232]; None (or "") = ROS's
    default; else `RosNameError` naming `source`."""
    if value is None or (isinstance(value, str) and not value.strip()):
        return None
    text = str(value).strip()
    if not text.isascii() or not text.isdigit() or len(text) > 6:
        raise RosNameError(f"{source} = {str(value)[:40]!r} is not a ROS domain id: give an integer in "
                           f"[0, {DOMAIN_ID_MAX}]")
    n = int(text)
    if n > DOMAIN_ID_MAX:
        raise RosNameError(f"{source} = {n} is outside [0, {DOMAIN_ID_MAX}] (the ROS 2 domain ids the DDS port "
                           "mapping supports)")
    return n


def check_environment(env: Mapping[str, str], args: Sequence[str] = ()) -> None:
    """What a node inherits and is given: ROS_DOMAIN_ID, and the namespace of a ``__ns:=`` remap in `args`."""
    check_domain_id(env.get("ROS_DOMAIN_ID"), "$ROS_DOMAIN_ID")
    for a in args:
        if a.startswith("__ns:="):
            check_namespace(a.split(":=", 1)[1])
