# A narrow gap off the line of sight. A wall x = 60..62 fills the workspace (y = -30..30,
# z = 0..36, ground to top) except one slot y = 10..16 from ground to top: 6 m = two
# vehicle diameters (2 m) + two margins (2 m) + two cells (2 m). At resolution 1 m the
# cells touching the wall are occupied, so four free cells stay, a 1 m channel for the
# vehicle's centre (R = 0.5 + 1 = 1.5 m). The straight path (y = 0) is blocked; the
# target circles behind the wall (radius 10 m about (110, 10, 20)).
name: narrow_gap
frame: enu
sample_time: 0.05
max_time: 60
capture_radius: 1.0
vehicles:
  - name: chaser
    position: [0, 0, 20]
    speed: 10
    radius: 0.5
    limits: {v_min: 0.5, v_max: 10, M1: 1.0, M2: 1.2}
    # a multicopter's response (the SITL harness's default airframe)
    dynamics: {time_constant: 0.3, max_accel: 8}
    guidance: {law: parallel}
target:
  position: [110, 0, 20]
  speed: 3
  flight_path_angle: "0"
  heading: "0.3*t"
obstacles:
  # the wall x = 60..62 except the slot y = 10..16
  - box: {center: [61, -10, 18], size: [2, 40, 36]}
  - box: {center: [61, 23, 18], size: [2, 14, 36]}
map:
  resolution: 1.0
  bounds: [[-10, -30, 0], [130, 30, 36]]
  safety_margin: 1.0
  detection_range: 30
# the mapped volume and 1 m more (less than R): going round a wall's end or over its
# top outside the map (where the map is blank) ends the run with a hold
geofence:
  bounds: [[-11, -31, -1], [131, 31, 37]]
  action: hold
