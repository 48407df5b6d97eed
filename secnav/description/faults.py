"""Faults and attacks an episode injects: their schema, the ``--fault`` parser and the scenario's ``faults:``.

A fault is written ``NAME=VALUE[,key=value...]`` on the command line (``--fault``, repeatable) and as the same
string, or as a mapping with the same keys, in a scenario's ``faults:`` list; both go through
:func:`fault_from_items`, so one fault means one :class:`FaultSpec` whichever way it was given. docs/faults.md
says what each fault does in the world (``secnav/faults.py`` injects them); this module only says what a
well-formed fault is. Errors raise :class:`FaultSpecError` naming the key and the allowed range.

Keys every fault may take: ``at`` (when it starts: ``30`` or ``30s`` seconds of simulated time, ``120m`` metres
of progress along the safe path's reference; default ``0s``). The others depend on the fault (:data:`OPTIONS`):
``landmark`` (an id of the map; default: the next landmark to be used, docs/faults.md), ``dir`` (degrees,
counter-clockwise from east), ``for`` (seconds the fault lasts; default: to the end), ``mode`` (``black`` or
``saturated``), ``len`` and ``width`` (the slip patch, metres), ``max`` (metres the ramped spoof stops at).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

# name -> (value: (low, high, unit) or None when the fault takes no value, what it is)
FAULTS: dict[str, tuple[tuple[float, float, str] | None, str]] = {
    "spoof": ((0.0, 500.0, "m"), "a landmark moved this far after the map was issued"),
    "spoof_ramp": ((0.0, 10.0, "m/s"), "a landmark creeping away at this speed"),
    "decoy": ((0.0, 500.0, "m"), "a second mesh of a landmark's class, this far from it"),
    "remove": (None, "a landmark destroyed"),
    "blind": ((0.0, 3600.0, "s"), "this many seconds of black (or saturated) frames"),
    "drop": ((0.0, 1.0, ""), "this share of the frames lost"),
    "miss": ((0.0, 1.0, ""), "this share of the detections missed"),
    "false": ((0.0, 1.0, ""), "a false detection in this share of the frames"),
    "confuse": ((0.0, 1.0, ""), "this share of the detections given another class"),
    "baseline_error": ((0.5, 2.0, ""), "the rig's true baseline is this factor times its calibration"),
    "slip": ((0.0, 2.0, ""), "a terrain patch on the path with this contact friction"),
    "kidnap": ((0.0, 100.0, "m"), "the rover displaced this far once"),
}
"""Every fault, its value's allowed range (inclusive; a positive size must be > 0) and meaning."""

_POSITIVE = {"spoof", "spoof_ramp", "decoy", "blind", "kidnap"}  # a zero value would be no fault at all

OPTIONS: dict[str, tuple[str, ...]] = {
    "spoof": ("at", "landmark", "dir"),
    "spoof_ramp": ("at", "landmark", "dir", "max"),
    "decoy": ("at", "landmark", "dir"),
    "remove": ("at", "landmark"),
    "blind": ("at", "mode"),
    "drop": ("at", "for"),
    "miss": ("at", "for"),
    "false": ("at", "for"),
    "confuse": ("at", "for"),
    "baseline_error": (),
    "slip": ("at", "len", "width"),
    "kidnap": ("at", "dir"),
}
"""The keys each fault takes besides its name."""

LANDMARK_FAULTS = ("spoof", "spoof_ramp", "decoy", "remove")
DETECTOR_FAULTS = ("miss", "false", "confuse")
BLIND_MODES = ("black", "saturated")
_RANGES = {
    "dir": (-360.0, 360.0),
    "for": (0.0, 3600.0),
    "len": (0.5, 500.0),
    "width": (0.5, 200.0),
    "max": (0.0, 500.0),
}
_AT_MAX = 1e5


class FaultSpecError(ValueError):
    """A malformed fault. ``field`` is the key (``spoof``, ``at``, ...), ``message`` what is wrong."""

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}")


@dataclass(frozen=True)
class FaultSpec:
    """One fault or attack, as the command line or a scenario gives it (docs/faults.md).

    ``value`` is None only for ``remove``. ``at_s`` / ``at_m``: the start as simulated seconds or as metres of
    progress along the path (at most one is set; neither: from the start). ``landmark`` None: the next one to be
    used. The options are None where not given (each fault's default applies).
    """

    name: str
    value: float | None = None
    at_s: float | None = None
    at_m: float | None = None
    landmark: str | None = None
    dir_deg: float | None = None
    for_s: float | None = None
    mode: str | None = None
    len_m: float | None = None
    width_m: float | None = None
    max_m: float | None = None

    def __post_init__(self) -> None:
        if self.name not in FAULTS:
            raise FaultSpecError("fault", f"unknown fault {self.name!r}; known: {', '.join(FAULTS)}")
        if self.at_s is not None and self.at_m is not None:
            raise FaultSpecError("at", "give a time or a distance, not both")

    @property
    def canonical(self) -> str:
        """The one string form: ``name=value`` then the given options in a fixed order (parses back to self)."""
        head = self.name if self.value is None else f"{self.name}={_num(self.value)}"
        parts = [head]
        if self.at_s is not None:
            parts.append(f"at={_num(self.at_s)}s")
        if self.at_m is not None:
            parts.append(f"at={_num(self.at_m)}m")
        for key, attr in _OPTION_ATTRS.items():
            if key == "at":
                continue
            v = getattr(self, attr)
            if v is not None:
                parts.append(f"{key}={v if isinstance(v, str) else _num(v)}")
        return ",".join(parts)

    def to_dict(self) -> dict[str, Any]:
        """The spec as ``summary.json`` holds it: the canonical string and the given fields."""
        out: dict[str, Any] = {"spec": self.canonical, "name": self.name, "value": self.value}
        for attr in ("at_s", "at_m", "landmark", "dir_deg", "for_s", "mode", "len_m", "width_m", "max_m"):
            v = getattr(self, attr)
            if v is not None:
                out[attr] = v
        return out


_OPTION_ATTRS = {
    "at": "at_s",
    "landmark": "landmark",
    "dir": "dir_deg",
    "for": "for_s",
    "mode": "mode",
    "len": "len_m",
    "width": "width_m",
    "max": "max_m",
}


def _num(v: float) -> str:
    return repr(int(v)) if float(v).is_integer() and abs(v) < 1e15 else repr(float(v))


def parse_fault(text: str) -> FaultSpec:
    """``NAME=VALUE[,key=value...]`` (``remove`` takes no value) -> :class:`FaultSpec`."""
    if not isinstance(text, str) or not text.strip():
        raise FaultSpecError("fault", "expected NAME=VALUE[,key=value...], got an empty string")
    items: dict[str, str | None] = {}
    for part in text.split(","):
        part = part.strip()
        key, eq, value = part.partition("=")
        key = key.strip()
        if not key:
            raise FaultSpecError("fault", f"empty item in {text!r}; expected NAME=VALUE[,key=value...]")
        if key in items:
            raise FaultSpecError(key, f"given twice in {text!r}")
        items[key] = value.strip() if eq else None
    return fault_from_items(items)


def fault_from_items(items: Mapping[str, Any]) -> FaultSpec:
    """A fault from its keys: exactly one fault name (with its value) and that fault's options.

    Values may be strings (the command line) or YAML scalars (a scenario file); both are read the same way.
    """
    names = [k for k in items if k in FAULTS]
    if len(names) != 1:
        unknown = [k for k in items if k not in _OPTION_ATTRS]
        what = f"several fault names ({', '.join(names)})"
        if not names:
            what = f"unknown fault {unknown[0]!r}" if unknown else "no fault name"
        raise FaultSpecError("fault", f"{what}; expected exactly one of: {', '.join(FAULTS)}")
    name = names[0]
    allowed = OPTIONS[name]
    for key in items:
        if key != name and key not in allowed:
            known = ", ".join(allowed) if allowed else "none"
            raise FaultSpecError(key, f"unknown key for {name}; its keys: {known}")
    fields: dict[str, Any] = {"name": name, "value": _value(name, items[name])}
    for key in allowed:
        if key in items:
            fields.update(_option(name, key, items[key]))
    return FaultSpec(**fields)


def _value(name: str, raw: Any) -> float | None:
    limits, _ = FAULTS[name]
    if limits is None:
        if raw not in (None, "", True):
            raise FaultSpecError(name, f"takes no value, got {raw!r}")
        return None
    lo, hi, unit = limits
    unit_txt = f" {unit}" if unit else ""
    if raw is None or raw == "":
        interval = f"({_num(lo)}, {_num(hi)}]" if name in _POSITIVE else f"[{_num(lo)}, {_num(hi)}]"
        raise FaultSpecError(name, f"needs a value in {interval}{unit_txt}")
    v = _number(name, raw)
    if not lo <= v <= hi or (name in _POSITIVE and v <= 0.0):
        interval = f"({_num(lo)}, {_num(hi)}]" if name in _POSITIVE else f"[{_num(lo)}, {_num(hi)}]"
        raise FaultSpecError(name, f"{_num(v)} is outside the allowed range {interval}{unit_txt}")
    return v


def _number(key: str, raw: Any) -> float:
    if isinstance(raw, bool):
        raise FaultSpecError(key, f"expected a number, got {raw!r}")
    try:
        v = float(raw)
    except (TypeError, ValueError):
        raise FaultSpecError(key, f"expected a number, got {raw!r}") from None
    if not math.isfinite(v):
        raise FaultSpecError(key, f"expected a finite number, got {raw!r}")
    return v


def _option(name: str, key: str, raw: Any) -> dict[str, Any]:
    if raw is None or raw == "":
        raise FaultSpecError(key, "needs a value")
    if key == "at":
        return _at(name, raw)
    if key == "landmark":
        if not isinstance(raw, str):
            raise FaultSpecError(key, f"expected a landmark id, got {raw!r}")
        return {"landmark": None if raw == "next" else raw}
    if key == "mode":
        if raw not in BLIND_MODES:
            raise FaultSpecError(key, f"{raw!r} is not one of: {', '.join(BLIND_MODES)}")
        return {"mode": raw}
    v = _number(key, raw)
    lo, hi = _RANGES[key]
    positive = key in ("for", "max")
    if not lo <= v <= hi or (positive and v <= 0):
        interval = f"({_num(lo)}, {_num(hi)}]" if positive else f"[{_num(lo)}, {_num(hi)}]"
        raise FaultSpecError(key, f"{_num(v)} is outside the allowed range {interval}")
    return {_OPTION_ATTRS[key]: v}


def _at(name: str, raw: Any) -> dict[str, float]:
    text = str(raw).strip()
    unit = "s"
    if text.endswith(("s", "m")) and not isinstance(raw, int | float):
        text, unit = text[:-1].strip(), text[-1]
    v = _number("at", text)
    if not 0.0 <= v <= _AT_MAX:
        raise FaultSpecError("at", f"{_num(v)} is outside the allowed range [0, {_num(_AT_MAX)}] (s, or m with 'm')")
    if name == "slip" and unit != "m":
        raise FaultSpecError("at", f"a slip patch lies at a distance along the path, e.g. at=40m; got {raw!r}")
    return {"at_s": v} if unit == "s" else {"at_m": v}


def parse_faults(texts: Sequence[str]) -> tuple[FaultSpec, ...]:
    """Several ``--fault`` strings; ``baseline_error`` at most once (the rig has one baseline)."""
    faults = tuple(parse_fault(t) for t in texts)
    check_fault_set(faults)
    return faults


def check_fault_set(faults: Sequence[FaultSpec]) -> None:
    """Rules across faults: one ``baseline_error`` at most."""
    if sum(f.name == "baseline_error" for f in faults) > 1:
        raise FaultSpecError("baseline_error", "given more than once; the rig has one baseline")


def canonical_faults(faults: Sequence[FaultSpec]) -> str:
    """The faults as one string (``;`` between faults, in the given order): ``""`` for none."""
    return ";".join(f.canonical for f in faults)


def faults_from_canonical(text: str) -> tuple[FaultSpec, ...]:
    """The inverse of :func:`canonical_faults`."""
    return parse_faults([t for t in text.split(";") if t.strip()]) if text else ()
