# Example 3 of the paper (Fig. 8): parallel navigation against PPN with N = 2.3.
# The published 42 s (parallel) / 50 s (PPN) cannot be reproduced: modulo 2 pi the
# target's angles are 6-periodic and its six unit directions sum to zero, so it hovers
# (guidance-math §8). Ts = 0.1 s (our choice).
name: example3
sample_time: 0.1
max_time: 300
capture_radius: 0.5
vehicles:
  - name: v1
    position: [30, 10, 40]
    speed: 40
    guidance:
      law: parallel
      los_pitch: "pi/3"
      los_yaw: "pi/10"
      N: 2.3
target:
  position: [210, -10, 490]
  speed: 29
  flight_path_angle: "-25*k*pi/3"
  heading: "50*k*pi/3"
