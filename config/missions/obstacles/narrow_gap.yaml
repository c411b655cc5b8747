# A narrow gap off the line of sight. A wall x = 60..62 fills the workspace (y = -40..40,
# z = 0..40, ground to top) except one slot y = 10..16 from ground to top: 6 m = two
# vehicle diameters (2 m) + two margins (2 m) + two cells (2 m). At resolution 1 m the
# cells touching the wall are occupied, so four free cells stay, a 1 m channel for the
# vehicle's centre (R = 0.5 + 1 = 1.5 m). The straight path (y = 0) is blocked; the
# target circles behind the wall (radius 15 m about (110, 15, 20)).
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
  heading: "0.2*t"
obstacles:
  # the wall x = 60..62 except the slot y = 10..16
  - box: {center: [61, -15, 20], size: [2, 50, 40]}
  - box: {center: [61, 28, 20], size: [2, 24, 40]}
map:
  resolution: 1.0
  bounds: [[-20, -40, 0], [140, 40, 40]]
  safety_margin: 1.0
  detection_range: 30
