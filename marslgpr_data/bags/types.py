"""Message types: the ROS typestores, with the GPR driver's custom message registered.

The NOGGIN driver publishes ``husky_gpr/GPRTrace``: a header and a flat ``float32[]`` of
samples in mV. Bags embed its definition, so readers deserialize it without the driver
installed; this module is where the toolkit knows it when writing.
"""

from __future__ import annotations

from functools import cache

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from ..errors import ParameterError

GPR_TRACE_MSGTYPE = "husky_gpr/msg/GPRTrace"
GPR_TRACE_DEFINITION = "std_msgs/Header header\nfloat32[] trace\n"


@cache
def typestore(ros_version: int) -> Typestore:
    """The typestore for ROS1 (Noetic) or ROS2 (Humble) with ``husky_gpr`` registered."""
    if ros_version not in (1, 2):
        raise ParameterError("ros_version", f"must be 1 or 2, not {ros_version!r}")
    store = get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(GPR_TRACE_DEFINITION, GPR_TRACE_MSGTYPE))
    return store


def serialize(message: object, msgtype: str, ros_version: int) -> bytes | memoryview:
    """Serialize a message the way a bag of that ROS version stores it (ROS1 or CDR)."""
    store = typestore(ros_version)
    if ros_version == 1:
        return store.serialize_ros1(message, msgtype)
    return store.serialize_cdr(message, msgtype)
