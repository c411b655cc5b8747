# Example 2 of the paper with `arrival: synchronous`: each vehicle keeps its commanded
# LOS, and all three choose their speeds to intercept together (guidance/arrival.py).
# The paper claims synchronous arrival (Theorem 3.2); its proof shows only that every
# range decreases (guidance-math §8). Ts = 0.1 s (our choice).
name: example2_synchronous
arrival: synchronous
sample_time: 0.1
max_time: 300
capture_radius: 0.5
vehicles:
  - name: v1
    position: [180, 280, 20]
    speed: 23
    guidance: {law: parallel, los_pitch: "pi/2.4", los_yaw: "pi/12"}
  - name: v2
    position: [-10, 560, 120]
    speed: 19.9
    guidance: {law: parallel, los_pitch: "pi/4", los_yaw: "pi/10"}
  - name: v3
    position: [100, 1400, 20]
    speed: 19.5
    guidance: {law: parallel, los_pitch: "pi/10", los_yaw: "pi/11"}
target:
  position: [272, 100, 802]
  speed: 11
  flight_path_angle: "pi/10 - k*pi/130 + (k*pi/180)**2 + (k*pi/100)**4"
  heading: "pi/20 + k*pi/110 + (k*pi/300)**2 + (k*pi/110)**3"
