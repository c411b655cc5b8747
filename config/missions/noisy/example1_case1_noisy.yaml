# Example 1, Case 1 with a noisy target sensor (0.5 m, 3 m/s at 10 Hz).
# Example 1, Case 1 of the paper (Fig. 3): parallel navigation by eq (14).
# The paper does not state its sample time; we use Ts = 0.1 s (guidance-math §8 gives
# results for Ts from 0.01 to 2 s: the target's angles are functions of the step index).
name: example1_case1_noisy
frame: enu
sample_time: 0.1
max_time: 300
capture_radius: 0.5
vehicles:
  - name: v1
    position: [10, 47, 28]
    speed: 8.58
    guidance:
      law: parallel
      case: 1
      los_pitch: "pi/3"
      los_yaw: "pi/9"
      N: 2.3
target:
  position: [141, 150, 169]
  speed: 6.49
  flight_path_angle: "pi/3 - k*pi/60 + (k*pi/120)**2"
  heading: "-pi/7 + k*pi/110 - k*pi/78"
  measurement:
    rate_hz: 10
    position_sigma: 0.5
    velocity_sigma: 3.0
    seed: 2
