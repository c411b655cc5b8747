# Example 1, Case 3 of the paper (Fig. 5): eq (16) with v_V < 0, which Table 1 means
# algebraically: the physical speed is |v_V| = 61.3 m/s. Ts = 0.1 s (our choice).
name: example1_case3
sample_time: 0.1
max_time: 300
capture_radius: 0.5
vehicles:
  - name: v1
    position: [11, 30, 20]
    speed: -61.3
    guidance:
      law: parallel
      case: 3
      los_pitch: "pi/1.6"
      los_yaw: "-pi/1.2"
target:
  position: [3000, 2880, 2080]
  speed: 33
  flight_path_angle: "-pi/3 + k*pi/130 - (pi*k/170)**2"
  heading: "-pi/7 - k*pi/150 - (k*pi/110)**3"
