# Example 5 of the paper (Fig. 10): parallel navigation under uncertainty. The paper
# gives no noise level; we measure the target's position with 1 m (1-sigma, per axis)
# and its velocity with 0.5 m/s noise at 10 Hz, and guidance flies on the IMM
# tracker's estimate. xi_L = pi/3.9 and vartheta_L = pi/3.1 are the LOS angles the
# paper gives "in the absence of uncertainties". Ts = 0.1 s (our choice).
name: example5
sample_time: 0.1
max_time: 300
capture_radius: 0.5
vehicles:
  - name: v1
    position: [0, 0, 0]
    speed: 23.3
    guidance:
      law: parallel
      los_pitch: "pi/3.9"
      los_yaw: "pi/3.1"
target:
  position: [171, 191, 220]
  speed: 12.8
  flight_path_angle: "29*k*pi/90"
  heading: "14.5*k*pi"
  measurement:
    rate_hz: 10
    position_sigma: 1.0
    velocity_sigma: 0.5
    seed: 5
