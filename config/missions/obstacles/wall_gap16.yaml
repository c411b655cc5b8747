# The failure issue 15 was filed on: a wall x = 80..82 fills the workspace (y = -40..40,
# z = 0..50, ground to top) except a 16 m slot y = 2..18 just beside the line of sight
# (y = 0), with R = 0.5 + 1 m, detection range 40 m, the vehicle at 20 m/s and the target
# at 5 m/s behind the wall (a circle of radius 12.5 m about (160, 12.5, 30)). The reactive
# guard alone reaches the wall and dithers against it until max_time.
name: wall_gap16
frame: enu
sample_time: 0.05
max_time: 60
capture_radius: 1.0
vehicles:
  - name: chaser
    position: [0, 0, 30]
    speed: 20
    radius: 0.5
    limits: {v_min: 0.5, v_max: 20, M1: 1.0, M2: 1.2}
    # a multicopter's response (the SITL harness's default airframe)
    dynamics: {time_constant: 0.3, max_accel: 8}
    guidance: {law: parallel}
target:
  position: [160, 0, 30]
  speed: 5
  flight_path_angle: "0"
  heading: "0.4*t"
obstacles:
  # the wall x = 80..82 except the slot y = 2..18
  - box: {center: [81, -19, 25], size: [2, 42, 50]}
  - box: {center: [81, 29, 25], size: [2, 22, 50]}
map:
  resolution: 1.0
  bounds: [[-10, -40, 0], [190, 40, 50]]
  safety_margin: 1.0
  detection_range: 40
# the mapped volume and 1 m more (less than R): going round a wall's end or over its
# top outside the map (where the map is blank) ends the run with a hold
geofence:
  bounds: [[-11, -41, -1], [191, 41, 51]]
  action: hold
