# A forest: 60 trunks (z-axis cylinders, radius 0.6-1.5 m, 15-30 m tall) scattered
# over 160 m x 80 m (seeded, generated once), the target weaving low between them.
name: forest
frame: enu
sample_time: 0.05
max_time: 120
capture_radius: 1.0
vehicles:
  - name: chaser
    position: [-10, 0, 8]
    speed: 9
    radius: 0.4
    limits: {v_min: 0.3, v_max: 9, M1: 1.5, M2: 2.0}
    guidance: {law: parallel}
target:
  position: [120, 10, 8]
  speed: 3
  flight_path_angle: "0"
  heading: "pi/2 + 0.8*sin(0.3*t)"
obstacles:
  - cylinder: {center: [38.6, 11.2, 10.3], radius: 1.02, height: 20.6}
  - cylinder: {center: [66.8, 23.2, 8.8], radius: 1.41, height: 17.7}
  - cylinder: {center: [114.4, -16.1, 14.4], radius: 1.47, height: 28.8}
  - cylinder: {center: [111.7, 20.2, 13.7], radius: 1.06, height: 27.4}
  - cylinder: {center: [81.7, -12.9, 9.2], radius: 0.85, height: 18.4}
  - cylinder: {center: [94.1, -5.5, 7.6], radius: 1.20, height: 15.2}
  - cylinder: {center: [81.6, -10.8, 12.0], radius: 0.78, height: 23.9}
  - cylinder: {center: [79.7, -16.0, 14.1], radius: 0.79, height: 28.1}
  - cylinder: {center: [137.6, 8.5, 14.6], radius: 0.91, height: 29.2}
  - cylinder: {center: [100.1, -5.4, 9.9], radius: 1.41, height: 19.8}
  - cylinder: {center: [121.4, -14.9, 12.8], radius: 0.84, height: 25.5}
  - cylinder: {center: [46.5, -0.6, 8.9], radius: 1.12, height: 17.8}
  - cylinder: {center: [127.0, 3.9, 10.3], radius: 1.16, height: 20.6}
  - cylinder: {center: [77.2, -0.4, 12.6], radius: 1.02, height: 25.1}
  - cylinder: {center: [102.3, -6.7, 13.5], radius: 0.60, height: 26.9}
  - cylinder: {center: [93.1, -13.9, 8.2], radius: 1.05, height: 16.4}
  - cylinder: {center: [154.8, 39.2, 10.2], radius: 0.65, height: 20.4}
  - cylinder: {center: [126.8, -14.9, 10.6], radius: 1.11, height: 21.2}
  - cylinder: {center: [133.9, 36.7, 12.2], radius: 1.40, height: 24.3}
  - cylinder: {center: [35.6, 35.8, 9.7], radius: 0.62, height: 19.5}
  - cylinder: {center: [55.1, 13.7, 8.2], radius: 1.04, height: 16.4}
  - cylinder: {center: [12.1, 8.3, 12.0], radius: 1.04, height: 24.0}
  - cylinder: {center: [100.2, 31.2, 8.9], radius: 1.43, height: 17.8}
  - cylinder: {center: [160.7, 23.0, 12.4], radius: 1.18, height: 24.9}
  - cylinder: {center: [97.4, 33.4, 12.0], radius: 0.81, height: 24.0}
  - cylinder: {center: [140.3, -29.2, 10.5], radius: 1.15, height: 21.0}
  - cylinder: {center: [132.6, -34.6, 13.9], radius: 1.15, height: 27.9}
  - cylinder: {center: [110.5, -14.3, 10.0], radius: 1.19, height: 20.1}
  - cylinder: {center: [117.0, -29.7, 7.7], radius: 0.85, height: 15.5}
  - cylinder: {center: [23.4, 4.4, 11.4], radius: 0.81, height: 22.7}
  - cylinder: {center: [115.5, 30.5, 9.9], radius: 0.92, height: 19.8}
  - cylinder: {center: [60.2, -30.6, 13.6], radius: 1.20, height: 27.3}
  - cylinder: {center: [85.7, 4.7, 12.7], radius: 1.46, height: 25.5}
  - cylinder: {center: [129.2, 31.2, 12.4], radius: 0.79, height: 24.8}
  - cylinder: {center: [124.8, 27.4, 12.7], radius: 0.91, height: 25.3}
  - cylinder: {center: [106.7, -7.3, 10.1], radius: 0.69, height: 20.3}
  - cylinder: {center: [164.2, -22.7, 10.3], radius: 0.70, height: 20.5}
  - cylinder: {center: [26.2, -18.6, 9.9], radius: 1.42, height: 19.8}
  - cylinder: {center: [103.7, -20.9, 8.5], radius: 1.20, height: 16.9}
  - cylinder: {center: [136.4, -6.2, 13.2], radius: 0.77, height: 26.4}
  - cylinder: {center: [98.7, -4.9, 13.4], radius: 0.82, height: 26.7}
  - cylinder: {center: [68.4, -36.6, 7.7], radius: 1.47, height: 15.5}
  - cylinder: {center: [29.3, -2.7, 10.0], radius: 0.79, height: 20.0}
  - cylinder: {center: [100.8, 36.6, 8.1], radius: 1.44, height: 16.1}
  - cylinder: {center: [146.5, -26.6, 9.7], radius: 1.33, height: 19.4}
  - cylinder: {center: [124.9, 17.5, 14.8], radius: 1.37, height: 29.7}
  - cylinder: {center: [54.1, 10.3, 8.1], radius: 1.27, height: 16.2}
  - cylinder: {center: [116.1, -14.3, 11.6], radius: 0.75, height: 23.2}
  - cylinder: {center: [83.9, 6.2, 11.2], radius: 1.18, height: 22.5}
  - cylinder: {center: [154.8, -25.8, 10.2], radius: 0.86, height: 20.3}
  - cylinder: {center: [133.9, 12.2, 13.1], radius: 0.79, height: 26.2}
  - cylinder: {center: [133.4, 21.6, 9.1], radius: 0.67, height: 18.2}
  - cylinder: {center: [153.3, 30.4, 11.6], radius: 0.79, height: 23.3}
  - cylinder: {center: [52.0, -6.7, 9.6], radius: 0.62, height: 19.2}
  - cylinder: {center: [53.3, 33.5, 8.8], radius: 1.13, height: 17.7}
  - cylinder: {center: [78.4, -0.6, 11.5], radius: 1.17, height: 23.0}
  - cylinder: {center: [77.4, -15.1, 14.8], radius: 1.12, height: 29.6}
  - cylinder: {center: [98.5, 31.0, 9.0], radius: 0.61, height: 18.0}
  - cylinder: {center: [148.4, 5.6, 10.3], radius: 1.04, height: 20.5}
  - cylinder: {center: [57.2, 14.3, 10.8], radius: 0.93, height: 21.5}
map:
  resolution: 0.5
  bounds: [[-30, -60, 0], [200, 60, 40]]
  safety_margin: 0.6
  detection_range: 20
