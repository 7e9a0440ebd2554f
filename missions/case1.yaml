name: case1
description: >
  The paper's case 1 shape. A row of small spheres alternately just above and
  just below the straight line, with a safe zone far from the obstacles
  (0.0005: 7.6 m beyond the clearance at steepness 1/m). Plain MBPF converges
  and is collision-free, but neighbouring points leave in opposite directions
  and the chain zig-zags; shortcut and snake remove the tangle.
home: {lat_deg: -35.363261, lon_deg: 149.165230, alt_amsl_m: 584.0}
start: [0, 0, 20]
goal: [110, 0, 20]
bounds: {min: [-20, -40, 0], max: [130, 40, 50]}
clearance_m: 2.0
obstacles:
  - {type: sphere, center: [12, 0, 21.5], radius_m: 1.5}
  - {type: sphere, center: [22, 0, 18.5], radius_m: 1.5}
  - {type: sphere, center: [32, 0, 21.5], radius_m: 1.5}
  - {type: sphere, center: [42, 0, 18.5], radius_m: 1.5}
  - {type: sphere, center: [52, 0, 21.5], radius_m: 1.5}
  - {type: sphere, center: [62, 0, 18.5], radius_m: 1.5}
  - {type: sphere, center: [72, 0, 21.5], radius_m: 1.5}
  - {type: sphere, center: [82, 0, 18.5], radius_m: 1.5}
  - {type: sphere, center: [92, 0, 21.5], radius_m: 1.5}
planner: {points: 100, safe_zone: 0.0005, densify: false, exits: false, mend_rounds: 0, cross_spans: 0}   # the paper's plain MBPF: a long, tangled chain
vehicle: {autopilot: ardupilot, cruise_speed_m_s: 5.0, end: land}
