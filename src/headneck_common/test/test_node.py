"""Message helpers of headneck_common.node (ROS message types, no node, no DDS)."""

import numpy as np
import pytest

from headneck_common.conventions import JOINT_NAMES
from headneck_common.messages import joint_state_arrays, joint_state_message

pytestmark = pytest.mark.unit


@pytest.mark.parametrize('fields', [('q', 'qd', 'effort'), ('effort',), ('q', 'qd')])
def test_joint_state_message_round_trip(fields):
    rng = np.random.default_rng(3)
    values = {f: rng.normal(size=6) for f in fields}
    msg = joint_state_message(1_754_321_987_123_456_789, values.get('q'), values.get('qd'),
                              values.get('effort'))
    assert list(msg.name) == list(JOINT_NAMES) and msg.header.frame_id == 'trunk'
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_754_321_987, 123_456_789)
    for f, attr in (('q', 'position'), ('qd', 'velocity'), ('effort', 'effort')):
        got = np.asarray(getattr(msg, attr), dtype=float)
        if f in values:
            np.testing.assert_array_equal(got, values[f])      # bit-exact doubles
        else:
            assert got.size == 0
    if 'q' in values:
        arrays = joint_state_arrays(msg, need='pv')
        np.testing.assert_array_equal(arrays['position'], values['q'])
    # a list of Python floats gives the same message as the fast path
    ref = joint_state_message(5, None, None, [float(v) for v in values.get('effort', [])] or None)
    assert ref == joint_state_message(5, None, None, values.get('effort'))
