# Example 1, Case 2 of the paper (Fig. 4): eq (15). Ts = 0.1 s (our choice; the paper
# gives none).
name: example1_case2
sample_time: 0.1
max_time: 300
capture_radius: 0.5
vehicles:
  - name: v1
    position: [10, 50, 20]
    speed: 20
    guidance:
      law: parallel
      case: 2
      los_pitch: "pi/3"
      los_yaw: "pi/12"
target:
  position: [272, 210, 302]
  speed: 12
  flight_path_angle: "pi/10 - k*pi/130 + (k*pi/180)**2 + (k*pi/100)**4"
  heading: "pi/20 + k*pi/110 + (k*pi/400)**2 + (k*pi/110)**3"
