# An urban canyon: a 3 x 3 grid of buildings 20 m square (x, y in 0..20, 36..56, 72..92)
# with 16 m streets between them, every building from the ground to the top of the
# workspace (40 m), so the only ways are the streets. The target flies north along the
# street x = 56..72 for 5 s, then turns left around the centre block for ever (a circle
# of radius 20 m about (46, 46, 15), through the streets and crossings), behind the
# buildings as the vehicle sees it: the line of sight from the start, up the street
# x = 20..36, is blocked at t = 0 and clear while the target crosses that street.
name: urban_canyon
frame: enu
sample_time: 0.05
max_time: 90
capture_radius: 1.0
vehicles:
  - name: chaser
    position: [28, -12, 15]
    speed: 10
    radius: 0.5
    limits: {v_min: 0.5, v_max: 10, M1: 1.0, M2: 1.2}
    # a multicopter's response (the SITL harness's default airframe)
    dynamics: {time_constant: 0.3, max_accel: 8}
    guidance: {law: parallel}
target:
  position: [66, 26, 15]
  speed: 4
  flight_path_angle: "0"
  heading: "pi/2 + 0.2*max(t - 5, 0)"
obstacles:
  - box: {center: [10, 10, 20], size: [20, 20, 40]}
  - box: {center: [46, 10, 20], size: [20, 20, 40]}
  - box: {center: [82, 10, 20], size: [20, 20, 40]}
  - box: {center: [10, 46, 20], size: [20, 20, 40]}
  - box: {center: [46, 46, 20], size: [20, 20, 40]}
  - box: {center: [82, 46, 20], size: [20, 20, 40]}
  - box: {center: [10, 82, 20], size: [20, 20, 40]}
  - box: {center: [46, 82, 20], size: [20, 20, 40]}
  - box: {center: [82, 82, 20], size: [20, 20, 40]}
map:
  resolution: 1.0
  bounds: [[-20, -20, 0], [112, 112, 40]]
  safety_margin: 1.0
  detection_range: 30
