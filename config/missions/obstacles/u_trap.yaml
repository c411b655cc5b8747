# A U-shaped trap facing the vehicle: a pocket of box walls 2 m thick (back wall
# x = 100..102, side walls y = +-15..17, roof z = 30..32; the ground is its floor) whose
# mouth x = 60 opens toward the vehicle, centred on the line of sight. Its inside is 40 m
# deep, deeper than map.detection_range (30 m), 30 m wide and 30 m high; the target
# circles behind the back wall (radius 10 m about (140, 10, 15)). The way out is around
# a side wall or over the roof.
name: u_trap
frame: enu
sample_time: 0.05
max_time: 90
capture_radius: 1.0
vehicles:
  - name: chaser
    position: [0, 0, 15]
    speed: 12
    radius: 0.5
    limits: {v_min: 0.5, v_max: 12, M1: 1.0, M2: 1.2}
    # a multicopter's response (the SITL harness's default airframe)
    dynamics: {time_constant: 0.3, max_accel: 8}
    guidance: {law: parallel}
target:
  position: [140, 0, 15]
  speed: 3
  flight_path_angle: "0"
  heading: "0.3*t"
obstacles:
  - box: {center: [101, 0, 16], size: [2, 34, 32]}   # back wall x = 100..102
  - box: {center: [81, 16, 16], size: [42, 2, 32]}   # side y = 15..17
  - box: {center: [81, -16, 16], size: [42, 2, 32]}  # side y = -17..-15
  - box: {center: [81, 0, 31], size: [42, 34, 2]}    # roof z = 30..32
map:
  resolution: 1.0
  bounds: [[-10, -32, 0], [160, 32, 44]]
  safety_margin: 1.0
  detection_range: 30
# the mapped volume and 1 m more (less than R): going round a wall's end or over its
# top outside the map (where the map is blank) ends the run with a hold
geofence:
  bounds: [[-11, -33, -1], [161, 33, 45]]
  action: hold
