# An urban canyon: a 3 x 3 grid of buildings 16 m square (x, y in 0..16, 28..44, 56..72)
# with 12 m streets between them, every building from the ground to the top of the
# workspace (20 m), so the only ways are the streets. The target flies north up the
# street x = 44..56 for 5 s, then turns left around the centre block for ever (a circle
# of radius 15.5 m about (36, 36, 10), through the streets and crossings), behind the
# buildings as the vehicle sees it: the line of sight from the start, up the street
# x = 16..28, is blocked at t = 0 and clear while the target crosses that street.
name: urban_canyon
frame: enu
sample_time: 0.05
max_time: 90
capture_radius: 1.0
vehicles:
  - name: chaser
    position: [22, -6, 10]
    speed: 10
    # it starts at speed: up its street, not into the corner of the block ahead
    heading: "pi/2"
    flight_path_angle: 0
    radius: 0.5
    limits: {v_min: 0.5, v_max: 10, M1: 1.0, M2: 1.2}
    # a multicopter's response (the SITL harness's default airframe)
    dynamics: {time_constant: 0.3, max_accel: 8}
    guidance: {law: parallel}
target:
  position: [51.5, 20.5, 10]
  speed: 3.1
  flight_path_angle: "0"
  heading: "pi/2 + 0.2*max(t - 5, 0)"
obstacles:
  - box: {center: [8, 8, 10], size: [16, 16, 20]}
  - box: {center: [36, 8, 10], size: [16, 16, 20]}
  - box: {center: [64, 8, 10], size: [16, 16, 20]}
  - box: {center: [8, 36, 10], size: [16, 16, 20]}
  - box: {center: [36, 36, 10], size: [16, 16, 20]}
  - box: {center: [64, 36, 10], size: [16, 16, 20]}
  - box: {center: [8, 64, 10], size: [16, 16, 20]}
  - box: {center: [36, 64, 10], size: [16, 16, 20]}
  - box: {center: [64, 64, 10], size: [16, 16, 20]}
map:
  resolution: 1.0
  bounds: [[-10, -10, 0], [82, 82, 20]]
  safety_margin: 1.0
  detection_range: 30
# the mapped volume and 1 m more (less than R): going round a wall's end or over its
# top outside the map (where the map is blank) ends the run with a hold
geofence:
  bounds: [[-11, -11, -1], [83, 83, 21]]
  action: hold
