# Three pursuers at different ranges, one steadily flying target, `arrival: synchronous`:
# alone they would intercept about 14 s apart; planning together (guidance/arrival.py)
# they arrive together. Over MAVLink: `parnav demo` starts one simulated vehicle per
# pursuer (system ids 1, 3, 4; the target is system 2) and one companion each, which
# hear each other's positions on their target links (sitl_harness/fleet.py).
name: three_synchronous
arrival: synchronous
sample_time: 0.05
max_time: 90
capture_radius: 1.0
vehicles:
  - name: near
    position: [0, 0, 30]
    speed: 14
    limits: {v_min: 0.5, v_max: 14, M1: 1.0, M2: 1.0}
  - name: mid
    position: [520, -80, 40]
    speed: 14
    limits: {v_min: 0.5, v_max: 14, M1: 1.0, M2: 1.0}
  - name: far
    position: [-160, 520, 50]
    speed: 13
    limits: {v_min: 0.5, v_max: 13, M1: 1.0, M2: 1.0}
target:
  position: [250, 150, 45]
  speed: 3
  heading: 1.0
link:
  setpoint_rate_hz: 20
