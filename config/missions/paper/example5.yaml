# Example 5 of the paper (Fig. 10), here without measurement noise; the noisy variant
# comes with the target tracker. xi_L = pi/3.9 and vartheta_L = pi/3.1 are the LOS
# angles the paper gives "in the absence of uncertainties". Ts = 0.1 s (our choice).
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
