"""secnav.progress: lines when not a terminal, a tqdm bar on one, nothing when quiet."""

from __future__ import annotations

import io
import re

import pytest

from secnav.progress import Progress, track


def test_lines_when_not_a_terminal():
    out = io.StringIO()
    with Progress(4, "views", stream=out, every_s=0.0) as bar:
        for k in range(4):
            bar.update(info=f"{k} fixes")
    lines = out.getvalue().splitlines()
    assert len(lines) == 5  # one per step (every_s 0) and the last at close
    assert lines[0].startswith("views: 1/4 (25%), ") and "ETA" in lines[0] and lines[0].endswith("0 fixes")
    assert lines[-1].startswith("views: 4/4 (100%), ") and "ETA" not in lines[-1]
    assert "\r" not in out.getvalue()


def test_lines_are_periodic():
    out = io.StringIO()
    with Progress(1000, "images", stream=out, every_s=3600.0) as bar:
        for _ in range(1000):
            bar.update()
    lines = out.getvalue().splitlines()
    assert [line.split(",")[0] for line in lines] == ["images: 1/1000 (0%)", "images: 1000/1000 (100%)"]


def test_quiet_says_nothing():
    out = io.StringIO()
    assert list(track(range(5), "x", quiet=True, stream=out)) == list(range(5))
    assert out.getvalue() == ""


def test_a_terminal_gets_a_tqdm_bar():
    out = io.StringIO()
    with Progress(3, "episodes", stream=out, tty=True) as bar:
        for _ in range(3):
            bar.update(info="ok")
    text = out.getvalue()
    assert "\r" in text and re.search(r"episodes: 100%.*3/3", text), text


def test_unknown_total_and_late_total():
    out = io.StringIO()
    with Progress(None, "epochs", stream=out, every_s=0.0) as bar:
        bar.update()
        bar.set_total(10)
        bar.update()
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("epochs: 1, ") and lines[1].startswith("epochs: 2/10 (20%)")
    with pytest.raises(ValueError, match="total"):
        Progress(-1, "x")
