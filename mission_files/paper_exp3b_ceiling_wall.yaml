# Paper experiment 3b (Han et al. 2022, section V): over a wall, under a ceiling.
#
# A rope stretched at 2 m acts as a ceiling over a 0.8 m wall of boxes. The drones must stay at
# 1.8 m (0.14 m of headroom for their 0.12 m tall bodies), so the payload cannot be lifted by
# climbing. In formation 1 (gamma2 = [1, 0.6, 0], gamma3 = [1, -0.6, 0]) the 0.3 kg payload hangs
# 0.99 m below the drones on its 1.2 m cables, its centre about 1 cm above the wall top: it would
# hit the wall. Formation 2 (gamma2 = [1.65, 0.95, 0], gamma3 = [1.65, -0.95, 0]) spreads the
# drones, which lifts the payload by about 0.5 m with their altitude unchanged: it clears the wall
# by 0.47 m (radius included), enough for the 0.3 m swing allowance plus the 0.1 m margin. So the
# team changes to formation 2 before the wall, crosses it, and returns to formation 1 to land.
# World frame: x = e1, y = e2, z up, metres; positions are the leader's reference x_1d,
# x_id = x_1d + gamma_i (eq. 8). `groundstation validate` checks all of this.
version: 1
name: paper_exp3b_ceiling_wall
description: Paper experiment 3b - formation 2 lifts the payload over a 0.8 m wall under a 2 m ceiling.

team:
  leader: 1
  drones: [{id: 1}, {id: 2}, {id: 3}]   # the paper's 0.8 kg, 40 cm quads (DroneParams defaults)
  formation:                            # formation 1 (initial)
    2: [1.0, 0.6, 0.0]
    3: [1.0, -0.6, 0.0]
  start: [-0.75, -2.5]                  # the team starts 2.5 m before the wall
  yaw_deg: 0.0

payload: {mass: 0.3}

safety:
  separation: 0.8
  geofence: {lo: [-4.0, -4.5, -0.1], hi: [3.0, 4.5, 2.0]}
  max_speed: 1.5
  max_acceleration: 2.0
  drone_clearance: 0.10                 # the paper flies 0.2 m under the rope: 0.14 m headroom
  payload_clearance: 0.10
  payload_swing: 0.30

environment:
  floor_z: 0.0
  ceiling_z: 2.0                        # the rope, treated as a ceiling over the whole lab
  boxes:
    - {name: wall, lo: [-3.0, -0.2, 0.0], hi: [2.5, 0.2, 0.8]}   # 0.8 m high, across the path

plan:
  - {type: takeoff, name: takeoff, altitude: 1.8, climb_speed: 0.4, lift_speed: 0.1}
  - {type: hold, name: hover_start, duration: 5}
  # lift the payload before the wall (the leader holds still)
  - type: formation
    name: to_formation2
    gammas: {2: [1.65, 0.95, 0.0], 3: [1.65, -0.95, 0.0]}
    blend: 6
  - {type: hold, name: hover_f2, duration: 3}
  # cross the wall along e2
  - {type: goto, name: cross_wall, target: [-0.75, 2.5, 1.8], max_speed: 0.5, max_acceleration: 0.5}
  - {type: hold, name: hover_after_wall, duration: 5}
  # back to formation 1 beyond the wall, then land
  - type: formation
    name: to_formation1
    gammas: {2: [1.0, 0.6, 0.0], 3: [1.0, -0.6, 0.0]}
    blend: 6
  - {type: hold, name: hover_final, duration: 3}
  - {type: land, name: land, descent_speed: 0.3, lift_speed: 0.1}
