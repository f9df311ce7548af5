"""rotenv.envs.source: a rotation action outside the bounds names what was given."""
from __future__ import annotations

import numpy as np
import pytest


def test_rotation_action_bounds_name_what_was_given() -> None:
    from rotenv.envs import source
    from rotenv.errors import InvalidActionError

    lim = np.radians([30.0, 20.0, 20.0])
    assert np.array_equal(source.check_rotation_action([0.1, -0.2, 0.3], lim), np.array([0.1, -0.2, 0.3]))
    with pytest.raises(InvalidActionError, match=r"outside the bounds.*max_rotation_deg"):
        source.check_rotation_action(np.radians([0.0, 25.0, 0.0]), lim)
