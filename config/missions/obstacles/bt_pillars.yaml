# The world comes from an OctoMap file (config/maps/pillars.bt, written by
# config/maps/make_maps.py): five square pillars and a low bridge across the approach.
name: bt_pillars
frame: enu
sample_time: 0.05
max_time: 90
capture_radius: 1.0
vehicles:
  - name: chaser
    position: [0, 5, 22]
    speed: 10
    radius: 0.5
    limits: {v_min: 0.5, v_max: 10, M1: 1.2, M2: 1.2}
    guidance: {law: parallel}
target:
  position: [150, 10, 22]
  speed: 4
  flight_path_angle: "0"
  heading: "0.3*sin(0.2*t)"
map:
  file: ../../maps/pillars.bt
  resolution: 1.0
  bounds: [[-20, -70, 0], [200, 70, 70]]
  safety_margin: 1.0
  detection_range: 30
