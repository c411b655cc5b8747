# A wall across the whole approach with one 20 m gap beside the line of sight: the
# guard must slide along the wall into the gap (x = 60..62, gap y = 14..34).
name: wall_gap
frame: enu
sample_time: 0.05
max_time: 120
capture_radius: 1.0
vehicles:
  - name: chaser
    position: [0, 0, 30]
    speed: 12
    radius: 0.5
    limits: {v_min: 0.5, v_max: 12, M1: 1.0, M2: 1.2}
    # a multicopter's response (the SITL harness's default airframe), stated so that
    # the simulator, the harness and the companion's guard all know it
    dynamics: {time_constant: 0.3, max_accel: 8}
    guidance: {law: parallel}
target:
  position: [200, 10, 30]
  speed: 5
  flight_path_angle: "0"
  heading: "0.1*sin(0.2*t)"
obstacles:
  # the wall x = 60..62, y = -100..100, z = 0..80, except the gap y = 14..34
  - box: {center: [61, -43, 40], size: [2, 114, 80]}
  - box: {center: [61, 67, 40], size: [2, 66, 80]}
map:
  resolution: 1.0
  bounds: [[-20, -110, 0], [260, 110, 90]]
  safety_margin: 1.0
  detection_range: 30
