"""The short engagement the daemon's end-to-end tests fly (about 12 s: a slow target
150 m away), as mission YAML text; tests append keys (``link``, ``geofence``) to it."""

SHORT = """
name: short
sample_time: 0.05
max_time: 60
capture_radius: 1.0
vehicles:
  - name: v1
    position: [0, 0, 30]
    speed: 12
    limits: {v_min: 0.5, v_max: 12, M1: 1.5, M2: 1.5}
target:
  position: [120, 80, 40]
  speed: 3
  heading: "0.5 + 0.3*sin(0.4*t)"
"""
