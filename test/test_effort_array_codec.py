"""The controller's Float64MultiArray command bytes (vsc_ros.ros.messages.EffortArrayCodec) against rclpy's own
serialization, both ways."""
import math

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from vsc_ros.ros.messages import EffortArrayCodec

# every label length modulo 4 and sizes around the 8-byte alignment of the doubles (one to seven joints)
CASES = [("joints", [1.5, -2.0]), ("joints", [0.1]), ("j", [1.0, 2.0, 3.0]), ("ab", [4.0] * 6), ("abc", [5.0] * 7),
         ("joints", [math.nan, -math.inf, 1e300, -0.0, 5e-324]), ("joints", [])]


def rclpy_bytes(label, values):
    message = Float64MultiArray(data=values)
    message.layout.dim = [MultiArrayDimension(label=label, size=len(values), stride=len(values))]
    return serialize_message(message)


@pytest.mark.parametrize("label,values", CASES)
def test_the_bytes_are_rclpys_but_for_padding(label, values):
    """Byte for byte, but Fast CDR leaves its padding bytes as they were in memory (seen: 0x5f, 0x013af103),
    where the codec writes zeros; the next test reads every field back."""
    ours, theirs = EffortArrayCodec(len(values), label).encode(values), rclpy_bytes(label, values)
    assert len(ours) == len(theirs)
    assert all(a == b or a == 0 for a, b in zip(ours, theirs)), (ours.hex(), theirs.hex())


@pytest.mark.parametrize("label,values", CASES)
def test_rclpy_reads_every_field_back(label, values):
    decoded = deserialize_message(EffortArrayCodec(len(values), label).encode(values), Float64MultiArray)
    assert [(d.label, d.size, d.stride) for d in decoded.layout.dim] == [(label, len(values), len(values))]
    assert decoded.layout.data_offset == 0
    assert [v.hex() for v in decoded.data] == [v.hex() for v in values]   # NaN != NaN: compared by bits


def test_a_wrong_number_of_values_is_refused():
    with pytest.raises(Exception):
        EffortArrayCodec(2).encode([1.0])
