# A small proving ground for quick tests and for trying the rover out: 80 m x 80 m, gentle hills,
# six landmark types around one straight-then-curving safe path. Hand-written; `secnav check` it.
name: proving_ground
seed: 11
bounds: [0, 0, 80, 80]
terrain:
  amplitude_m: 0.4       # gentle: the rover's casters keep contact, slopes stay under ~3 degrees
  wavelength_m: 40.0
  texture_repeat_m: 6.0
landmarks:
  - {id: L1, class: tower, position: [30.0, 10.0], yaw: 0.3}
  - {id: L2, class: silo, position: [45.0, 8.0], yaw: 0.0}
  - {id: L3, class: tank, position: [60.0, 24.0], yaw: 2.1}
  - {id: L4, class: lighthouse, position: [67.0, 52.0], yaw: 0.0}
  - {id: L5, class: bunker, position: [40.0, 52.0], yaw: -0.7}
  - {id: L6, class: radar, position: [70.0, 30.0], yaw: 1.2}
hazards:
  - id: H1
    kind: minefield
    polygon: [[22.0, 28.0], [30.0, 27.0], [33.0, 33.0], [27.0, 36.0], [24.0, 34.0]]
  - id: H2
    kind: fire
    circle: {center: [60.0, 10.0], radius: 4.0}
obstacles:
  - {id: O1, shape: box, position: [38.0, 30.0], size: [2.0, 1.2, 1.0], yaw: 0.4}
  - {id: O2, shape: cylinder, position: [48.0, 42.0], size: [0.8, 1.5]}
safe_paths:
  - id: pg-1
    path_class: 1
    points: [[10.0, 20.0], [25.0, 20.0], [38.0, 22.0], [48.0, 28.0], [55.0, 36.0], [58.0, 44.0]]
    margin_m: 4.0
    segment_length_m: 10.0
rover:
  start: [10.0, 20.0, 0.0]
  limits: {v_max: 1.5, a: 0.5, d: 1.0, m: 0.8}
camera:
  baseline_m: 0.30
  resolution: [320, 240]
  fovy_deg: 60.0
  rate_hz: 5.0
  mast_height_m: 1.5
  max_range_m: 60.0
timing:
  physics_dt: 0.002
  control_dt: 0.1
