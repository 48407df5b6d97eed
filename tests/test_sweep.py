"""The sweep engine: seeds from SeedSequence, the same results.csv whatever the backend, resumable after SIGKILL."""

from __future__ import annotations

import csv
import dataclasses
import importlib.util
import io
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import BATTLEFIELD

from secnav import sweep
from secnav.description.resources import PROJECT_ROOT

PATHS = ("pc1-p1", "pc2-p1")
TIME_LIMIT_S = 4.0  # a few seconds of each episode: the rows differ, the sweep stays quick


def _specs(trials: int = 2) -> list[sweep.EpisodeSpec]:
    return sweep.expand_grid(
        BATTLEFIELD, PATHS, ("lanbloc", "ekf"), ("model",), trials=trials, seed=7, time_limit_s=TIME_LIMIT_S
    )


def _without_wall(path) -> str:
    rows = list(csv.DictReader(io.StringIO(path.read_text())))
    assert rows, "no rows"
    return "\n".join(",".join(v for k, v in r.items() if "wall" not in k) for r in rows)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted serial sweep."""
    out = tmp_path_factory.mktemp("ref") / "results.csv"
    sweep.run_sweep(_specs(), out, backend="serial")
    return out


def test_trial_seeds_come_from_seed_sequence_spawn():
    children = np.random.SeedSequence(7).spawn(3)
    expected = [int(c.generate_state(1, dtype=np.uint32)[0]) for c in children]
    assert sweep.trial_seeds(7, 3) == expected
    assert sweep.trial_seeds(7, 5)[:3] == expected  # more trials do not change the first ones
    assert len(set(sweep.trial_seeds(7, 50))) == 50
    with pytest.raises(ValueError, match="trials"):
        sweep.trial_seeds(7, 0)


def test_grid_pairs_approaches_on_the_same_draws():
    specs = _specs(trials=3)
    assert len(specs) == len(PATHS) * 2 * 3
    assert len({s.key for s in specs}) == len(specs)
    by = {(s.path, s.approach, s.trial): s.seed for s in specs}
    for path in PATHS:
        for trial in range(3):
            assert by[path, "lanbloc", trial] == by[path, "ekf", trial] == sweep.trial_seeds(7, 3)[trial]
    assert {s.path_class for s in specs if s.path == "pc2-p1"} == {2}


def test_rows_hold_the_episode_summary(reference):
    rows = sweep.read_rows(reference)
    assert [sweep._row_key(r) for r in rows] == [s.key for s in _specs()]
    for r in rows:
        assert float(r["sim_time_s"]) == pytest.approx(TIME_LIMIT_S, abs=0.11)
        assert int(r["ticks"]) >= 40 and r["status"] == "timeout"
    # Different trials draw different noise: their estimates differ.
    ape = {(r["path"], r["approach"], r["trial"]): r["ape_rmse_m"] for r in rows}
    assert ape["pc1-p1", "ekf", "0"] != ape["pc1-p1", "ekf", "1"]


def test_loky_with_two_workers_gives_the_same_file(reference, tmp_path):
    out = tmp_path / "results.csv"
    sweep.run_sweep(_specs(), out, backend="loky", workers=2)
    assert _without_wall(out) == _without_wall(reference)


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="the ray extra is not installed")
def test_ray_gives_the_same_file(reference, tmp_path):
    out = tmp_path / "results.csv"
    sweep.run_sweep(_specs(), out, backend="ray", workers=2)
    assert _without_wall(out) == _without_wall(reference)


def test_a_sweep_killed_midway_resumes_without_loss_or_duplicates(reference, tmp_path):
    out = tmp_path / "results.csv"
    script = "\n".join(
        [
            "import time",
            "from secnav import sweep",
            # A pause after each row gives the test time to kill the sweep between two rows.
            "slow = lambda done, total, row: time.sleep(0.5)",
            f"specs = sweep.expand_grid({str(BATTLEFIELD)!r}, {PATHS!r}, ('lanbloc', 'ekf'), ('model',), trials=2,"
            f" seed=7, time_limit_s={TIME_LIMIT_S!r})",
            f"sweep.run_sweep(specs, {str(out)!r}, backend='serial', progress=slow)",
        ]
    )
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=PROJECT_ROOT)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists() and len(out.read_text().splitlines()) >= 3:  # header + 2 rows
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the sweep ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    partial = sweep.read_rows(out)
    assert 2 <= len(partial) < len(_specs())
    seen: list[dict] = []
    rows = sweep.run_sweep(_specs(), out, backend="serial", progress=lambda d, t, r: seen.append(r))
    assert len(seen) == len(_specs()) - len(partial)  # only the missing episodes ran again
    assert len(rows) == len(_specs())
    assert _without_wall(out) == _without_wall(reference)


def test_a_half_written_last_line_is_dropped(reference, tmp_path):
    out = tmp_path / "results.csv"
    lines = reference.read_text().splitlines(keepends=True)
    out.write_text("".join(lines[:3]) + lines[3][:17])  # two rows, then a row cut mid-way
    out.with_suffix(".sweep.json").write_text(reference.with_suffix(".sweep.json").read_text())
    sweep.run_sweep(_specs(), out, backend="serial")
    assert _without_wall(out) == _without_wall(reference)


def test_bad_sweeps_are_refused(tmp_path):
    specs = _specs()
    with pytest.raises(ValueError, match="twice"):
        sweep.run_sweep([*specs, specs[0]], tmp_path / "a.csv", backend="serial")
    with pytest.raises(ValueError, match="backend"):
        sweep.run_sweep(specs, tmp_path / "b.csv", backend="dask")
    foreign = tmp_path / "c.csv"
    foreign.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="another sweep"):
        sweep.run_sweep(specs, foreign, backend="serial")
    # The same file names, another sweep (a longer time limit): refused, not mixed.
    other = tmp_path / "d.csv"
    sweep.run_sweep(specs[:1], other, backend="serial")
    longer = [dataclasses.replace(s, time_limit_s=TIME_LIMIT_S + 1) for s in specs[:1]]
    with pytest.raises(ValueError, match="another sweep"):
        sweep.run_sweep(longer, other, backend="serial")
    assert len(sweep.read_rows(other)) == 1


def test_a_results_file_from_before_the_fix_method_resumes_as_trilateration(reference, tmp_path, monkeypatch):
    # Every committed sweep was written without the fix_method column: its rows are trilateration's, and the
    # sweep that made it (trilateration, the default) resumes it without running an episode.
    rows = list(csv.DictReader(io.StringIO(reference.read_text())))
    old = tmp_path / "results.csv"
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=sweep.PRE_FIX_METHOD_FIELDS, lineterminator="\n")
    w.writeheader()
    w.writerows({k: r[k] for k in sweep.PRE_FIX_METHOD_FIELDS} for r in rows)
    old.write_text(buf.getvalue())
    old.with_suffix(".sweep.json").write_text(reference.with_suffix(".sweep.json").read_text())
    assert [r["fix_method"] for r in sweep.read_rows(old)] == ["trilateration"] * len(rows)

    def no_episode(spec):
        raise AssertionError(f"reran {spec}")

    monkeypatch.setattr(sweep, "run_spec", no_episode)
    sweep.run_sweep(_specs(), old, backend="serial")
    assert _without_wall(old) == _without_wall(reference)  # rewritten in the current columns, same rows


def test_the_fix_method_is_part_of_the_row_and_its_key(tmp_path):
    (tri,) = sweep.expand_grid(BATTLEFIELD, ["pc1-p1"], ("ekf",), ("model",), time_limit_s=TIME_LIMIT_S)
    res = dataclasses.replace(tri, fix_method="resection")
    assert tri.key != res.key and sweep.fingerprint([tri]) != sweep.fingerprint([res])
    rows = sweep.run_sweep([tri, res], tmp_path / "results.csv", backend="serial")
    assert [r["fix_method"] for r in rows] == ["trilateration", "resection"]
    assert rows[0]["ape_rmse_m"] != rows[1]["ape_rmse_m"]  # the same seed, other fixes
    kin = dataclasses.replace(res, world="kinematic")
    with pytest.raises(ValueError, match="trilateration only"):
        sweep.run_batch([kin])


def test_a_results_file_from_before_the_scale_defence_reads_no_scale_detection(tmp_path):
    # Written before the range-scale defence: a defended row had no scale detection (0), an undefended row has
    # no defence counters at all (""), and every other column is read as written.
    rows = [{k: f"v{i}" for i, k in enumerate(sweep.PRE_SCALE_FIELDS)} for _ in range(2)]
    rows[0]["defences"], rows[1]["defences"] = "", "raim,monitor,gate"
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=sweep.PRE_SCALE_FIELDS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    old = tmp_path / "results.csv"
    old.write_text(buf.getvalue())
    read = sweep.read_rows(old)
    assert [r["scale_detections"] for r in read] == ["", "0"]
    assert all(tuple(r) == sweep.FIELDS for r in read)
    assert [{k: r[k] for k in sweep.PRE_SCALE_FIELDS} for r in read] == rows


def test_a_pool_gets_the_longest_batches_first():
    """Kinematic batches on a pool: longest first (path length times trials), equal costs in their order."""
    specs = sweep.expand_grid(
        BATTLEFIELD, ["pc1-p1", "pc3-p6", "pc2-p3"], ("lanbloc", "ekf"), ("model",), trials=3, world="kinematic"
    )
    specs += sweep.expand_grid(BATTLEFIELD, ["pc1-p2"], ("ekf",), ("model",), trials=7, world="kinematic")
    order = [(b[0].path, b[0].approach, len(b)) for b in sweep._longest_first(sweep.batches(specs))]
    # pc3-p6 283 m x 3, pc1-p2 99 m x 7, pc2-p3 141 m x 3, pc1-p1 46 m x 3
    assert order == [
        ("pc3-p6", "lanbloc", 3), ("pc3-p6", "ekf", 3), ("pc1-p2", "ekf", 7), ("pc2-p3", "lanbloc", 3),
        ("pc2-p3", "ekf", 3), ("pc1-p1", "lanbloc", 3), ("pc1-p1", "ekf", 3),
    ]  # fmt: skip
