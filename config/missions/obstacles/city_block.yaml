# A city block: a 4 x 4 grid of buildings 20 m wide, 20 m streets, heights 25-60 m,
# the target flying down a street at 35 m and the chaser starting across the block.
name: city_block
frame: enu
sample_time: 0.05
max_time: 120
capture_radius: 1.0
vehicles:
  - name: chaser
    position: [-30, -30, 30]
    speed: 12
    radius: 0.5
    limits: {v_min: 0.5, v_max: 12, M1: 1.0, M2: 1.5}
    guidance: {law: parallel}
target:
  position: [150, 30, 35]
  speed: 5
  flight_path_angle: "0"
  heading: "pi/2"
obstacles:
  - box: {center: [10, 10, 20], size: [20, 20, 40]}
  - box: {center: [50, 10, 15], size: [20, 20, 30]}
  - box: {center: [90, 10, 25], size: [20, 20, 50]}
  - box: {center: [130, 10, 12.5], size: [20, 20, 25]}
  - box: {center: [10, 50, 30], size: [20, 20, 60]}
  - box: {center: [50, 50, 20], size: [20, 20, 40]}
  - box: {center: [90, 50, 27.5], size: [20, 20, 55]}
  - box: {center: [130, 50, 17.5], size: [20, 20, 35]}
  - box: {center: [10, 90, 22.5], size: [20, 20, 45]}
  - box: {center: [50, 90, 30], size: [20, 20, 60]}
  - box: {center: [90, 90, 15], size: [20, 20, 30]}
  - box: {center: [130, 90, 25], size: [20, 20, 50]}
  - box: {center: [10, 130, 17.5], size: [20, 20, 35]}
  - box: {center: [50, 130, 27.5], size: [20, 20, 55]}
  - box: {center: [90, 130, 20], size: [20, 20, 40]}
  - box: {center: [130, 130, 30], size: [20, 20, 60]}
map:
  resolution: 1.0
  bounds: [[-60, -60, 0], [220, 220, 90]]
  safety_margin: 1.5
  detection_range: 30
