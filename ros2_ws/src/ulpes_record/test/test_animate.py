"""Frame timing of the bag animation (the drawing itself is tested on a real bag in tests/)."""
import numpy as np
import pytest

from ulpes_record.animate import AnimationError, frame_times


def test_frame_times_include_both_ends_when_they_fall_on_a_frame():
    t = frame_times(0.0, 2.0, 1.0, 25)
    assert len(t) == 51 and t[0] == 0.0 and t[-1] == pytest.approx(2.0)
    assert np.allclose(np.diff(t), 0.04)


def test_frame_times_with_speed_and_window():
    t = frame_times(0.5, 1.5, 2.0, 25)
    assert len(t) == 13 and t[-1] == pytest.approx(1.46)


def test_frame_times_reject_nonsense():
    with pytest.raises(AnimationError):
        frame_times(2.0, 1.0, 1.0, 25)
    with pytest.raises(AnimationError):
        frame_times(0.0, 1.0, 0.0, 25)
