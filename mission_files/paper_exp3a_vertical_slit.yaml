# Paper experiment 3a (Han et al. 2022, section V): through a vertical narrow slit.
#
# Two tripods stand 1.4 m apart (inner faces at y = +-0.7 m); the team flies along e1 between
# them in formation 1 (gamma2 = [1, 0.6, 0], gamma3 = [1, -0.6, 0]). The tripods are modelled as
# 0.3 m x 0.3 m boxes 1.5 m tall (camera tripods: below the drones' 1.8 m flight altitude). That
# matters: the formation is 1.6 m wide at the drones (followers at y = +-0.6 m, 0.2 m radius), wider
# than the slit, so only the payload and the lower part of the cables go through the slit while the
# drones pass 0.24 m above the tripod tops. Tripods reaching the flight altitude would put drones 2
# and 3 0.1 m into them, and `groundstation validate` rejects that; the payload (0.81 m high, on the
# centre line) and the cables (about 0.4 m from the centre line at 1.5 m) clear the tripods widely.
# World frame: x = e1, y = e2, z up, metres; positions are the leader's reference x_1d.
version: 1
name: paper_exp3a_vertical_slit
description: Paper experiment 3a - formation 1 passes a 1.4 m slit between two tripods.

team:
  leader: 1
  drones: [{id: 1}, {id: 2}, {id: 3}]
  formation:                            # formation 1 throughout
    2: [1.0, 0.6, 0.0]
    3: [1.0, -0.6, 0.0]
  start: [-3.0, 0.0]                    # on the slit's centre line, 3 m before it
  yaw_deg: 0.0

payload: {mass: 0.3}

safety:
  separation: 0.8
  geofence: {lo: [-4.5, -3.0, -0.1], hi: [4.5, 3.0, 3.0]}
  max_speed: 1.5
  max_acceleration: 2.0

environment:
  floor_z: 0.0
  boxes:
    - {name: tripod_left, lo: [-0.15, 0.7, 0.0], hi: [0.15, 1.0, 1.5]}
    - {name: tripod_right, lo: [-0.15, -1.0, 0.0], hi: [0.15, -0.7, 1.5]}

plan:
  - {type: takeoff, name: takeoff, altitude: 1.8, climb_speed: 0.4, lift_speed: 0.1}
  - {type: hold, name: hover_start, duration: 5}
  - {type: goto, name: through_slit, target: [2.0, 0.0, 1.8], max_speed: 0.5, max_acceleration: 0.5}
  - {type: hold, name: hover_end, duration: 5}
  - {type: land, name: land, descent_speed: 0.3, lift_speed: 0.1}
