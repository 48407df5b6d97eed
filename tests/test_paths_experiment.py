"""experiments/paths.py: faults and defences reach every episode of its sweep; a bad fault stops it before any."""

from __future__ import annotations

import csv
import importlib.util

import pytest
from conftest import PROVING_GROUND, REPO


def _paths_module():
    spec = importlib.util.spec_from_file_location("paths_experiment", REPO / "experiments" / "paths.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _rows(out):
    with open(out / "results.csv", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_a_fault_naming_an_unknown_landmark_exits_2_before_any_episode(tmp_path, capsys):
    paths = _paths_module()
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_:
        paths.main(["--scenario", str(PROVING_GROUND), "--perception", "model", "--fault", "spoof=15,landmark=NOPE",
                    "--out", str(out), "--quiet"])  # fmt: skip
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--fault" in err and "NOPE" in err
    assert not out.exists()


def test_the_fault_and_the_defences_are_in_every_row_and_act(tmp_path):
    paths = _paths_module()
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
