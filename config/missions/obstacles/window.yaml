# A window above the line of sight. A wall x = 60..62 fills the workspace (y = -30..30,
# z = 0..40, ground to top) except one window y = -4..4, z = 24..32 (8 m square), 14 m
# above the line of sight (vehicle and target at z = 10): the vehicle must climb through
# it and come down again. The target circles behind the wall (radius 10 m about
# (110, 10, 10)).
name: window
frame: enu
sample_time: 0.05
max_time: 60
capture_radius: 1.0
vehicles:
  - name: chaser
    position: [0, 0, 10]
    speed: 10
    radius: 0.5
    limits: {v_min: 0.5, v_max: 10, M1: 1.0, M2: 1.2}
    # a multicopter's response (the SITL harness's default airframe)
    dynamics: {time_constant: 0.3, max_accel: 8}
    guidance: {law: parallel}
target:
  position: [110, 0, 10]
  speed: 3
  flight_path_angle: "0"
  heading: "0.3*t"
obstacles:
  # the wall x = 60..62 except the window y = -4..4, z = 24..32
  - box: {center: [61, 0, 12], size: [2, 60, 24]}    # below the window
  - box: {center: [61, 0, 36], size: [2, 60, 8]}     # above it
  - box: {center: [61, -17, 28], size: [2, 26, 8]}   # beside it, y = -30..-4
  - box: {center: [61, 17, 28], size: [2, 26, 8]}    # y = 4..30
map:
  resolution: 1.0
  bounds: [[-20, -30, 0], [140, 30, 40]]
  safety_margin: 1.0
  detection_range: 30
# the mapped volume and 1 m more (less than R): going round a wall's end or over its
# top outside the map (where the map is blank) ends the run with a hold
geofence:
  bounds: [[-21, -31, -1], [141, 31, 41]]
  action: hold
