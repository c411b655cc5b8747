# A two-floor maze in a 60 m x 60 m x 24 m workspace. A floor slab z = 11..13 covers it
# all but one opening x = 44..54, y = 44..54 (10 m square). The lower floor (z = 0..11)
# has walls x = 16..18 (y = 0..44) and x = 32..34 (y = 16..60); the upper floor
# (z = 13..24) has walls x = 32..34 (y = 20..60) and x = 16..18 (y = 0..40); every wall
# runs from a face of the workspace. The vehicle starts on the lower floor at (6, 6, 5),
# right under the target, which circles on the upper floor (radius 4 m about (8, 12, 18)):
# the way is a snake through the lower floor, up through the opening, and a snake back.
name: maze_two_floor
frame: enu
sample_time: 0.05
max_time: 120
capture_radius: 1.0
vehicles:
  - name: chaser
    position: [6, 6, 5]
    speed: 8
    # it starts at speed: along the open corridor, not up into the slab 6 m above
    heading: "pi/2"
    flight_path_angle: 0
    radius: 0.5
    limits: {v_min: 0.5, v_max: 8, M1: 1.0, M2: 1.2}
    # a multicopter's response (the SITL harness's default airframe)
    dynamics: {time_constant: 0.3, max_accel: 8}
    guidance: {law: parallel}
target:
  position: [8, 8, 18]
  speed: 2
  flight_path_angle: "0"
  heading: "0.5*t"
obstacles:
  # the slab z = 11..13 except the opening x = 44..54, y = 44..54
  - box: {center: [30, 22, 12], size: [60, 44, 2]}   # y = 0..44
  - box: {center: [22, 52, 12], size: [44, 16, 2]}   # x = 0..44, y = 44..60
  - box: {center: [57, 52, 12], size: [6, 16, 2]}    # x = 54..60, y = 44..60
  - box: {center: [49, 57, 12], size: [10, 6, 2]}    # x = 44..54, y = 54..60
  # the lower floor
  - box: {center: [17, 22, 5.5], size: [2, 44, 11]}  # x = 16..18, y = 0..44
  - box: {center: [33, 38, 5.5], size: [2, 44, 11]}  # x = 32..34, y = 16..60
  # the upper floor
  - box: {center: [33, 40, 18.5], size: [2, 40, 11]} # x = 32..34, y = 20..60
  - box: {center: [17, 20, 18.5], size: [2, 40, 11]} # x = 16..18, y = 0..40
map:
  resolution: 1.0
  bounds: [[0, 0, 0], [60, 60, 24]]
  safety_margin: 1.0
  detection_range: 30
# the mapped volume and 1 m more (less than R): going round a wall's end or over its
# top outside the map (where the map is blank) ends the run with a hold
geofence:
  bounds: [[-1, -1, -1], [61, 61, 25]]
  action: hold
