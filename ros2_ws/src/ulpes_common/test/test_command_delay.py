"""The plant's loop delay line (``command.delay_steps``), pure."""
import pytest

from ulpes_common.lockstep import CommandDelay


@pytest.mark.parametrize("d", [1, 2, 5])
def test_step_k_applies_the_command_of_step_k_minus_d(d):
    line = CommandDelay(d)
    commands = [(float(k), -float(k)) for k in range(20)]
    applied = [line.push(c) for c in commands]
    assert applied[:d] == [None] * d  # the first d steps: the safe command
    assert applied[d:] == commands[:-d]


def test_zero_delay_returns_the_same_object():
    line = CommandDelay(0)
    c = (1.5, -2.5)
    assert line.push(c) is c
    assert line.push(None) is None


def test_a_safe_command_travels_through_the_line():
    line = CommandDelay(2)
    out = [line.push(c) for c in [(1.0, 1.0), None, (3.0, 3.0), (4.0, 4.0), (5.0, 5.0)]]
    assert out == [None, None, (1.0, 1.0), None, (3.0, 3.0)]


def test_negative_delay_is_refused():
    with pytest.raises(ValueError, match=">= 0"):
        CommandDelay(-1)
