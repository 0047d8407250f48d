"""The ROS 2 message types hapticflow speaks, in one rosbags typestore: ROS 2 Humble's standard
types and hapticflow's own (``hapticflow_msgs/msg/*.msg``, registered from the files a lab builds
with colcon); a message built with every field it is not given at its default; CDR both ways.

Why Humble's definitions: Humble is the oldest ROS 2 release still supported (an LTS to May 2027)
and the one most lab machines with a UR driver run, and every standard type used here has the
same fields in Jazzy (rosbags' ``ROS2_JAZZY`` store: ``tests/unit/test_ros2_mapping.py`` checks it
field by field), so the CDR bytes are the same for a Jazzy subscriber; only a bag's embedded
definitions name Humble's (Jazzy's Marker adds one constant, ARROW_STRIP, and no field).

CDR (``to_cdr``): rosbags' ``serialize_cdr``, little endian with its 4-byte encapsulation header
(``00 01 00 00``, CDR_LE): the serialized form DDS carries, zenoh-bridge-ros2dds routes as the
Zenoh payload byte for byte, and rosbag2 stores with serialization format ``cdr``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

STORE: Final = Stores.ROS2_HUMBLE
PACKAGE: Final = "hapticflow_msgs"
MSG_DIR: Final = Path(__file__).resolve().parent / PACKAGE / "msg"
CDR_LE_HEADER: Final = b"\x00\x01\x00\x00"  # OMG DDSI-RTPS 2.x §10 (serialized payload): CDR_LE, options 0

# rosbags' primitive type names → the numpy dtype its serializer takes a sequence of them as
_DTYPES: Final[dict[str, type[np.generic]]] = {
    "bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
    "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
    "int64": np.int64, "uint64": np.uint64, "float32": np.float32, "float64": np.float64,
}  # fmt: skip


def custom_type_names() -> tuple[str, ...]:
    """``hapticflow_msgs/msg/<Name>`` for every ``.msg`` file of the package, sorted."""
    return tuple(f"{PACKAGE}/msg/{path.stem}" for path in sorted(MSG_DIR.glob("*.msg")))


def _typestore() -> Typestore:
    store = get_typestore(STORE)
    types: dict[str, Any] = {}
    for name in custom_type_names():
        types.update(get_types_from_msg((MSG_DIR / f"{name.rsplit('/', 1)[1]}.msg").read_text(), name))
    store.register(types)
    return store


TYPESTORE: Final = _typestore()


def _default(node: tuple[Any, Any]) -> Any:
    kind, detail = node
    if kind == Nodetype.BASE:
        name = detail[0]
        if name == "string":
            return ""
        return False if name == "bool" else _DTYPES[name](0).item()
    if kind == Nodetype.NAME:
        return build(detail)
    sub, length = detail
    if sub[0] == Nodetype.BASE and sub[1][0] in _DTYPES:
        return np.zeros(length if kind == Nodetype.ARRAY else 0, dtype=_DTYPES[sub[1][0]])
    return [_default(sub) for _ in range(length if kind == Nodetype.ARRAY else 0)]


def _value(node: tuple[Any, Any], value: Any) -> Any:
    """``value`` as the serializer takes it: a sequence of numbers as a numpy array of its type."""
    kind, detail = node
    if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        sub = detail[0]
        if sub[0] == Nodetype.BASE and sub[1][0] in _DTYPES:
            return np.asarray(value, dtype=_DTYPES[sub[1][0]])
        return list(value)
    return value


def build(typename: str, **fields: Any) -> Any:
    """A ``typename`` message (``sensor_msgs/msg/JointState``) of ``fields``, every other field at its
    default (0, "", false, empty, nested messages likewise); a field it does not have is a
    ``TypeError``."""
    _, defs = TYPESTORE.fielddefs[typename]
    known = {name for name, _ in defs}
    unknown = set(fields) - known
    if unknown:
        raise TypeError(f"{typename} has no field {sorted(unknown)}")
    values = {name: _value(node, fields[name]) if name in fields else _default(node) for name, node in defs}
    return TYPESTORE.types[typename](**values)


def to_cdr(message: Any, typename: str) -> bytes:
    """The message's CDR (little endian, with its encapsulation header)."""
    return bytes(TYPESTORE.serialize_cdr(message, typename))


def from_cdr(data: bytes | memoryview, typename: str) -> Any:
    return TYPESTORE.deserialize_cdr(data, typename)
