# Example 5 of the paper (Fig. 10): parallel navigation under uncertainty. The paper
# gives no noise level; we measure the target's position with 1 m (1-sigma, per axis)
# and its velocity with 5 m/s noise at 10 Hz, and guidance flies on the IMM
# tracker's estimate. The target dithers (its heading turns 90 deg every step), so a
# precise velocity sensor reports that dither and every law slows down 3-5x (with
# 0.5 m/s: parallel 67.7 s, PPN 45.3 s); a loose one lets the tracker estimate the net
# motion, which is what guidance needs. xi_L = pi/3.9 and vartheta_L = pi/3.1 are the LOS angles the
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
    velocity_sigma: 5.0
    seed: 5
