"""Scenario loading: valid files load, a catalogue of broken ones fails naming the field."""

from __future__ import annotations

import copy
import subprocess
import sys

import pytest
import yaml
from conftest import PROVING_GROUND, SCENES

from secnav.cli import main as cli_main
from secnav.description.scenario import ScenarioError, load_scenario, scenario_from_dict


@pytest.fixture(scope="module")
def tree():
    return yaml.safe_load(PROVING_GROUND.read_text())


@pytest.mark.parametrize("path", sorted(SCENES.glob("*.yaml")), ids=lambda p: p.stem)
def test_committed_scenes_are_valid(path):
    s = load_scenario(path)
    assert s.source == str(path)
    assert len({lm.id for lm in s.landmarks}) == len(s.landmarks)


def test_fields_are_typed_and_frozen(proving_ground):
    s = proving_ground
    assert s.bounds == (0.0, 0.0, 80.0, 80.0)
    assert s.landmarks[0].cls == "tower" and s.landmarks[0].position == (30.0, 10.0)
    assert s.hazards[1].circle.radius == 4.0
    assert s.camera.resolution == (320, 240) and s.capture_every == 2
    assert s.timing.substeps == 50
    with pytest.raises(AttributeError):
        s.name = "other"  # frozen


def _set(tree, path, value):
    node = tree
    for key in path[:-1]:
        node = node[key]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value


_DELETE = object()

# (change to the proving ground, the field the error must name, a phrase the message must contain)
CATALOGUE = [
    (("colour",), "blue", "colour", "unknown key"),
    (("landmarks", 0, "height"), 3.0, "landmarks[0].height", "unknown key"),
    (("name",), _DELETE, "name", "missing required key"),
    (("seed",), "eleven", "seed", "expected an integer"),
    (("seed",), True, "seed", "expected an integer"),
    (("bounds",), [0, 0, 80], "bounds", "expected a list of 4"),
    (("bounds",), [80, 0, 0, 80], "bounds", "xmin < xmax"),
    (("landmarks", 1, "position"), [45.0, 95.0], "landmarks[1].position", "outside bounds"),
    (("landmarks", 1, "position"), [45.0, "north"], "landmarks[1].position[1]", "expected a number"),
    (("landmarks", 2, "class"), "pyramid", "landmarks[2].class", "is not one of"),
    (("landmarks", 2, "id"), "L1", "landmarks[2].id", "duplicate id 'L1'"),
    (("hazards", 0, "id"), "L3", "hazards[0].id", "duplicate id"),
    (("hazards", 0, "polygon"), [[22, 28], [30, 36], [30, 28], [22, 36]], "hazards[0].polygon", "self-intersects"),
    (("hazards", 0, "polygon"), [[22, 28], [30, 27]], "hazards[0].polygon", "at least 3"),
    (("hazards", 0, "kind"), "dragons", "hazards[0].kind", "is not one of"),
    (("hazards", 1, "circle", "radius"), -1.0, "hazards[1].circle.radius", "outside the allowed range"),
    (
        ("hazards", 0, "polygon"),
        [[20, 18], [30, 18], [30, 24], [20, 24]],
        "safe_paths[0].points",
        "crosses hazard 'H1'",
    ),
    (("obstacles", 0, "position"), [25.0, 21.0], "safe_paths[0].points", "crosses obstacle 'O1'"),
    (("landmarks", 0, "position"), [24.0, 22.0], "safe_paths[0].points", "crosses landmark 'L1'"),
    (("obstacles", 0, "size"), [2.0, 1.0], "obstacles[0].size", "needs size [length, width, height]"),
    (("obstacles", 1, "shape"), "pyramid", "obstacles[1].shape", "is not one of"),
    (("safe_paths", 0, "points"), [[10, 20]], "safe_paths[0].points", "at least 2"),
    (("safe_paths", 0, "points"), [[10, 20], [10, 20], [20, 20]], "safe_paths[0].points[1]", "repeats the previous"),
    (("safe_paths", 0, "margin_m"), 0.0, "safe_paths[0].margin_m", "outside the allowed range"),
    (("safe_paths", 0, "path_class"), 1.5, "safe_paths[0].path_class", "expected an integer"),
    (("rover", "limits", "v_max"), 0, "rover.limits.v_max", "outside the allowed range"),
    (("rover", "limits", "m"), _DELETE, "rover.limits.m", "missing required key"),
    (("rover", "start"), [10.0, -5.0, 0.0], "rover.start", "outside bounds"),
    (("camera", "resolution"), [320, 8], "camera.resolution[1]", "outside the allowed range"),
    (("camera", "rate_hz"), 3.0, "camera.rate_hz", "does not divide the control rate"),
    (("camera", "baseline_m"), float("nan"), "camera.baseline_m", "finite"),
    (("timing", "control_dt"), 0.0105, "timing.control_dt", "whole number of physics steps"),
    (("terrain", "amplitude_m"), 9.0, "terrain.amplitude_m", "outside the allowed range"),
]


@pytest.mark.parametrize("path,value,field,phrase", CATALOGUE, ids=[c[2] + ":" + c[3] for c in CATALOGUE])
def test_bad_scenario_names_the_field(tree, path, value, field, phrase):
    broken = copy.deepcopy(tree)
    _set(broken, path, value)
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(broken, "broken.yaml")
    err = info.value
    assert err.file == "broken.yaml"
    assert err.field == field, str(err)
    assert phrase in err.message, str(err)
    assert str(err).startswith(f"broken.yaml: {field}: ") and "\n" not in str(err)


def test_yaml_syntax_and_duplicate_keys_are_reported_with_a_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: a\nname: b\n")
    with pytest.raises(ScenarioError, match=r"bad.yaml: line 2, column 1: YAML syntax error: duplicate key 'name'"):
        load_scenario(bad)
    bad.write_text("name: [unclosed\n")
    with pytest.raises(ScenarioError, match="YAML syntax error"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.yaml")


def test_check_command_verdicts(tmp_path, capsys):
    assert cli_main(["check", str(PROVING_GROUND)]) == 0
    assert capsys.readouterr().out.startswith("valid: ")
    broken = tmp_path / "broken.yaml"
    broken.write_text(PROVING_GROUND.read_text().replace("margin_m: 4.0", "margin_m: -4.0"))
    assert cli_main(["check", str(broken)]) == 1
    out = capsys.readouterr().out.strip().splitlines()
    assert out == [f"invalid: {broken}: safe_paths[0].margin_m: -4.0 is outside the allowed range [0.5, 50.0]"]


def test_check_command_exit_status_from_a_shell(tmp_path):
    broken = tmp_path / "broken.yaml"
    broken.write_text(PROVING_GROUND.read_text().replace("class: silo", "class: pyramid"))
    run = subprocess.run([sys.executable, "-m", "secnav", "check", str(broken)], capture_output=True, text=True)
    assert run.returncode == 1
    assert "landmarks[1].class: 'pyramid' is not one of" in run.stdout
