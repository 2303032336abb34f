# Paper experiment 1 (Han et al. 2022, section V, figure 9): dynamic formation, no wind.
#
# Three quadcopters (leader 1) carry a 0.3 kg payload on 1.2 m cables. In formation 1 the leader's
# reference flies [-0.75, -2, 1.8] -> [-0.75, 2, 1.8]; near the origin the team changes to formation
# 2, which raises the payload by about 0.5 m with the drones' altitude unchanged; it then flies
# [-1.15, -2, 1.8] -> [-1.15, 2, 1.8] and returns to formation 1 before landing.
# Every stationary point has a hold of >= 5 s so steady-state (altitude) error can be measured.
# World frame: x = e1, y = e2, z up, metres; positions are the leader's reference x_1d,
# x_id = x_1d + gamma_i (eq. 8).
version: 1
name: paper_exp1_dynamic_formation
description: Paper experiment 1 - formation 1 pass, formation change, formation 2 pass, back.

team:
  leader: 1
  drones: [{id: 1}, {id: 2}, {id: 3}]   # the paper's 0.8 kg, 40 cm quads (DroneParams defaults)
  formation:                            # formation 1 (initial): followers ahead of the leader
    2: [1.0, 0.6, 0.0]
    3: [1.0, -0.6, 0.0]
  start: [-0.75, -2.0]                  # leader on the floor at the first pass's start;
                                        # followers at (0.25, -1.4) and (0.25, -2.6): >= 1.17 m apart
  yaw_deg: 0.0

payload: {mass: 0.3}                    # point mass; it rests on the floor below the team

safety:
  separation: 0.8                       # L: drones and offsets gamma at least 0.8 m apart
  geofence: {lo: [-4.0, -4.5, -0.1], hi: [3.0, 4.5, 3.5]}
  max_speed: 1.5
  max_acceleration: 2.0

environment:
  floor_z: 0.0                          # open lab, no ceiling or obstacles

plan:
  - {type: takeoff, name: takeoff, altitude: 1.8, climb_speed: 0.4, lift_speed: 0.1}
  - {type: hold, name: hover_start, duration: 5}
  # formation 1 pass along e2
  - {type: goto, name: pass1, target: [-0.75, 2.0, 1.8], max_speed: 0.5, max_acceleration: 0.5}
  - {type: hold, name: hover_pass1_end, duration: 5}
  - {type: goto, name: to_origin, target: [-0.75, 0.0, 1.8]}
  - {type: hold, name: hover_origin_f1, duration: 5}
  # formation change 1 -> 2 with the leader holding still (the payload rises ~0.5 m)
  - type: formation
    name: to_formation2
    gammas: {2: [1.65, 0.95, 0.0], 3: [1.65, -0.95, 0.0]}
    blend: 6
  - {type: hold, name: hover_origin_f2, duration: 5}
  # formation 2 pass along e2
  - {type: goto, name: to_pass2_start, target: [-1.15, -2.0, 1.8]}
  - {type: hold, name: hover_pass2_start, duration: 5}
  - {type: goto, name: pass2, target: [-1.15, 2.0, 1.8], max_speed: 0.5, max_acceleration: 0.5}
  - {type: hold, name: hover_pass2_end, duration: 5}
  # back towards the origin, blending to formation 1 on the way
  - type: formation
    name: to_formation1
    gammas: {2: [1.0, 0.6, 0.0], 3: [1.0, -0.6, 0.0]}
    with_next: true                     # the blend lasts the whole next goto
  - {type: goto, name: return, target: [-0.75, 0.0, 1.8], duration: 10}
  - {type: hold, name: hover_final, duration: 5}
  - {type: land, name: land, descent_speed: 0.3, lift_speed: 0.1}
