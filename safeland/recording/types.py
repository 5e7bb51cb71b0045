"""ROS 2 message types: the rosbags Humble typestore plus the `.msg` files this package vendors.

The vendored definitions (`safeland/recording/msgs/PACKAGE__msg__NAME.msg`) are px4_msgs
VehicleOdometry and foxglove_msgs Grid with its field types; `get_types_from_msg` registers them.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any

__all__ = [
    "MSGS_DIR",
    "msgdef_text",
    "normalize_msgtype",
    "vendored_types",
    "writer_typestore",
]

#: folder of the vendored `.msg` files
MSGS_DIR = Path(__file__).with_name("msgs")


def normalize_msgtype(name: str) -> str:
    """`pkg/Name` or `pkg/msg/Name` -> `pkg/msg/Name` (ROS 1 names carry no `msg/`)."""
    parts = name.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name.strip()


def vendored_types() -> dict[str, Any]:
    """Type definitions of every vendored `.msg` file, as rosbags' typesdict."""
    from rosbags.typesys import get_types_from_msg

    typs: dict[str, Any] = {}
    for path in sorted(MSGS_DIR.glob("*.msg")):
        name = path.stem.replace("__", "/")
        typs.update(get_types_from_msg(path.read_text(encoding="utf-8"), name))
    return typs


@lru_cache(maxsize=1)
def writer_typestore() -> Any:
    """The typestore recordings are written with: ROS 2 Humble plus the vendored types.

    Built once per process (generating serializers takes a few milliseconds per type).
    """
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    ts.register(vendored_types())
    return ts


@lru_cache(maxsize=64)
def msgdef_text(msgtype: str) -> str:
    """The `ros2msg` schema text of a type with its dependencies, as MCAP files embed it."""
    text, _ = writer_typestore().generate_msgdef(msgtype, ros_version=2)
    return str(text)
