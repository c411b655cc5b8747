# The demo engagement with a noisy target sensor: 2 m position noise (1-sigma per
# axis) at 20 Hz, no velocity measurement; guidance flies on the IMM tracker.
# The demo engagement: a quadrotor-sized pursuer against a weaving, climbing target.
# Short (about half a minute) and easy to see in the plot. Rate limits are those of a
# nimble multirotor; the first-order velocity lag is left at 0 here (the SITL harness
# flies its own response).
name: demo_noisy
frame: enu
sample_time: 0.05
max_time: 90
capture_radius: 1.0
vehicles:
  - name: chaser
    position: [0, 0, 30]
    speed: 14
    limits:
      v_min: 0.5
      v_max: 14
      M1: 1.0
      M2: 1.2
    guidance:
      law: parallel
      N: 3
target:
  position: [240, 220, 60]
  speed: 8
  flight_path_angle: "0.15*sin(0.3*t)"
  heading: "-0.6 + 0.8*sin(0.25*t)"
  measurement:
    rate_hz: 20
    position_sigma: 2.0
    seed: 1
