"""The paper's battlefield, generated from a seed.

Sapkota & Madria ("Trajectory Dataset") set up a 200 x 200 battlefield, mapped their 34 landmarks
onto it, clustered them, and generated ground-truth trajectories that pass through the centroids of
successive landmark clusters ("from Cluster 6 to Cluster 10", stepwise); the safe path is that
trajectory with a navigable margin on both sides. Everything else (where the clusters are, how many
landmarks each holds, which cluster sequences, the margin, the segment length, hazards, obstacles,
the rover's limits) the paper leaves open: every such choice is a field of
:class:`BattlefieldParams`, with the reason for its value.

The generator is pure and deterministic: all randomness comes from one
``numpy.random.default_rng(params.seed)`` and nothing is read from disk, so the same parameters give
the same scenario and ``secnav battlefield`` rewrites ``sim/scenes/battlefield.yaml`` byte for byte.

Stages (a stage that fails drops the attempt, and the next attempt starts from a new tour, up to
``max_attempts``; the generator carries on with the same random stream), one module each:

1. :mod:`~secnav.battlefield.tour`: cluster 1's centroid near the south-west corner, then a
   self-avoiding random walk of legs of ``leg_length_m`` turning at most ``max_turn_deg``
   (depth-first with backtracking), the centroids at least ``cluster_min_spacing_m`` apart and spread
   over the four quarters of the map; the clusters are numbered along it;
2. :mod:`~secnav.battlefield.paths`: each path class is a list of (first, last) cluster numbers; a
   path follows the tour from its first to its last cluster through the centroids in between, corners
   rounded by Chaikin corner cutting. All paths go the same way along the tour, so every leg is driven
   in one direction and the landmarks can be placed to be seen from it;
3. :mod:`~secnav.battlefield.landmarks`: 3-4 per cluster, each in a ring around its centroid, nearer
   to it than to any other centroid and off every corridor. A greedy maximum-coverage placement, then
   one-at-a-time moves (hill climbing that also drifts along plateaus), until the visibility guarantee
   (:mod:`~secnav.battlefield.visibility`) holds: from every point every ``visibility_step_m`` along
   every path, at least ``min_visible`` landmarks in range with a clear 2-D sight line, and at least
   ``min_visible`` of them inside the camera's horizontal field of view looking along the path;
4. :mod:`~secnav.battlefield.classes`: a backtracking colouring, unique within a cluster, two
   landmarks of one class at least ``same_class_min_separation_m`` apart, every class used
   ``class_uses`` times;
5. :mod:`~secnav.battlefield.hazards_and_obstacles`: hazards and obstacles off the corridors (some
   close to their edges); an obstacle is only kept if the visibility guarantee still holds with it.

:mod:`~secnav.battlefield.generator` runs them and assembles the scenario;
:mod:`~secnav.battlefield.yaml_writer` writes it as commented YAML.

The in-view half of the guarantee is tight: 34 landmarks, a 60 m range and a 75 deg field of view
leave about two landmarks per view cone on average, so the placement has to line them up along the
paths. About one layout in four meets it within ``max_repairs`` moves (the first attempts of seeds
0-26: 7 of 26); the others end 2-25 sample points short (of ~1300), each still seeing 2 landmarks in
view and 4 or more in range, most within 12 m of a centroid where a path starts, ends or turns. So
a seed takes a few attempts of ~3-8 s each (30 attempts all failing is a ~1e-4 event); the default
seed succeeds at its first.

:class:`BattlefieldError` is raised for parameters no layout can meet, and when no map meets all
guarantees within the caps.
"""

from secnav.battlefield.generator import GenerationResult, generate, generate_with_stats, same_class_separation
from secnav.battlefield.params import GENERATOR_MODULE, BattlefieldError, BattlefieldParams, params_of
from secnav.battlefield.polylines import chaikin, resample
from secnav.battlefield.visibility import visibility_report
from secnav.battlefield.yaml_writer import REGENERATE_COMMAND, to_yaml, write

__all__ = [
    "GENERATOR_MODULE",
    "REGENERATE_COMMAND",
    "BattlefieldError",
    "BattlefieldParams",
    "GenerationResult",
    "chaikin",
    "generate",
    "generate_with_stats",
    "params_of",
    "resample",
    "same_class_separation",
    "to_yaml",
    "visibility_report",
    "write",
]
