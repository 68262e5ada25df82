"""stress_tests' report: outcomes from JUnit XML and the per-test failure table."""
from ulpes_bringup.stress import format_table, junit_outcomes

XML = """<?xml version="1.0" encoding="utf-8"?><testsuites><testsuite name="pytest">
<testcase classname="tests.test_a" name="test_ok" time="0.1"/>
<testcase classname="tests.test_a" name="test_bad[x]" time="0.1">
<failure message="boom"/></testcase>
<testcase classname="tests.test_b" name="test_err" time="0.1"><error message="setup"/></testcase>
<testcase classname="tests.test_b" name="test_skip" time="0.0"><skipped message="no"/></testcase>
</testsuite></testsuites>"""


def test_junit_outcomes_and_the_table(tmp_path):
    f = tmp_path / "r.xml"
    f.write_text(XML)
    got = junit_outcomes(f)
    assert got == {"tests/test_a.py::test_ok": "passed",
                   "tests/test_a.py::test_bad[x]": "failed",
                   "tests/test_b.py::test_err": "failed",
                   "tests/test_b.py::test_skip": "skipped"}
    table = format_table([got, {**got, "tests/test_a.py::test_bad[x]": "passed"}])
    lines = table.splitlines()
    assert lines[2].split()[0] == "tests/test_b.py::test_err"  # the most failures first
    row = {ln.split()[0]: ln.split()[1:] for ln in lines[2:-1]}
    assert row["tests/test_a.py::test_bad[x]"] == ["2", "1"]
    assert row["tests/test_b.py::test_err"] == ["2", "2"]
    assert row["tests/test_a.py::test_ok"] == ["2", "0"]
    assert "tests/test_b.py::test_skip" not in row
    assert lines[-1] == "3 tests, 2 repetitions, 3 failures in 2 tests"
