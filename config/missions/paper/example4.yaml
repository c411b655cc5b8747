# Example 4 of the paper (Fig. 9): spherical obstacles between the vehicle and the
# target, avoided by the cell-decomposition guard (guidance-math §13: swept capsule,
# candidate directions within M1/M2, brake when none is free).
# Vehicle, target, speeds and commanded LOS angles are the paper's (case 3, v_V < 0;
# eta_G(k) read as the target's flight-path angle). The paper does not give the
# spheres' centres or radii, nor T_s: the spheres below are placed on and around the
# vehicle's path so that the guard must act, and T_s = 0.1 s as in Example 1.
# Without the obstacles the same engagement takes 126.3 s (oracle 87.3 s; the oracle
# ignores obstacles).
name: example4
frame: enu
sample_time: 0.1
max_time: 400
capture_radius: 0.5
vehicles:
  - name: v1
    position: [11, 30, 20]
    speed: -70
    radius: 0.5
    # the paper's ideal vehicle, stated so that the SITL harness flies it too (its
    # default airframe lags 0.3 s and accelerates at 8 m/s^2 at most)
    dynamics: {time_constant: 0.0, max_accel: null}
    guidance:
      law: parallel
      case: 3
      los_pitch: "pi/1.6"
      los_yaw: "-pi/1.2"
target:
  position: [3790, 2880, 3890]
  speed: 43
  flight_path_angle: "-k*pi/3 + k*pi/130 - (k*pi/170)**2"
  heading: "-pi/7 - k*pi/110 - (k*pi/110)**2"
obstacles:
  - sphere: {center: [345, 333, -228], radius: 45}   # 8 s in, before paths can diverge
  - sphere: {center: [1118, 1036, -616], radius: 40}
  - sphere: {center: [1700, 1560, -700], radius: 30}
  - sphere: {center: [2350, 2050, -130], radius: 60}
  - sphere: {center: [2600, 2150, 500], radius: 35}
  - sphere: {center: [3120, 2480, 2070], radius: 50}
  - sphere: {center: [3400, 2560, 2800], radius: 25}
map:
  resolution: 2.0
  safety_margin: 2.0
  detection_range: 150
