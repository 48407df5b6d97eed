"""The description layer: what the world, the rover and the repository *are*, as plain data and pure maths.

Every other layer imports these modules instead of keeping its own copy. They import nothing of secnav outside
this package, and neither MuJoCo, trimesh, PIL nor the CLI (``tests/test_architecture.py`` enforces it):

- :mod:`~secnav.description.resources`: where the repository's scenes and assets lie;
- :mod:`~secnav.description.catalog`: the landmark classes, their order, heights and footprints;
- :mod:`~secnav.description.scenario`: the scenario schema and its validating YAML loader;
- :mod:`~secnav.description.rover_geometry`: the rover's chassis and the stereo rig's place on it;
- :mod:`~secnav.description.camera`: pinhole intrinsics and fields of view from ``fovy``, range bins;
- :mod:`~secnav.description.geometry`: angle wrapping and 2-D line of sight among blockers.
"""
