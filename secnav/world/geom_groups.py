"""What each of MuJoCo's six geom groups means in a secnav world.

MuJoCo draws a geom only when its group is enabled in the ``MjvOption`` used to build the scene, and the
default option enables groups 0, 1 and 2. Groups 3 to 5 are therefore invisible to every camera unless a
renderer asks for them, which is what :class:`~secnav.world.stereo_rig.StereoRig` uses them for.
"""

from __future__ import annotations

DEFAULT = 0
"""Terrain, the rover's body and anything else built without a group."""

STATIC = 1
"""Landmarks and obstacles: fixed geoms that StereoRig may leave out of a view they cannot appear in."""

HAZARD = 2
"""Hazard zones: drawn, never collided with."""

COLLISION_ONLY = 3
"""The rover's wheel contact spheres: they collide with the ground but are never drawn."""

ISOLATED = 4
"""Drawn alone by an isolation pass (the dataset labeller's unoccluded silhouettes); free in a built model."""

CULLED = 5
"""Left out of the scene for one render (outside the view); free in a built model."""

RENDERER_ONLY: tuple[int, ...] = (ISOLATED, CULLED)
"""Groups only the renderer assigns, for the length of one scene update: no built geom may use them."""
