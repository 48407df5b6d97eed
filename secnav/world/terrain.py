"""Gentle procedural terrain: a smooth height function shared by the world builder and the tests."""

from __future__ import annotations

import numpy as np

from secnav.description.scenario import Scenario

_N_WAVES = 6


def _waves(scenario: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # The terrain has its own stream derived from the scenario seed, so adding terrain does not
    # shift any other random draw of an episode.
    rng = np.random.default_rng(np.random.SeedSequence([scenario.seed, 0x7E44A1]))
    angles = rng.uniform(0.0, np.pi, _N_WAVES)
    scales = scenario.terrain.wavelength_m * rng.uniform(0.6, 1.6, _N_WAVES)
    k = np.stack([np.cos(angles), np.sin(angles)], axis=1) * (2 * np.pi / scales)[:, None]
    phase = rng.uniform(0.0, 2 * np.pi, _N_WAVES)
    weight = rng.uniform(0.5, 1.0, _N_WAVES)
    return k, phase, weight / weight.sum()


def height(scenario: Scenario, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
    """Terrain height in metres at world (x, y); identically 0 when ``terrain.amplitude_m == 0``."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    amp = scenario.terrain.amplitude_m
    if amp == 0.0:
        return np.zeros(np.broadcast(x, y).shape)
    k, phase, weight = _waves(scenario)
    arg = x[..., None] * k[:, 0] + y[..., None] * k[:, 1] + phase
    return amp * np.sum(weight * np.sin(arg), axis=-1)


def heightfield_grid(scenario: Scenario, cell_m: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Heights on a regular grid covering the bounds plus a border: (xs, ys, heights[ny, nx])."""
    xmin, ymin, xmax, ymax = scenario.bounds
    border = 20.0
    nx = int(np.ceil((xmax - xmin + 2 * border) / cell_m)) + 1
    ny = int(np.ceil((ymax - ymin + 2 * border) / cell_m)) + 1
    xs = np.linspace(xmin - border, xmax + border, nx)
    ys = np.linspace(ymin - border, ymax + border, ny)
    gx, gy = np.meshgrid(xs, ys)
    return xs, ys, height(scenario, gx, gy)
