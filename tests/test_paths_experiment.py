"""experiments/paths.py: faults and defences reach every episode of its sweep; a bad fault stops it before any."""

from __future__ import annotations

import csv
import importlib.util

import pytest
from conftest import PROVING_GROUND, REPO


def _script(name: str):
    """An ``experiments/`` script loaded as a module (the folder is not a package)."""
    spec = importlib.util.spec_from_file_location(f"experiments_{name}", REPO / "experiments" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _rows(out):
    with open(out / "results.csv", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_a_fault_naming_an_unknown_landmark_exits_2_before_any_episode(tmp_path, capsys):
    paths = _script("paths")
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_:
        paths.main(["--scenario", str(PROVING_GROUND), "--perception", "model", "--fault", "spoof=15,landmark=NOPE",
                    "--out", str(out), "--quiet"])  # fmt: skip
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--fault" in err and "NOPE" in err
    assert not out.exists()


def test_an_unreadable_scenario_exits_2_with_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        _script("paths").main(["--scenario", str(tmp_path / "none.yaml"), "--out", str(tmp_path / "out"), "--quiet"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "none.yaml" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_the_fault_and_the_defences_are_in_every_row_and_act(tmp_path):
    paths = _script("paths")
    out = tmp_path / "out"
    base = ["--scenario", str(PROVING_GROUND), "--perception", "model", "--backend", "serial", "--quiet"]
    assert paths.main([*base, "--fault", "drop=1", "--defences", "gate,raim", "--out", str(out)]) == 0
    rows = _rows(out)
    assert rows and all(r["faults"] == "drop=1" and r["defences"] == "raim,gate" for r in rows)
    assert all(int(r["fixes"]) == 0 for r in rows)  # every frame dropped: no fix at all
    assert "faults drop=1, defences raim,gate" in (out / "tables.md").read_text(encoding="utf-8")
    clean = tmp_path / "clean"
    assert paths.main([*base, "--out", str(clean)]) == 0
    rows = _rows(clean)
    assert all(r["faults"] == "" and r["defences"] == "" and int(r["fixes"]) > 0 for r in rows)


@pytest.mark.parametrize("world", ["physics", "kinematic"])
def test_path_figures_draws_the_tracks_of_the_sweeps_first_trials(tmp_path, world):
    """The figures script reruns the sweep's first trials: the true tracks it draws are those of the sweep's specs
    (same seeds), and it writes one class figure per class and the error-along-path figure."""
    from secnav import sweep
    from secnav.description.scenario import load_scenario

    figures = _script("path_figures")
    scenario = load_scenario(PROVING_GROUND)
    out = tmp_path / "fig"
    argv = ["--scenario", str(PROVING_GROUND), "--world", world, "--trials", "1", "--sample", "1"]
    assert figures.main([*argv, "--approaches", "ekf", "--workers", "1", "--out", str(out)]) == 0
    for cls in {sp.path_class for sp in scenario.safe_paths}:
        assert (out / f"class{cls}.png").stat().st_size > 10_000
    assert (out / "error_along_path.png").stat().st_size > 10_000
    if world == "physics":  # the first spec of the paper-tables sweep gives the track the figure script ran
        spec = sweep.expand_grid(PROVING_GROUND, None, ("ekf",), trials=1)[0]
        runs = list(figures._physics_tracks(str(PROVING_GROUND), scenario, [spec.path], ["ekf"], 1, "model", 1))
        assert runs[0][:2] == (spec.path, "ekf")
        assert (runs[0][3][0] == sweep.physics_episode(spec).truth[:, :2]).all()
