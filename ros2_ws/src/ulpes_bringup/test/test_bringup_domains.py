"""Host-wide ROS_DOMAIN_ID reservation: exclusive across processes, released on exit, a small
range runs out clearly or waits (no graph is started; domains 10-13 are outside every other
range of the repository)."""
import subprocess
import sys
import threading
import time

import pytest

from ulpes_bringup import domains

# The tests share 10-13: on one worker under pytest -n, so one never holds what another frees.
pytestmark = pytest.mark.xdist_group("domains-10-13")


def test_parse_range():
    assert domains.parse_range("70-101") == range(70, 102)
    assert domains.parse_range("12") == range(12, 13)
    assert domains.parse_range("") == range(70, 102)
    for bad in ("101-70", "5-233", "a-b"):
        with pytest.raises(ValueError):
            domains.parse_range(bad)


def test_env_var_sets_the_range(monkeypatch):
    monkeypatch.setenv(domains.RANGE_ENV, "11-12")
    assert domains.parse_range() == range(11, 13)


def test_reservation_is_exclusive_and_released():
    a = domains.try_reserve(10)
    assert a is not None and a.held
    assert domains.try_reserve(10) is None  # held by us
    assert 10 not in domains.free_domains(range(10, 12))
    a.release()
    b = domains.try_reserve(10)
    assert b is not None
    b.release()


HOLDER = """
import sys, time
from ulpes_bringup import domains
r = domains.reserve_domain(range(10, 11))
print(r.domain, flush=True)
time.sleep(float(sys.argv[1]))
"""


def test_another_process_holds_it_until_it_exits_and_a_small_range_runs_out():
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, "30"], stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "10"
        with pytest.raises(domains.NoFreeDomain, match="no free ROS_DOMAIN_ID in 10-10"):
            domains.reserve_domain(range(10, 11), wait=0.0)
        other = domains.reserve_domain(range(10, 12))  # the range's other ID
        assert other.domain == 11
        other.release()
    finally:
        holder.kill()  # even SIGKILL frees the reservation: the kernel closes the socket
        holder.wait()
    r = domains.reserve_domain(range(10, 11))
    assert r.domain == 10
    r.release()


def test_a_waiting_reservation_gets_the_id_when_it_frees_up():
    first = domains.reserve_domain(range(13, 14))
    threading.Timer(0.6, first.release).start()
    said = []
    t0 = time.monotonic()
    second = domains.reserve_domain(range(13, 14), wait=10.0, on_wait=said.append, poll=0.05)
    assert second.domain == 13 and 0.5 < time.monotonic() - t0 < 5.0
    assert len(said) == 1 and "waiting up to 10 s" in said[0]
    second.release()


def test_explicit_domain_is_used_even_when_reserved():
    held = domains.try_reserve(12)
    said = []
    r = domains.domain_for_run(12, None, 0.0, say=said.append)
    assert r.domain == 12 and not r.held and "reserved by another run" in said[0]
    held.release()
    r = domains.domain_for_run(12, None, 0.0, say=said.append)
    assert r.held
    r.release()
