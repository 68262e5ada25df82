"""StampInbox.answer_newest (a real-time controller answers only the newest state it holds) and
topics.take_held (how it reads up to that state first), without ROS."""
from ulpes_common import topics
from ulpes_common.lockstep import StampInbox


def _inbox(stamps, complete):
    box = StampInbox(("state", "other"))
    for s in stamps:
        box.put("state", s, f"state {s}")
        if s in complete:
            box.put("other", s, f"other {s}")
    return box


def test_the_newest_complete_state_is_answered_and_the_older_ones_are_left():
    box = _inbox([10, 11, 12, 13], complete={11, 12})
    asked = []

    def answer(stamp):
        asked.append(stamp)
        return box.get("other", stamp) is not None

    assert box.answer_newest("state", answer) == (12, 2)  # 10 and 11 never answered
    assert asked == [13, 12]  # newest first, stops at the first it can answer


def test_nothing_answerable_answers_nothing_and_after_skips_what_was_answered():
    box = _inbox([1, 2, 3], complete=set())
    assert box.answer_newest("state", lambda s: False) == (None, 0)
    asked = []
    assert box.answer_newest("state", lambda s: asked.append(s) or True, after=2) == (3, 0)
    assert asked == [3]
    assert StampInbox(("state",)).answer_newest("state", lambda s: True) == (None, 0)


class _Handle:
    """A native subscription handle holding some payloads (what rclpy's take_message gives)."""

    def __init__(self, payloads):
        self.payloads = list(payloads)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def take_message(self, msg_type, raw):
        assert raw
        return (self.payloads.pop(0), None) if self.payloads else None


class _Subscription:
    msg_type = object

    def __init__(self, payloads):
        self.handle = _Handle(payloads)
        self.got = []
        self.callback = self.got.append


def test_take_held_hands_every_held_payload_to_the_callback_in_order():
    sub = _Subscription([b"a", b"b", b"c"])
    assert topics.take_held(sub) == 3 and sub.got == [b"a", b"b", b"c"]
    assert topics.take_held(sub) == 0
    limited = _Subscription([b"1", b"2", b"3"])
    assert topics.take_held(limited, limit=2) == 2 and limited.got == [b"1", b"2"]
    assert topics.take_held(topics.LocalSubscription("/t", print)) == 0  # the queue's readers
