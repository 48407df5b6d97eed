"""Hostile scenario files: the loader either returns a scenario that the rest can use, or raises one
:class:`ScenarioError` line naming the file and the field; nothing else escapes (docs/design.md, "Hostile input").

The fuzzers are seeded and small here (``tests/fuzz_budget.py``: ``SECNAV_FUZZ_EXAMPLES`` raises them). The path
geometry fuzzer has an independent oracle: exact integer segment tests for self-crossing and plain point-to-segment
distances for the clearance, against which the loader's shapely checks are compared both ways.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import math

import pytest
import yaml
from conftest import PROVING_GROUND
from fuzz_budget import fuzz
from hypothesis import assume, given
from hypothesis import strategies as st

from secnav.description.catalog import LANDMARK_CLASSES, scaled_footprint_radius_m
from secnav.description.scenario import (
    MAX_FILE_BYTES,
    MAX_SIDE_M,
    Scenario,
    ScenarioError,
    load_scenario,
    scenario_from_dict,
)
from secnav.guidance.safe_path import build_safe_path

PG_TEXT = PROVING_GROUND.read_text(encoding="utf-8")
PG_TREE = yaml.safe_load(PG_TEXT)
FILE = "fuzz.yaml"


def _nodes(tree, prefix=()):
    """Every place in a parsed YAML tree, as a tuple of keys and indices."""
    yield prefix
    items = tree.items() if isinstance(tree, dict) else enumerate(tree) if isinstance(tree, list) else ()
    for key, value in items:
        yield from _nodes(value, (*prefix, key))


NODES = list(_nodes(PG_TREE))[1:]

HOSTILE = st.one_of(
    st.sampled_from(
        [
            *(math.nan, math.inf, -math.inf, 10**400, -(10**400), 1e308, -1e308, 0, -1, -0.0, 5e-324, 2**64, 2**32),
            *("", " ", "\n", "a\x00b", "x" * 500, "a/b", "tower", "pg-1", "1.0", "\u2028"),
            *(None, True, False, [], {}, [[]], [None], [1e308, 1e308], [[0, 0], [0, 0]], {"x": 1}),
        ]
    ),
    st.integers(),
    st.floats(),
    st.text(max_size=8),
    st.lists(st.one_of(st.floats(), st.integers(-(2**70), 2**70)), max_size=5),
    st.lists(st.lists(st.floats(-20, 120), min_size=2, max_size=2), max_size=6),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)


def _mutated(tree, path, action, value):
    tree = copy.deepcopy(tree)
    *parents, last = path
    node = tree
    for key in parents:
        node = node[key]
    if action == "delete":
        del node[last]
    elif action == "add" and isinstance(node[last], dict):
        node[last][value if isinstance(value, str | int | float | bool) or value is None else "extra"] = value
    else:
        node[last] = value
    return tree


def _assert_one_line(err: ScenarioError, file: str) -> None:
    text = str(err)
    assert text.splitlines() == [text], f"not one line: {text!r}"
    assert text.startswith(f"{file}: ") and err.field and err.message, text


def _numbers(obj):
    if dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            yield from _numbers(getattr(obj, f.name))
    elif isinstance(obj, tuple | list):
        for v in obj:
            yield from _numbers(v)
    elif isinstance(obj, float | int) and not isinstance(obj, bool):
        yield obj


def _assert_usable(s: Scenario) -> None:
    """What the commands do with a scenario before they build a world must work on anything the loader accepts."""
    numbers = [v for name, value in vars(s).items() if name != "generator" for v in _numbers(value)]
    assert all(math.isfinite(v) for v in numbers)
    xmin, ymin, xmax, ymax = s.bounds
    assert xmax - xmin <= MAX_SIDE_M and ymax - ymin <= MAX_SIDE_M
    assert s.capture_every >= 1 and s.timing.substeps >= 1
    for sp in s.safe_paths:
        assert all(xmin <= x <= xmax and ymin <= y <= ymax for x, y in sp.points)
        geometry = build_safe_path(sp)
        assert geometry.corridor.is_valid and geometry.corridor.area > 0


def _load_tree(tree) -> Scenario | None:
    try:
        s = scenario_from_dict(tree, FILE)
    except ScenarioError as err:
        _assert_one_line(err, FILE)
        return None
    _assert_usable(s)
    return s


def test_the_proving_ground_itself_is_usable():
    assert _load_tree(copy.deepcopy(PG_TREE)) is not None


@fuzz(100)
@given(
    where=st.sampled_from(NODES),
    action=st.sampled_from(["replace", "replace", "delete", "add"]),
    value=HOSTILE,
)
def test_a_mutated_scenario_loads_or_names_the_field(where, action, value):
    _load_tree(_mutated(PG_TREE, where, action, value))


@fuzz(60)
@given(changes=st.lists(st.tuples(st.sampled_from(NODES), st.sampled_from(["replace", "delete"]), HOSTILE), max_size=4))
def test_several_mutations_at_once(changes):
    tree = PG_TREE
    for where, action, value in changes:
        try:
            tree = _mutated(tree, where, action, value)
        except (KeyError, IndexError, TypeError):  # an earlier change removed or replaced this place
            continue
    _load_tree(tree)


# -------------------------------------------------------------------------------------------------------------
# Path geometry against an independent oracle (exact integer arithmetic, no shapely)

LANDMARKS = (("A", "tower", (95, 95)), ("B", "mast", (95, 5)), ("C", "lighthouse", (5, 95)), ("D", "silo", (50, 50)))
MARGIN = 2.0


def _minimal(points, classes=("tower", "mast", "lighthouse", "silo")) -> dict:
    return {
        "name": "fuzz",
        "seed": 0,
        "bounds": [0, 0, 100, 100],
        "landmarks": [
            {"id": lid, "class": cls, "position": list(pos)}
            for (lid, _, pos), cls in zip(LANDMARKS, classes, strict=True)
        ],
        "safe_paths": [{"id": "p", "path_class": 1, "points": points, "margin_m": MARGIN, "segment_length_m": 10}],
        "rover": {"start": [1, 1, 0], "limits": {"v_max": 1, "a": 1, "d": 1, "m": 1}},
    }


def _orient(a, b, c) -> int:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _within(a, b, p) -> bool:
    return min(a[0], b[0]) <= p[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= p[1] <= max(a[1], b[1])


def _segments_touch(a, b, c, d) -> bool:
    o1, o2, o3, o4 = _orient(a, b, c), _orient(a, b, d), _orient(c, d, a), _orient(c, d, b)
    if o1 * o2 < 0 and o3 * o4 < 0:
        return True
    return any(
        o == 0 and _within(s, e, p) for o, s, e, p in ((o1, a, b, c), (o2, a, b, d), (o3, c, d, a), (o4, c, d, b))
    )


def _folds_back(joint, p, q) -> bool:
    """Two segments from ``joint`` to ``p`` and to ``q`` overlap (collinear, same direction)."""
    return (
        _orient(joint, p, q) == 0 and (p[0] - joint[0]) * (q[0] - joint[0]) + (p[1] - joint[1]) * (q[1] - joint[1]) > 0
    )


def _simple(pts) -> bool:
    """No two segments of the polyline meet but consecutive ones at their joint (and a closed loop's two ends)."""
    segs = list(itertools.pairwise(pts))
    closed = pts[0] == pts[-1]
    for i in range(len(segs)):
        for j in range(i + 1, len(segs)):
            (a, b), (c, d) = segs[i], segs[j]
            if j == i + 1:  # they share b == c: they meet elsewhere only if they overlap
                if _folds_back(b, a, d):
                    return False
            elif closed and i == 0 and j == len(segs) - 1:  # they share a == d
                if _folds_back(a, b, c):
                    return False
            elif _segments_touch(a, b, c, d):
                return False
    return True


def _distance_to_segment(p, a, b) -> float:
    ax, ay, bx, by, px, py = *a, *b, *p
    dx, dy = bx - ax, by - ay
    if dx == dy == 0:
        return math.hypot(px - ax, py - ay)
    t = max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy)))
    return math.hypot(px - ax - t * dx, py - ay - t * dy)


@fuzz(150)
@given(points=st.lists(st.tuples(st.integers(-5, 105), st.integers(-5, 105)), max_size=7))
def test_path_geometry_is_accepted_exactly_when_it_is_valid(points):
    clearances = (
        [
            min(_distance_to_segment(pos, a, b) for a, b in itertools.pairwise(points))
            - MARGIN
            - scaled_footprint_radius_m(cls, None)
            for _, cls, pos in LANDMARKS
        ]
        if len(points) >= 2
        else []
    )
    assume(all(abs(c) > 0.1 for c in clearances))  # shapely's buffers are polygons: a near-tie is not decided here
    valid = (
        len(points) >= 2
        and all(0 <= x <= 100 and 0 <= y <= 100 for x, y in points)
        and all(p != q for p, q in itertools.pairwise(points))
        and _simple(points)
        and all(c > 0 for c in clearances)
    )
    try:
        s = scenario_from_dict(_minimal([list(map(float, p)) for p in points]), FILE)
    except ScenarioError as err:
        _assert_one_line(err, FILE)
        assert not valid, f"a valid path was refused: {err}"
        assert err.field.startswith("safe_paths[0].points"), err
        return
    assert valid, "the loader accepted an invalid path"
    _assert_usable(s)


@fuzz(60)
@given(classes=st.lists(st.one_of(st.sampled_from(LANDMARK_CLASSES), st.text(max_size=12)), min_size=4, max_size=4))
def test_a_landmark_class_outside_the_catalogue_is_refused(classes):
    tree = _minimal([[10.0, 20.0], [40.0, 20.0]], classes=tuple(classes))
    try:
        scenario_from_dict(tree, FILE)
    except ScenarioError as err:
        _assert_one_line(err, FILE)
        bad = next(i for i, c in enumerate(classes) if c not in LANDMARK_CLASSES)
        assert err.field == f"landmarks[{bad}].class", err
        return
    assert all(c in LANDMARK_CLASSES for c in classes)


# -------------------------------------------------------------------------------------------------------------
# Whole files: bytes, text, and the proving ground's YAML with characters changed


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz-scenario") / "scenario.yaml"


YAML_NOISE = st.text(alphabet=":[]{}-#&*!|>'\",%@?\n\t 0123456789.eE+-naif\x00\x85\ufeff", max_size=6)


@fuzz(60)
@given(edits=st.lists(st.tuples(st.integers(0, len(PG_TEXT)), st.integers(0, 8), YAML_NOISE), min_size=1, max_size=4))
def test_an_edited_yaml_file_loads_or_names_the_field(scratch, edits):
    text = PG_TEXT
    for at, cut, noise in edits:
        at = min(at, len(text))
        text = text[:at] + noise + text[at + cut :]
    scratch.write_bytes(text.encode("utf-8", "surrogatepass"))
    _load_file(scratch)


@fuzz(40)
@given(data=st.one_of(st.binary(max_size=300), st.text(max_size=300).map(lambda t: t.encode("utf-8", "surrogatepass"))))
def test_any_bytes_load_or_name_the_field(scratch, data):
    scratch.write_bytes(data)
    _load_file(scratch)


def _load_file(path) -> None:
    try:
        s = load_scenario(path)
    except ScenarioError as err:
        _assert_one_line(err, str(path))
        return
    _assert_usable(s)


DEEP = "a: " + "[" * 600 + "]" * 600  # past the recursion limit of PyYAML's composer (two frames a level)


@pytest.mark.parametrize(
    ("text", "field", "phrase"),
    [
        (DEEP, "<yaml>", "nested too deeply"),
        ("seed: " + "9" * 5000, "<yaml>", "cannot be read"),  # Python's int() refuses over 4300 digits
        ("? [a, b]\n: 1\n", "line 1, column 3", "plain value"),  # a list as a key: PyYAML's TypeError
        ("when: 2001-02-30\n", "<yaml>", "cannot be read"),  # a timestamp that is no date
        ("a: !!int zz\n", "<yaml>", "cannot be read"),
        ("a: 1\x00\n", "<yaml>", "special characters"),  # ReaderError: several lines from PyYAML
    ],
)
def test_hostile_yaml_is_one_line(tmp_path, text, field, phrase):
    path = tmp_path / "s.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    _assert_one_line(err.value, str(path))
    assert err.value.field.startswith(field) and phrase in err.value.message, err.value


def test_an_alias_bomb_is_not_expanded(tmp_path):
    """YAML aliases nest 4^20 references in ``generator``: the loader keeps them as references, it never walks them."""
    bomb = "generator:\n  a0: &a0 [1, 1, 1, 1]\n" + "".join(
        f"  a{i + 1}: &a{i + 1} [*a{i}, *a{i}, *a{i}, *a{i}]\n" for i in range(20)
    )
    path = tmp_path / "bomb.yaml"
    path.write_text(PG_TEXT + bomb)
    node = dict(load_scenario(path).generator)["a20"]
    for _ in range(21):
        node = node[0]
    assert node == 1  # (an assertion on the lists themselves would have pytest print 4^20 of them)


def _pg_with(**changes) -> dict:
    tree = copy.deepcopy(PG_TREE)
    for dotted, value in changes.items():
        *parents, last = dotted.split("__")
        node = tree
        for key in parents:
            node = node[int(key)] if key.isdigit() else node[key]
        node[int(last) if last.isdigit() else last] = value
    return tree


@pytest.mark.parametrize(
    ("changes", "field", "phrase"),
    [
        ({"seed": 10**400}, "seed", "outside the allowed range [0, 4294967295]"),
        ({"bounds": [0, 0, 10**400, 80]}, "bounds[2]", "too large"),  # float() overflows
        ({"bounds": [0, 0, 1e5, 1e5]}, "bounds", "at most 2000 m"),  # a 1 m terrain grid over it: 10^10 cells
        ({"camera": {"rate_hz": 5e-324}}, "camera.rate_hz", "[0.01,"),  # 1/(rate*dt) is inf: round() overflowed
        ({"landmarks__0__id": "L\x001"}, "landmarks[0].id", "letters, digits"),  # MuJoCo names are C strings
        ({"landmarks__0__id": "a/b"}, "landmarks[0].id", "letters, digits"),  # a Rerun entity path separator
        ({"name": "two\nlines"}, "name", "printable"),
        ({"landmarks__0__class": "x" * 10_000}, "landmarks[0].class", "is not one of"),
        ({"terrain": {"amplitude_m\nx": 1}}, "terrain.amplitude_m\\nx", "unknown key"),
        ({"safe_paths__0__points": [[10.0, 20.0]] * 2 + [[11.0, 20.0]] * 10_001}, "safe_paths[0].points", "at most"),
    ],
)
def test_hostile_fields_are_one_line_naming_the_field(changes, field, phrase):
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(_pg_with(**changes), FILE)
    _assert_one_line(err.value, FILE)
    assert err.value.field == field and phrase in err.value.message, err.value
    assert len(str(err.value)) < 400, "a hostile value is quoted cut short"


def test_a_huge_or_endless_file_is_refused_unread(tmp_path):
    big = tmp_path / "big.yaml"
    big.write_bytes(b"#" * (MAX_FILE_BYTES + 1))
    for path in (big, "/dev/zero"):
        with pytest.raises(ScenarioError, match="larger than the 8 MiB"):
            load_scenario(path)
    with pytest.raises(ScenarioError, match="not UTF-8"):
        (tmp_path / "latin1.yaml").write_bytes("name: caf\xe9\n".encode("latin-1"))
        load_scenario(tmp_path / "latin1.yaml")
