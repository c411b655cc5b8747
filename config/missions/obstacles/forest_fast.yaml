# A dense forest at speed: 150 trunks (z-axis cylinders from the ground to the top of the
# workspace, 10 m, radius 0.3-0.6 m) over x = 15..195, y = -40..40, centres at least 8 m
# apart, so the way is through the trunks, never over them (the geofence). Positions:
# sitl_harness.worlds.forest_trunks(15, 150, (15, -40), (195, 40), 8.0, (0.3, 0.6), 10.0,
# keep_out=<the vehicle's initial run and the target's path>,
# keep_out_m=worlds.CLEARANCE_M), written out. The vehicle flies at 15 m/s from
# (0, 0, 5); the target circles in a glade at the far side (radius 10 m about
# (175, 10, 5), 2 m/s), seen through the trunks. The planner's finest cell is 0.5 m:
# the channels between trunks are wider than 1 m, and at 0.25 m its free space took
# 8 s to build here (38,000 cells) against 0.9 s (9,000).
name: forest_fast
frame: enu
sample_time: 0.05
max_time: 45
capture_radius: 1.0
vehicles:
  - name: chaser
    position: [0, 0, 5]
    speed: 15
    radius: 0.5
    limits: {v_min: 0.5, v_max: 15, M1: 1.0, M2: 1.5}
    # a multicopter's response (the SITL harness's default airframe)
    dynamics: {time_constant: 0.3, max_accel: 8}
    guidance: {law: parallel}
target:
  position: [175, 0, 5]
  speed: 2
  flight_path_angle: "0"
  heading: "0.2*t"
obstacles:
  - cylinder: {center: [139.7, 25.3, 5], radius: 0.40, height: 10}
  - cylinder: {center: [23.1, 5.7, 5], radius: 0.34, height: 10}
  - cylinder: {center: [144.4, -12.4, 5], radius: 0.44, height: 10}
  - cylinder: {center: [190.7, 22.5, 5], radius: 0.55, height: 10}
  - cylinder: {center: [114.9, 35.3, 5], radius: 0.31, height: 10}
  - cylinder: {center: [175.1, -8.8, 5], radius: 0.37, height: 10}
  - cylinder: {center: [152.6, 22.7, 5], radius: 0.41, height: 10}
  - cylinder: {center: [120.8, -20.1, 5], radius: 0.54, height: 10}
  - cylinder: {center: [61.5, 13.8, 5], radius: 0.32, height: 10}
  - cylinder: {center: [59.4, -11.4, 5], radius: 0.35, height: 10}
  - cylinder: {center: [61.9, -23.9, 5], radius: 0.31, height: 10}
  - cylinder: {center: [76.7, -2.5, 5], radius: 0.43, height: 10}
  - cylinder: {center: [176.9, -32.9, 5], radius: 0.49, height: 10}
  - cylinder: {center: [77.8, -37.9, 5], radius: 0.53, height: 10}
  - cylinder: {center: [91.0, 38.1, 5], radius: 0.53, height: 10}
  - cylinder: {center: [161.5, 39.8, 5], radius: 0.44, height: 10}
  - cylinder: {center: [51.1, -19.3, 5], radius: 0.41, height: 10}
  - cylinder: {center: [27.9, 15.4, 5], radius: 0.32, height: 10}
  - cylinder: {center: [97.3, -17.4, 5], radius: 0.49, height: 10}
  - cylinder: {center: [169.3, -38.1, 5], radius: 0.44, height: 10}
  - cylinder: {center: [126.0, -2.0, 5], radius: 0.50, height: 10}
  - cylinder: {center: [51.9, 34.8, 5], radius: 0.60, height: 10}
  - cylinder: {center: [65.8, 4.6, 5], radius: 0.45, height: 10}
  - cylinder: {center: [52.7, 13.8, 5], radius: 0.52, height: 10}
  - cylinder: {center: [97.6, 18.0, 5], radius: 0.52, height: 10}
  - cylinder: {center: [18.5, -23.2, 5], radius: 0.56, height: 10}
  - cylinder: {center: [126.8, 9.4, 5], radius: 0.58, height: 10}
  - cylinder: {center: [108.5, -12.9, 5], radius: 0.60, height: 10}
  - cylinder: {center: [67.9, 22.5, 5], radius: 0.45, height: 10}
  - cylinder: {center: [117.1, -38.0, 5], radius: 0.54, height: 10}
  - cylinder: {center: [177.4, 14.8, 5], radius: 0.35, height: 10}
  - cylinder: {center: [50.8, -9.8, 5], radius: 0.35, height: 10}
  - cylinder: {center: [185.6, -4.6, 5], radius: 0.51, height: 10}
  - cylinder: {center: [44.1, 5.9, 5], radius: 0.33, height: 10}
  - cylinder: {center: [160.9, 1.5, 5], radius: 0.45, height: 10}
  - cylinder: {center: [41.6, 34.2, 5], radius: 0.40, height: 10}
  - cylinder: {center: [188.0, -26.8, 5], radius: 0.40, height: 10}
  - cylinder: {center: [27.3, -4.8, 5], radius: 0.46, height: 10}
  - cylinder: {center: [110.3, 4.7, 5], radius: 0.42, height: 10}
  - cylinder: {center: [56.1, 2.8, 5], radius: 0.46, height: 10}
  - cylinder: {center: [101.2, 2.0, 5], radius: 0.54, height: 10}
  - cylinder: {center: [157.3, 30.1, 5], radius: 0.41, height: 10}
  - cylinder: {center: [136.2, 9.4, 5], radius: 0.37, height: 10}
  - cylinder: {center: [121.3, 25.1, 5], radius: 0.44, height: 10}
  - cylinder: {center: [165.6, 32.7, 5], radius: 0.35, height: 10}
  - cylinder: {center: [160.1, 14.0, 5], radius: 0.36, height: 10}
  - cylinder: {center: [74.5, -11.5, 5], radius: 0.59, height: 10}
  - cylinder: {center: [127.5, 34.4, 5], radius: 0.40, height: 10}
  - cylinder: {center: [80.6, 9.8, 5], radius: 0.44, height: 10}
  - cylinder: {center: [36.9, -15.7, 5], radius: 0.34, height: 10}
  - cylinder: {center: [73.2, 39.2, 5], radius: 0.36, height: 10}
  - cylinder: {center: [163.1, -15.6, 5], radius: 0.42, height: 10}
  - cylinder: {center: [149.4, -38.9, 5], radius: 0.40, height: 10}
  - cylinder: {center: [128.0, 18.9, 5], radius: 0.51, height: 10}
  - cylinder: {center: [34.8, -39.2, 5], radius: 0.53, height: 10}
  - cylinder: {center: [103.4, -25.9, 5], radius: 0.58, height: 10}
  - cylinder: {center: [60.6, 34.6, 5], radius: 0.48, height: 10}
  - cylinder: {center: [77.7, 27.2, 5], radius: 0.54, height: 10}
  - cylinder: {center: [114.6, -27.8, 5], radius: 0.54, height: 10}
  - cylinder: {center: [103.8, -38.8, 5], radius: 0.46, height: 10}
  - cylinder: {center: [52.9, -27.1, 5], radius: 0.58, height: 10}
  - cylinder: {center: [152.0, -8.6, 5], radius: 0.36, height: 10}
  - cylinder: {center: [129.6, -38.9, 5], radius: 0.57, height: 10}
  - cylinder: {center: [114.1, -4.9, 5], radius: 0.35, height: 10}
  - cylinder: {center: [30.7, 26.1, 5], radius: 0.33, height: 10}
  - cylinder: {center: [143.6, -30.4, 5], radius: 0.37, height: 10}
  - cylinder: {center: [117.8, 8.9, 5], radius: 0.48, height: 10}
  - cylinder: {center: [85.2, 22.4, 5], radius: 0.44, height: 10}
  - cylinder: {center: [24.6, -31.7, 5], radius: 0.38, height: 10}
  - cylinder: {center: [194.4, -20.0, 5], radius: 0.40, height: 10}
  - cylinder: {center: [38.7, -0.5, 5], radius: 0.49, height: 10}
  - cylinder: {center: [27.3, -23.2, 5], radius: 0.53, height: 10}
  - cylinder: {center: [80.5, -19.6, 5], radius: 0.46, height: 10}
  - cylinder: {center: [187.1, 32.6, 5], radius: 0.51, height: 10}
  - cylinder: {center: [19.8, 24.7, 5], radius: 0.35, height: 10}
  - cylinder: {center: [95.8, -6.6, 5], radius: 0.32, height: 10}
  - cylinder: {center: [35.7, -26.7, 5], radius: 0.39, height: 10}
  - cylinder: {center: [39.4, 16.0, 5], radius: 0.36, height: 10}
  - cylinder: {center: [177.4, 26.2, 5], radius: 0.53, height: 10}
  - cylinder: {center: [149.3, 4.1, 5], radius: 0.49, height: 10}
  - cylinder: {center: [149.2, 32.2, 5], radius: 0.32, height: 10}
  - cylinder: {center: [176.4, 37.0, 5], radius: 0.57, height: 10}
  - cylinder: {center: [87.9, -10.4, 5], radius: 0.39, height: 10}
  - cylinder: {center: [89.7, -33.0, 5], radius: 0.43, height: 10}
  - cylinder: {center: [147.7, -20.6, 5], radius: 0.35, height: 10}
  - cylinder: {center: [60.1, -34.5, 5], radius: 0.54, height: 10}
  - cylinder: {center: [15.5, 8.2, 5], radius: 0.33, height: 10}
  - cylinder: {center: [194.1, -6.8, 5], radius: 0.32, height: 10}
  - cylinder: {center: [185.3, -12.8, 5], radius: 0.33, height: 10}
  - cylinder: {center: [137.1, -1.2, 5], radius: 0.55, height: 10}
  - cylinder: {center: [50.0, -39.6, 5], radius: 0.47, height: 10}
  - cylinder: {center: [59.0, 25.4, 5], radius: 0.38, height: 10}
  - cylinder: {center: [79.4, -29.7, 5], radius: 0.54, height: 10}
  - cylinder: {center: [130.9, 26.6, 5], radius: 0.42, height: 10}
  - cylinder: {center: [132.1, -29.8, 5], radius: 0.36, height: 10}
  - cylinder: {center: [111.2, 16.0, 5], radius: 0.57, height: 10}
  - cylinder: {center: [19.2, -12.7, 5], radius: 0.49, height: 10}
  - cylinder: {center: [98.9, 31.2, 5], radius: 0.51, height: 10}
  - cylinder: {center: [179.8, -21.7, 5], radius: 0.57, height: 10}
  - cylinder: {center: [73.8, 5.0, 5], radius: 0.35, height: 10}
  - cylinder: {center: [105.6, 24.6, 5], radius: 0.34, height: 10}
  - cylinder: {center: [31.6, 34.2, 5], radius: 0.57, height: 10}
  - cylinder: {center: [171.2, -16.1, 5], radius: 0.36, height: 10}
  - cylinder: {center: [166.3, -7.1, 5], radius: 0.30, height: 10}
  - cylinder: {center: [33.9, 6.0, 5], radius: 0.38, height: 10}
  - cylinder: {center: [136.8, 37.5, 5], radius: 0.35, height: 10}
  - cylinder: {center: [51.3, 22.8, 5], radius: 0.44, height: 10}
  - cylinder: {center: [164.7, 23.3, 5], radius: 0.60, height: 10}
  - cylinder: {center: [92.3, 10.0, 5], radius: 0.34, height: 10}
  - cylinder: {center: [172.5, -25.1, 5], radius: 0.53, height: 10}
  - cylinder: {center: [191.1, 9.4, 5], radius: 0.32, height: 10}
  - cylinder: {center: [19.7, 15.7, 5], radius: 0.46, height: 10}
  - cylinder: {center: [148.7, 14.5, 5], radius: 0.49, height: 10}
  - cylinder: {center: [132.2, -19.3, 5], radius: 0.42, height: 10}
  - cylinder: {center: [70.3, 13.7, 5], radius: 0.36, height: 10}
  - cylinder: {center: [25.2, 39.1, 5], radius: 0.56, height: 10}
  - cylinder: {center: [28.0, -15.0, 5], radius: 0.49, height: 10}
  - cylinder: {center: [70.1, -31.6, 5], radius: 0.32, height: 10}
  - cylinder: {center: [42.3, -8.0, 5], radius: 0.58, height: 10}
  - cylinder: {center: [145.5, -3.3, 5], radius: 0.37, height: 10}
  - cylinder: {center: [15.8, -31.1, 5], radius: 0.37, height: 10}
  - cylinder: {center: [70.0, -20.5, 5], radius: 0.44, height: 10}
  - cylinder: {center: [192.7, -36.1, 5], radius: 0.35, height: 10}
  - cylinder: {center: [15.9, 38.5, 5], radius: 0.42, height: 10}
  - cylinder: {center: [44.5, -31.3, 5], radius: 0.33, height: 10}
  - cylinder: {center: [129.0, -11.1, 5], radius: 0.36, height: 10}
  - cylinder: {center: [178.9, 6.9, 5], radius: 0.37, height: 10}
  - cylinder: {center: [141.0, -38.3, 5], radius: 0.55, height: 10}
  - cylinder: {center: [82.1, 38.4, 5], radius: 0.45, height: 10}
  - cylinder: {center: [155.0, -27.6, 5], radius: 0.47, height: 10}
  - cylinder: {center: [39.5, 24.4, 5], radius: 0.48, height: 10}
  - cylinder: {center: [68.8, -39.6, 5], radius: 0.42, height: 10}
  - cylinder: {center: [165.5, -29.4, 5], radius: 0.43, height: 10}
  - cylinder: {center: [68.9, -4.8, 5], radius: 0.32, height: 10}
  - cylinder: {center: [194.3, 38.7, 5], radius: 0.51, height: 10}
  - cylinder: {center: [69.9, 31.3, 5], radius: 0.43, height: 10}
  - cylinder: {center: [138.7, -24.0, 5], radius: 0.31, height: 10}
  - cylinder: {center: [89.4, 2.0, 5], radius: 0.53, height: 10}
  - cylinder: {center: [18.8, -39.1, 5], radius: 0.34, height: 10}
  - cylinder: {center: [123.9, -31.6, 5], radius: 0.45, height: 10}
  - cylinder: {center: [170.9, 7.1, 5], radius: 0.55, height: 10}
  - cylinder: {center: [104.0, 12.4, 5], radius: 0.45, height: 10}
  - cylinder: {center: [93.3, -24.9, 5], radius: 0.47, height: 10}
  - cylinder: {center: [158.1, -37.5, 5], radius: 0.54, height: 10}
  - cylinder: {center: [102.5, 38.9, 5], radius: 0.57, height: 10}
  - cylinder: {center: [113.4, 26.8, 5], radius: 0.56, height: 10}
  - cylinder: {center: [145.0, 39.9, 5], radius: 0.55, height: 10}
  - cylinder: {center: [87.3, 30.6, 5], radius: 0.57, height: 10}
  - cylinder: {center: [15.7, -5.3, 5], radius: 0.33, height: 10}
  - cylinder: {center: [105.6, -5.1, 5], radius: 0.43, height: 10}
map:
  resolution: 1.0
  bounds: [[-10, -50, 0], [210, 50, 10]]
  safety_margin: 1.0
  detection_range: 30
  planner: {min_cell: 0.5}
# the mapped volume and 1 m more (less than R): going round a wall's end or over its
# top outside the map (where the map is blank) ends the run with a hold
geofence:
  bounds: [[-11, -51, -1], [211, 51, 11]]
  action: hold
