"""``secnav experiment robustness``: the cell classification against hand-made rows, the Stanford histogram against
an explicit count, the command end to end on a 2-cell x 1-trial sweep, and resuming it keeps the same rows."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest
from conftest import BATTLEFIELD

from secnav import robustness, sweep
from secnav.cli import main
from secnav.metrics import STANFORD_BINS, STANFORD_TOP, stanford_histogram

TIME_LIMIT_S = "6"  # a few seconds of driving: the rows differ by defences, the test stays quick


def _row(**changes: object) -> dict[str, object]:
    """A results row with every column, a clean undefended goal by default."""
    row: dict[str, object] = dict.fromkeys(sweep.FIELDS, "")
    row.update(
        faults="",
        approach="ekf",
        defences="",
        status="goal",
        reached_goal="True",
        inside_fraction="1.0",
        end_inside="1",
        sim_time_s="36.0",
        epochs="360",
        available="350",
        misleading="0",
        hazardous="0",
        stanford="",
    )
    row.update({k: str(v) for k, v in changes.items()})
    return row


@pytest.mark.parametrize(
    ("changes", "inside", "outcome"),
    [
        ({}, True, "goal"),
        ({"inside_fraction": "0.93"}, False, "goal"),  # left the corridor on the way, came back, reached the goal
        ({"status": "safe_stop", "reached_goal": "False"}, True, "safe_stop"),
        ({"status": "no_fix", "reached_goal": "False", "inside_fraction": "0.99"}, False, "safe_stop"),
        ({"status": "timeout", "reached_goal": "False", "end_inside": "0", "inside_fraction": "0.4"}, False, "outside"),
        ({"status": "safe_stop", "reached_goal": "False", "end_inside": "0"}, False, "outside"),  # stopped outside
        ({"status": "timeout", "reached_goal": "False"}, True, "other"),
        ({"status": "tipped", "reached_goal": "False"}, True, "other"),
    ],
)
def test_classify_hand_made_rows(changes, inside, outcome):
    assert robustness.classify(_row(**changes)) == {"inside": inside, "outcome": outcome}


def test_cell_stats_shares_delays_and_alarms():
    spoof = "spoof=15,at=10s"
    common = {"faults": spoof, "defences": "raim,monitor,gate,integrity", "fault_active_s": "10.0"}
    common |= {"fault_landmark": "c02", "fault_2m_s": "10.0", "monitor_exclusions": "1", "stops": "0"}
    rows = [
        _row(**common, first_exclusion_s="11.5", first_excluded="c02"),
        _row(**common, first_exclusion_s="12.0", first_excluded="c07"),  # the wrong landmark
        _row(**common | {"monitor_exclusions": "0", "stops": "1"}, status="safe_stop", reached_goal="False"),
        _row(**common, first_exclusion_s="4.0", first_excluded="c02", end_inside="0"),  # before the fault started
        _row(faults=spoof),  # another cell: undefended
    ]
    cells = robustness.cell_stats(rows)
    assert [(c.faults, c.defences, c.n) for c in cells] == [(spoof, common["defences"], 4), (spoof, "", 1)]
    c = cells[0]
    assert c.outcomes == {"goal": 0.5, "safe_stop": 0.25, "outside": 0.25, "other": 0.0}
    assert c.inside == 0.75  # the one that ended outside was not inside all the way
    assert (c.detections, c.correct) == (2, 1)
    assert c.delay_s == pytest.approx((1.5, 2.0))
    assert c.delay_2m_s == pytest.approx((1.5, 2.0))
    assert c.alarms == 4  # three monitor declarations and one stop
    assert c.hours == pytest.approx(4 * 36.0 / 3600)
    assert (c.epochs, c.available) == (4 * 360, 4 * 350)


def test_stanford_histogram_counts_each_epoch_once():
    rng = np.random.default_rng(3)
    n = 500
    al = rng.uniform(1.0, 4.0, n)
    al[:5] = -1.0  # estimate outside the corridor: drawn at the top edge
    hpl, err = rng.uniform(0, 9, n), rng.uniform(0, 9, n)
    counts = stanford_histogram(hpl, err, al)
    assert counts.shape == (STANFORD_BINS, STANFORD_BINS) and counts.sum() == n
    expected = np.zeros_like(counts)
    w = STANFORD_TOP / STANFORD_BINS
    for p, e, a in zip(hpl, err, al, strict=True):
        x, y = (STANFORD_TOP, STANFORD_TOP) if a <= 0 else (min(e / a, STANFORD_TOP), min(p / a, STANFORD_TOP))
        expected[min(int(x / w), STANFORD_BINS - 1), min(int(y / w), STANFORD_BINS - 1)] += 1
    np.testing.assert_array_equal(counts, expected)
    text = sweep.encode_histogram(counts)
    np.testing.assert_array_equal(sweep.decode_histogram(text, counts.shape), counts)
    with pytest.raises(ValueError, match="outside"):
        sweep.decode_histogram("40.0:1", counts.shape)


def test_a_legacy_results_file_is_read_without_defences(tmp_path):
    path = tmp_path / "results.csv"
    legacy = {k: "1" for k in sweep.LEGACY_FIELDS}
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=sweep.LEGACY_FIELDS, lineterminator="\n")
    w.writeheader()
    w.writerow(legacy)
    path.write_text(buf.getvalue())
    (row,) = sweep.read_rows(path)
    assert tuple(row) == sweep.FIELDS
    assert row["defences"] == "" and row["stanford"] == "" and row["status"] == "1"


def _argv(out) -> list[str]:
    return [
        "experiment",
        "robustness",
        "--scenario",
        str(BATTLEFIELD),
        "--faults",
        "none",
        "--approaches",
        "ekf",
        "--trials",
        "1",
        "--time-limit",
        TIME_LIMIT_S,
        "--workers",
        "1",
        "--quiet",
        "--command",
        "secnav experiment robustness (test)",
        "--out",
        str(out),
    ]


def _without_wall(path) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if "wall" not in k} for r in csv.DictReader(io.StringIO(path.read_text()))]


def test_command_end_to_end_and_resume(tmp_path):
    out = tmp_path / "rb"
    assert main(_argv(out)) == 0
    results = out / "robustness" / "results.csv"
    rows = _without_wall(results)
    assert [(r["approach"], r["defences"], r["faults"]) for r in rows] == [
        ("ekf", "", ""),
        ("ekf", robustness.DEFENDED["ekf"], ""),
    ]
    assert rows[0]["raim_detections"] == "" and rows[1]["raim_detections"] != ""  # counters only when defended
    for r in rows:
        assert int(r["epochs"]) == int(r["ticks"])  # every tick is an epoch of the Stanford diagram
        counts = sweep.decode_histogram(r["stanford"], (STANFORD_BINS, STANFORD_BINS))
        assert counts.sum() == int(r["epochs"])
    md = (out / "robustness.md").read_text()
    assert md.splitlines()[2] == "Regenerate: `secnav experiment robustness (test)`"
    assert "## `none`" in md and (out / "robustness" / "none.png").stat().st_size > 0
    assert (out / "robustness" / "stanford.png").stat().st_size > 0

    # Resume: the finished sweep runs nothing and keeps its rows; one with its last row lost runs only that one.
    assert main(_argv(out)) == 0
    assert _without_wall(results) == rows
    lines = results.read_text().splitlines(keepends=True)
    results.write_text("".join(lines[:-1]) + lines[-1][:25])  # a kill in the middle of the last append
    assert main(_argv(out)) == 0
    assert _without_wall(results) == rows


def test_bad_fault_name_is_one_line(capsys):
    with pytest.raises(SystemExit) as err:
        main(["experiment", "robustness", "--faults", "spoof,nope"])
    assert err.value.code == 2
    assert "nope" in capsys.readouterr().err.splitlines()[-1]


def test_grid_strengths_selects_cells_by_value():
    assert robustness.grid_strengths("spoof") == ("spoof", robustness.FAULT_GRID["spoof"])
    assert robustness.grid_strengths("spoof=15") == ("spoof", ("spoof=15,at=10s",))
    assert robustness.grid_strengths("drop=.5") == ("drop", ("drop=0.5",))  # compared as numbers
    assert robustness.grid_strengths("slip=0.02") == ("slip", ("slip=0.02,at=0m,len=8",))
    for bad, says in [("spoof=16", "known spoof: 5, 15, 30"), ("remove=3", "give remove alone"), ("nope", "nope")]:
        with pytest.raises(ValueError, match=says):
            robustness.grid_strengths(bad)
    config = robustness.RobustnessConfig(scenario=str(BATTLEFIELD), faults=("none", "spoof=15", "blind=10"), trials=2)
    specs = robustness.cell_specs(config)
    assert sorted({s.faults for s in specs}) == ["", "blind=10,at=10s", "spoof=15,at=10s"]
    assert len(specs) == 3 * 2 * 2 * 2  # cells x approaches x (undefended, defended) x trials
    assert robustness.fault_names(("spoof=5", "none", "spoof=15")) == ("spoof", "none")
    with pytest.raises(ValueError, match="already in the list"):
        robustness.RobustnessConfig(scenario=str(BATTLEFIELD), faults=("spoof", "spoof=15"))


@pytest.mark.parametrize(("faults", "says"), [("spoof=16", "known spoof"), ("spoof,spoof=15", "repeats a strength")])
def test_bad_fault_strength_is_one_line(capsys, faults, says):
    with pytest.raises(SystemExit) as err:
        main(["experiment", "robustness", "--faults", faults])
    assert err.value.code == 2
    assert says in capsys.readouterr().err.splitlines()[-1]
