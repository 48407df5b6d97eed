# Sharp corners, hand-written: safe paths as a person would draw them, straight edges meeting at vertices with
# no rounding (the battlefield's generated paths are Chaikin-rounded, at most 13 degrees per vertex). Three
# paths in three areas: c90, 90-degree corners both ways; hairpin, a 135-degree turn; narrow, a 0.6 m-margin
# corridor zig-zagging through four 90-degree corners between bollards. Each area has one landmark of each
# class, and two landmarks of a class are >= 121 m apart (twice the detection range, as LanBLoc's
# identification assumes), so identity is never ambiguous. Flat ground. Frame: x east, y north, metres,
# angles in rad counter-clockwise from +x. Guidance tracks these corners (docs/navigation.md, "Corners").
name: corners
seed: 5
bounds: [0, 0, 275, 250]
landmarks:
  # c90 area: three landmarks ahead of each leg, two in the corners
  - {id: c90-silo, class: silo, position: [64.0, 5.0]}
  - {id: c90-tower, class: tower, position: [66.0, 15.0]}
  - {id: c90-chimney, class: chimney, position: [72.0, 9.0]}
  - {id: c90-lighthouse, class: lighthouse, position: [43.0, 52.0]}
  - {id: c90-radar, class: radar, position: [56.0, 55.0]}
  - {id: c90-windmill, class: windmill, position: [50.0, 62.0]}
  - {id: c90-monument, class: monument, position: [94.0, 35.0]}
  - {id: c90-water_tower, class: water_tower, position: [96.0, 46.0]}
  - {id: c90-mast, class: mast, position: [104.0, 40.0]}
  - {id: c90-bunker, class: bunker, position: [35.0, 25.0]}
  - {id: c90-tank, class: tank, position: [65.0, 25.0]}
  - {id: c90-hangar, class: hangar, position: [80.0, 55.0]}
  # hairpin area, 190 m north of c90
  - {id: hairpin-lighthouse, class: lighthouse, position: [68.0, 194.0]}
  - {id: hairpin-mast, class: mast, position: [70.0, 206.0]}
  - {id: hairpin-water_tower, class: water_tower, position: [76.0, 200.0]}
  - {id: hairpin-silo, class: silo, position: [29.5, 235.3]}
  - {id: hairpin-tower, class: tower, position: [19.7, 225.5]}
  - {id: hairpin-windmill, class: windmill, position: [17.5, 237.5]}
  - {id: hairpin-chimney, class: chimney, position: [60.0, 220.0]}
  - {id: hairpin-monument, class: monument, position: [34.0, 242.0]}
  - {id: hairpin-radar, class: radar, position: [10.0, 215.0]}
  - {id: hairpin-tank, class: tank, position: [40.0, 188.0]}
  - {id: hairpin-bunker, class: bunker, position: [70.0, 216.0]}
  - {id: hairpin-hangar, class: hangar, position: [6.0, 230.0]}
  # narrow area, 190 m east of c90; the mast stands in the U between the corners
  - {id: narrow-mast, class: mast, position: [232.5, 33.0]}
  - {id: narrow-water_tower, class: water_tower, position: [266.0, 24.0]}
  - {id: narrow-lighthouse, class: lighthouse, position: [267.0, 36.0]}
  - {id: narrow-windmill, class: windmill, position: [272.0, 30.0]}
  - {id: narrow-tower, class: tower, position: [220.0, 54.0]}
  - {id: narrow-monument, class: monument, position: [230.0, 56.0]}
  - {id: narrow-chimney, class: chimney, position: [225.0, 62.0]}
  - {id: narrow-radar, class: radar, position: [250.0, 48.0]}
  - {id: narrow-tank, class: tank, position: [252.0, 38.0]}
  - {id: narrow-silo, class: silo, position: [234.0, 15.0]}
  - {id: narrow-hangar, class: hangar, position: [246.0, 16.0]}
  - {id: narrow-bunker, class: bunker, position: [240.0, 8.0]}
hazards:
  - id: H1
    kind: crater
    circle: {center: [63.0, 28.0], radius: 3.0}  # in the inner angle of c90's second corner
  - id: H2
    kind: minefield
    polygon: [[42.0, 203.5], [46.0, 204.0], [44.0, 206.5]]  # in the hairpin's inner angle
obstacles:
  # bollards 1.3 m either side of the narrow corridor's reference (margin 0.6 m): low and thin
  - {id: B1, shape: cylinder, position: [217.5, 31.3], size: [0.3, 0.9]}
  - {id: B2, shape: cylinder, position: [217.5, 28.7], size: [0.3, 0.9]}
  - {id: B3, shape: cylinder, position: [232.5, 43.3], size: [0.3, 0.9]}
  - {id: B4, shape: cylinder, position: [232.5, 40.7], size: [0.3, 0.9]}
  - {id: B5, shape: cylinder, position: [247.5, 31.3], size: [0.3, 0.9]}
  - {id: B6, shape: cylinder, position: [247.5, 28.7], size: [0.3, 0.9]}
safe_paths:
  - id: c90
    path_class: 1
    points: [[20.0, 10.0], [50.0, 10.0], [50.0, 40.0], [80.0, 40.0]]  # east, left 90 (north), right 90 (east)
    margin_m: 2.0
    segment_length_m: 10.0
  - id: hairpin
    path_class: 2
    points: [[20.0, 200.0], [55.0, 200.0], [37.32, 217.68]]  # east, then a 135-degree left turn
    margin_m: 2.0
    segment_length_m: 10.0
  - id: narrow
    path_class: 3
    points: [[210.0, 30.0], [225.0, 30.0], [225.0, 42.0], [240.0, 42.0], [240.0, 30.0], [255.0, 30.0]]
    margin_m: 0.6
    segment_length_m: 5.0
rover:
  start: [20.0, 10.0, 0.0]
  limits: {v_max: 1.5, a: 0.5, d: 1.0, m: 0.8}
camera:
  baseline_m: 0.30
  resolution: [640, 480]
  fovy_deg: 60.0
  rate_hz: 5.0
  mast_height_m: 1.5
  max_range_m: 60.0
timing:
  physics_dt: 0.002
  control_dt: 0.1
