# Shortened paper experiment 1 for the end-to-end tests (tests/e2e): the same team, payload and
# formations as mission_files/paper_exp1_dynamic_formation.yaml, with one short formation-1 pass,
# the formation change 1 -> 2 (payload rises ~0.5 m) and a landing, about 30 s in all.
version: 1
name: exp1_short
description: Shortened paper experiment 1 - take-off, short pass, formation change, land.

team:
  leader: 1
  drones: [{id: 1}, {id: 2}, {id: 3}]
  formation:
    2: [1.0, 0.6, 0.0]
    3: [1.0, -0.6, 0.0]
  start: [-0.75, -1.0]
  yaw_deg: 0.0

payload: {mass: 0.3}

safety:
  separation: 0.8
  geofence: {lo: [-4.0, -4.5, -0.1], hi: [3.0, 4.5, 3.5]}
  max_speed: 1.5
  max_acceleration: 2.0

environment:
  floor_z: 0.0

plan:
  - {type: takeoff, name: takeoff, altitude: 1.8, climb_speed: 0.5, lift_speed: 0.1}
  - {type: hold, name: hover_start, duration: 2}
  - {type: goto, name: pass1, target: [-0.75, 0.0, 1.8], max_speed: 0.5, max_acceleration: 0.5}
  - {type: hold, name: hover_pass1_end, duration: 2}
  - type: formation
    name: to_formation2
    gammas: {2: [1.65, 0.95, 0.0], 3: [1.65, -0.95, 0.0]}
    blend: 5
  - {type: hold, name: hover_origin_f2, duration: 4}
  - {type: land, name: land, descent_speed: 0.3, lift_speed: 0.1}
