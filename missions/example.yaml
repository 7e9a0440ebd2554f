name: example
description: The mission file example from the README, one obstacle of each kind.
home: {lat_deg: -35.363261, lon_deg: 149.165230, alt_amsl_m: 584.0}
start: [0, 0, 10]
goal: [120, 20, 15]
bounds: {min: [-20, -50, 0], max: [150, 80, 60]}
clearance_m: 2.0
obstacles:
  - {type: box, min: [10, -5, 0], max: [20, 5, 30]}
  - {type: box, center: [60, 0, 15], size: [10, 4, 30], yaw_deg: 30}
  - {type: sphere, center: [40, 10, 20], radius_m: 5}
  - {type: cylinder, center: [80, -10], radius_m: 3, z_min_m: 0, z_max_m: 40}
  - {type: prism, polygon: [[0, 5], [10, 5], [5, 13]], z_min_m: 0, z_max_m: 25}
planner: {points: 100, safe_zone: 0.0005, densify: {sensitivity: 0.1}, shortcut: true, snake: {alpha: 1.0, beta: 1.0}}
vehicle: {autopilot: ardupilot, cruise_speed_m_s: 5.0, end: land}
