# Example 1, Case 4 of the paper (Fig. 6): eq (17) with v_V < 0 (physical speed
# 20.1 m/s). Ts = 0.1 s (our choice).
name: example1_case4
sample_time: 0.1
max_time: 300
capture_radius: 0.5
vehicles:
  - name: v1
    position: [71, 60, 8]
    speed: -20.1
    guidance:
      law: parallel
      case: 4
      los_pitch: "pi/2.2"
      los_yaw: "pi/13"
target:
  position: [420, 680, 483]
  speed: 15
  flight_path_angle: "pi/4 + k*pi/210 + (k*pi/60)**2 - (k*pi/235)**3"
  heading: "-pi/7 + k*pi/200 - (k*pi/100)**3"
