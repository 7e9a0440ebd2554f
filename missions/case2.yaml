name: case2
description: >
  The paper's case 2 shape. A concave cup (a U-shaped building footprint)
  open towards the start, behind a wide block. With 255 points and safe zone
  0.05, plain MBPF settles points on both faces of the cup's back wall and on
  both sides of the block: the chain collides. Shortcut (with local repair)
  and snake turn it into a short collision-free path.
home: {lat_deg: -35.363261, lon_deg: 149.165230, alt_amsl_m: 584.0}
start: [0, 0, 15]
goal: [100, 0, 15]
bounds: {min: [-10, -40, 0], max: [115, 40, 45]}
clearance_m: 2.0
obstacles:
  - {type: box, min: [12, -12, 0], max: [26, 6, 40], name: block}
  - type: prism
    name: cup
    polygon: [[40, -16], [62, -16], [62, 16], [40, 16], [40, 14], [60, 14], [60, -14], [40, -14]]
    z_min_m: 0
    z_max_m: 30
planner: {points: 255, safe_zone: 0.05, densify: false}
vehicle: {autopilot: ardupilot, cruise_speed_m_s: 5.0, takeoff_alt_m: 15, end: land}
