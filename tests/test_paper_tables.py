"""``secnav experiment paper-tables``: the interval against SciPy, the tables against numpy on results.csv, resuming."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from conftest import BATTLEFIELD
from scipy import stats

from secnav.cli import main
from secnav.paper_tables import PAPER, PaperTablesConfig, mean_ci95

PATHS = "pc1-p1,pc2-p1"  # the shortest path of class 1 and of class 2: whole episodes, a few seconds in all
TRIALS = 2


def _argv(out) -> list[str]:
    return [
        "experiment",
        "paper-tables",
        "--scenario",
        str(BATTLEFIELD),
        "--perception",
        "model",
        "--trials",
        str(TRIALS),
        "--paths",
        PATHS,
        "--workers",
        "2",
        "--quiet",
        "--out",
        str(out),
    ]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper-tables")
    assert main(_argv(out)) == 0
    return out


def _rows(out) -> list[dict[str, str]]:
    with open(out / "results.csv", newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("n", [2, 3, 7, 30])
def test_the_interval_is_scipys_student_t_interval(n):
    x = np.random.default_rng(n).normal(3.0, 2.0, n)
    mean, lo, hi = mean_ci95(x)
    want = stats.t.interval(0.95, n - 1, loc=np.mean(x), scale=stats.sem(x))
    assert mean == pytest.approx(np.mean(x))
    assert (lo, hi) == pytest.approx(want, rel=1e-12)


def test_one_value_has_no_spread_and_none_is_an_error():
    assert mean_ci95([4.5]) == (4.5, 4.5, 4.5)
    with pytest.raises(ValueError, match="at least one"):
        mean_ci95([])


def test_the_paper_means_are_the_means_of_its_classes():
    # A check of the transcription: Table I's mean column is the mean of its three classes (to its rounding).
    for approach, row in PAPER.length_error_pct.items():
        assert np.mean([row["1"], row["2"], row["3"]]) == pytest.approx(row["mean"], abs=0.006), approach


def test_every_file_is_written(made):
    from PIL import Image

    rows = _rows(made)
    assert len(rows) == 2 * 2 * TRIALS
    assert {(r["path"], r["approach"]) for r in rows} == {(p, a) for p in PATHS.split(",") for a in ("lanbloc", "ekf")}
    for name in ("errors.png", "paper_vs_ours.png"):
        with Image.open(made / name) as im:
            assert im.format == "PNG" and im.size[0] > 300 and im.size[1] > 150
    tables = json.loads((made / "tables.json").read_text())
    assert tables["world"] == "physics" and tables["perception"] == "model" and tables["trials"] == TRIALS
    assert tables["command"].startswith("secnav experiment paper-tables ") and f"--paths {PATHS}" in tables["command"]
    assert tables["paper"]["ade_m"] == {"lanbloc": 5.56, "ekf": 2.97}


def test_the_tables_are_the_means_of_the_results(made):
    rows = _rows(made)
    classes = json.loads((made / "tables.json").read_text())["classes"]
    assert set(classes) == {"1", "2", "all"}
    for cls, by_approach in classes.items():
        assert set(by_approach) == {"lanbloc", "ekf"}
        for approach, got in by_approach.items():
            sel = [r for r in rows if r["approach"] == approach and (cls == "all" or r["path_class"] == cls)]
            assert got["episodes"] == len(sel) == (2 if cls == "all" else 1) * TRIALS
            for metric in ("length_error_pct", "ade_m", "fde_m", "ape_rmse_m"):
                x = np.array([float(r[metric]) for r in sel])
                assert got[metric]["mean"] == pytest.approx(x.mean(), rel=1e-12)
                want = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
                assert got[metric]["ci95"] == pytest.approx(list(want), rel=1e-9)
            assert got["inside_share"] == np.mean([float(r["inside_fraction"]) == 1.0 for r in sel])
            assert got["goal_share"] == np.mean([r["reached_goal"] == "True" for r in sel])


def test_the_markdown_holds_the_papers_numbers_and_ours(made):
    md = (made / "tables.md").read_text()
    tables = json.loads((made / "tables.json").read_text())
    for value in ("9.93", "11.23", "10.31", "10.49", "5.76", "7.42", "6.35", "6.51", "5.56", "5.99", "2.97", "3.27"):
        assert value in md
    for cls in ("1", "2"):
        for approach in ("lanbloc", "ekf"):
            stat = tables["classes"][cls][approach]["length_error_pct"]
            half = (stat["ci95"][1] - stat["ci95"][0]) / 2
            assert f"| {stat['mean']:.2f} ± {half:.2f} |" in md
    ade = tables["classes"]["all"]["ekf"]["ade_m"]["mean"]
    assert f"{ade:.2f}" in md
    assert tables["command"] in md and "perception `model`" in md and "2 trial(s)" in md


def test_a_rerun_resumes_without_running_an_episode(made):
    before = {name: (made / name).read_bytes() for name in ("results.csv", "tables.json", "tables.md")}
    assert main(_argv(made)) == 0
    # results.csv keeps each row's wall_time_s byte for byte: no episode ran again.
    for name, data in before.items():
        assert (made / name).read_bytes() == data, name


def test_an_unknown_world_and_images_in_the_kinematic_world_are_refused_in_one_line(capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main([*_argv(tmp_path), "--world", "moon"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--world" in err and "kinematic" in err and "physics" in err
    assert main([*_argv(tmp_path), "--world", "kinematic", "--perception", "rendered"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "kinematic" in err and "rendered" in err
    assert not (tmp_path / "results.csv").exists()
    assert main([*_argv(tmp_path), "--world", "kinematic", "--fix-method", "resection"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--fix-method resection" in err and "trilateration" in err
    assert not (tmp_path / "results.csv").exists()
    with pytest.raises(ValueError, match="kinematic"):
        PaperTablesConfig(scenario=str(BATTLEFIELD), world="kinematic", fix_method="resection")
    cfg = PaperTablesConfig(scenario=str(BATTLEFIELD), fix_method="resection")
    assert cfg.command("o").endswith("--fix-method resection --out o")
    with pytest.raises(ValueError, match="moon"):
        PaperTablesConfig(scenario=str(BATTLEFIELD), world="moon")
    with pytest.raises(ValueError, match="oracle"):
        PaperTablesConfig(scenario=str(BATTLEFIELD), world="physics", approaches=("oracle",))


def test_the_comparison_bars_stand_where_the_values_are(tmp_path):
    from PIL import Image

    from secnav.plots import PATH_CLASS_COLOURS, plot_ours_vs_paper

    colour = np.array([int(PATH_CLASS_COLOURS[0][i : i + 2], 16) for i in (1, 3, 5)], dtype=float)

    def share(height: float) -> float:
        ours = {"lanbloc": {"class 1": (height, height - 0.5, height + 0.5)}}
        plot_ours_vs_paper([("y", ours, {"lanbloc": {"class 1": 10.0}})], tmp_path / "bars.png")
        image = np.asarray(Image.open(tmp_path / "bars.png").convert("RGB"), dtype=float)
        return float((np.abs(image - colour).max(axis=2) < 30).mean())

    # Our solid bar grows with our value against the same paper bar (the paper's is hatched, mostly white).
    assert 0.0 < share(2.0) < share(8.0)
