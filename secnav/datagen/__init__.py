"""Rendered, auto-labelled YOLO dataset of the scenario's landmarks (``secnav dataset``).

Left-camera views of a scenario's world are rendered from the rover's mast and every landmark is labelled
from MuJoCo's segmentation render, occlusion included. The output is the standard Ultralytics layout::

    out/images/{train,val,test}/<split>_<index>.jpg   JPEG, quality 92 (Ultralytics reads .jpg)
    out/labels/{train,val,test}/<split>_<index>.txt   one ``cls cx cy w h`` line per box, normalised,
                                                      6 decimals; an empty file for no box
    out/data.yaml     path (absolute), train/val/test (relative to path), nc, names (class order)
    out/manifest.json seed, scenario, resolution, counts per split and class, skipped boxes by
                      reason, thresholds, randomisation ranges, generator version, timing
    out/poses.csv     per image: rover pose, camera position, lighting and image effects
    out/boxes.csv     per candidate box: landmark id, pixel box, visible / silhouette pixels,
                      range, and ``kept`` or the reason it was skipped

The modules, in the order an image passes through them:

- :mod:`~secnav.datagen.poses`: where the rover stands (:class:`PoseSampler`);
- :mod:`~secnav.datagen.appearance`: lighting bands per split, :class:`Appearance`, image effects, JPEG;
- :mod:`~secnav.datagen.scene_lighting`: an appearance applied to the MuJoCo model;
- :mod:`~secnav.datagen.extents` and :mod:`~secnav.datagen.labeller`: render through
  :class:`~secnav.world.stereo_rig.StereoRig` and label (:class:`Labeller`, skip reasons);
- :mod:`~secnav.datagen.records` and :mod:`~secnav.datagen.dataset`: the CSVs, manifest and folder
  (:func:`generate_dataset`).
"""

from secnav.datagen.appearance import (
    JPEG_QUALITY,
    LIGHTING_BANDS,
    SHARED_RANGES,
    SPLIT_LIGHTING,
    Appearance,
    apply_effects,
    colour_temperature_rgb,
    encode_jpeg,
    in_band,
    sample_appearance,
)
from secnav.datagen.dataset import LABEL_RANGE_FACTOR, DatasetSummary, generate_dataset
from secnav.datagen.labeller import SKIP_REASONS, Box, Labeller, Thresholds, View
from secnav.datagen.poses import POSE_MIX, POSE_MODES, PoseSampler, ViewPose, view_qpos
from secnav.datagen.records import DEFAULT_SPLIT, GENERATOR_VERSION, SPLITS, split_counts

__all__ = [
    "DEFAULT_SPLIT",
    "GENERATOR_VERSION",
    "JPEG_QUALITY",
    "LABEL_RANGE_FACTOR",
    "LIGHTING_BANDS",
    "POSE_MIX",
    "POSE_MODES",
    "SHARED_RANGES",
    "SKIP_REASONS",
    "SPLITS",
    "SPLIT_LIGHTING",
    "Appearance",
    "Box",
    "DatasetSummary",
    "Labeller",
    "PoseSampler",
    "Thresholds",
    "View",
    "ViewPose",
    "apply_effects",
    "colour_temperature_rgb",
    "encode_jpeg",
    "generate_dataset",
    "in_band",
    "sample_appearance",
    "split_counts",
    "view_qpos",
]
