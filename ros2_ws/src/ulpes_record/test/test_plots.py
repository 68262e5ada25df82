"""The figures' lines at display resolution: ``plots.envelope`` keeps, per pixel column, what the
full curve draws there (a one-step spike included), and the figures draw it."""
from __future__ import annotations

import numpy as np
import pytest

from ulpes_record.plots import _line, envelope


def _column_spans(t, v, kept, columns):
    """Per pixel column (along t): (min, max) of v over all samples and over the kept ones."""
    col = np.minimum(((t - t[0]) * (columns / (t[-1] - t[0]))).astype(int), columns - 1)
    full = {c: (v[col == c].min(), v[col == c].max()) for c in np.unique(col)}
    part = {c: (v[kept][col[kept] == c].min(), v[kept][col[kept] == c].max())
            for c in np.unique(col[kept])}
    return full, part


def test_envelope_keeps_a_single_sample_spike():
    t = np.arange(40_000) / 1000.0
    v = 0.01 * np.sin(t)
    v[12_345] = 5.0    # a cycle change: one step far off the curve
    v[30_001] = -3.0
    kept = envelope(t, v, columns=660)
    assert 12_345 in kept and 30_001 in kept
    assert len(kept) <= 4 * 660 < len(t) / 10
    assert np.all(np.diff(kept) > 0)  # sample order, no repeats
    assert v[kept].max() == 5.0 and v[kept].min() == -3.0


def test_envelope_covers_the_same_span_per_column_and_the_ends():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, 25_000))  # uneven steps
    v = np.cumsum(rng.normal(size=25_000))
    kept = envelope(t, v, columns=300)
    full, part = _column_spans(t, v, kept, 300)
    assert full == part  # every column with samples keeps its lowest and highest
    assert kept[0] == 0 and kept[-1] == len(t) - 1


def test_envelope_of_a_short_curve_is_the_whole_curve():
    t = np.arange(100.0)
    assert np.array_equal(envelope(t, np.sin(t), columns=50), np.arange(100))


def test_envelope_of_a_path_keeps_the_extremes_of_both_coordinates():
    s = np.linspace(0, 4 * np.pi, 30_000)
    x, y = np.cos(s), np.sin(2 * s)  # x is not monotonic: columns along the samples
    x[7_777] += 2.0
    y[20_000] -= 2.0
    kept = envelope(x, y, columns=500)
    assert 7_777 in kept and 20_000 in kept
    assert len(kept) <= 6 * 500
    assert (x[kept].min(), x[kept].max(), y[kept].min(), y[kept].max()) == \
        (x.min(), x.max(), y.min(), y.max())


def test_envelope_keeps_a_break_in_the_line():
    t = np.arange(20_000) / 1000.0
    v = np.sin(t)
    v[5_000:5_003] = np.nan  # a gap: matplotlib breaks the line at a NaN
    kept = envelope(t, v, columns=400)
    assert np.isnan(v[kept]).sum() == 1 and 5_000 in kept
    assert np.nanmax(v[kept]) == np.nanmax(v)


@pytest.mark.parametrize("width", [6.5, 11.0])
def test_a_drawn_line_has_the_curves_extremes_at_the_figures_resolution(width):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, 3))
    ax = fig.subplots()
    t = np.arange(40_000) / 1000.0
    v = np.sin(t)
    v[9_999] = 7.0
    (line,) = _line(ax, t, v, lw=1.0)
    x_drawn, y_drawn = line.get_data()
    assert len(x_drawn) <= 4 * int(np.ceil(width * 120))
    assert 7.0 in y_drawn and x_drawn[0] == 0.0 and x_drawn[-1] == t[-1]
    assert ax.dataLim.bounds == pytest.approx((0.0, v.min(), t[-1], 7.0 - v.min()))


# --- the figures of a bag, drawn by this process and forked copies of it ---------------------
@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    from record_synth import Messages
    from test_record_metrics import T, _write

    folder = tmp_path_factory.mktemp("plots") / "synthetic"
    _write(folder, Messages(*T.values()))
    return folder


def test_forked_drawing_writes_the_same_files_as_drawing_here(bag, tmp_path, monkeypatch):
    from ulpes_record import plots

    kinds = ("a_cycles", "e_motor_torque")  # two of the cheaper figures: the test stays short
    forked = []
    fork = plots._fork_drawing
    monkeypatch.setattr(plots, "_fork_drawing", lambda *a: forked.append(a[2]) or fork(*a))
    here = plots.write_plots(bag, tmp_path / "here", kinds, jobs=1)
    assert not forked
    shared = plots.write_plots(bag, tmp_path / "shared", kinds, jobs=2)
    assert forked == [["e_motor_torque"]]  # one copy drew the second share
    assert [f.name for f in here] == [f.name for f in shared] == [f"{k}.png" for k in kinds]
    for a, b in zip(here, shared, strict=True):
        assert a.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and a.stat().st_size > 10_000
        assert a.read_bytes() == b.read_bytes(), a.name


def test_figures_are_shared_out_by_their_cost_in_the_given_order():
    from ulpes_record.plots import KINDS, _share_out

    assert _share_out(KINDS, 1) == [list(KINDS)]
    two = _share_out(KINDS, 2)
    assert sorted(sum(two, [])) == sorted(KINDS) and all(two)
    assert all(g == [k for k in KINDS if k in g] for g in two)
    assert "b_tracking" in two[0] and "d_endpoint" in two[1]  # the two costliest apart
    assert _share_out(("a_cycles",), 3) == [["a_cycles"], [], []]


@pytest.mark.parametrize("how", ["fails", "hangs"])
def test_a_drawing_copy_that_fails_or_hangs_reports_nothing(how, monkeypatch):
    import os
    import time

    from ulpes_record import plots

    monkeypatch.setattr(plots, "_DRAWING_TIMEOUT", 0.5)
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:
        if how == "hangs":
            time.sleep(30)
        os._exit(1)
    os.close(write)
    t0 = time.monotonic()
    assert plots._collect((pid, read)) is None
    assert time.monotonic() - t0 < 10  # a hung copy is killed at the timeout
