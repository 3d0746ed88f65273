# A winding two-lane country road in moderate fog. The first bend (left, radius 100 m)
# starts 50 m ahead of the ego; an accident 220 m ahead of the ego lies 170 m into that bend,
# about 1.7 rad (97 deg) round it: from the ego it is 37 deg off axis, outside the camera's
# 60 deg field of view and behind the trees on the inside of the bend, so the ego cannot see
# it; helpers 3 and 4, further round the bend, can (seed 7).
# Units are in the field names: _m metres, _s seconds, _mps metres per second, _deg degrees.
# Fields left out take their defaults; `mavsim scene show FILE` prints them all.
name: winding_road
description: >-
  Winding two-lane road in moderate fog (150 m optical range); a bend and dense roadside trees
  hide an accident 220 m ahead from the ego; a helper ahead in the bend sees it.
seed: 7                           # master seed

road:
  kind: winding                   # alternating left/right bends
  lanes: 2                        # lanes, all one direction
  lane_width_m: 3.25              # m
  length_m: 3000.0                # m of arc length
  shoulder_width_m: 1.0           # m, narrow shoulder on each side
  curve_radius_m: 100.0           # m, radius of every bend
  curve_start_m: 250.0            # m of arc length: the first bend starts 50 m ahead of the ego
  bend_length_m: 220.0            # m of arc length of each bend (about 126 deg at 100 m)
  curve_direction: left           # direction of the first bend

traffic:
  density_per_km_per_lane: 15.0   # vehicles per km per lane (PPP rate rho)
  interval_m: [-100.0, 700.0]     # [a, b] in m of arc length relative to the ego's start
  min_gap_m: 10.0                 # m between vehicle centres in one lane (hard core)
  speed:                          # truncated Gaussian, m/s
    mean_mps: 20.0                # 72 km/h
    std_mps: 2.0
    min_mps: 15.0
    max_mps: 25.0

ego:
  lane: 1                         # lane index, 0 = rightmost: the accident blocks lane 0
  speed_mps: 20.0                 # m/s (72 km/h)
  start_m: 200.0                  # m of arc length
  type: car                       # car | van | truck

pedestrians:
  count: 4                        # people besides those at the accident
  interval_m: [15.0, 250.0]       # m of arc length ahead of the ego's start
  placement:                      # shares, normalised to sum to 1
    roadside: 0.5                 # beyond the shoulder
    shoulder: 0.4                 # on the paved shoulder
    crossing: 0.1                 # on the carriageway, crossing

distractors:
  density_per_km: 200.0           # poles, signs and trees per km, both sides together
  tree_share: 0.85                # mostly trees: they hide the inside of the bends
  sign_share: 0.05                # fraction of signs; the rest are poles

incidents:                        # stopped vehicles with people around them
  - at_m: 220.0                   # m of arc length ahead of the ego's start (deep in the bend)
    lane: 0                       # lane of the stopped vehicles
    vehicles: 2                   # stopped vehicles
    pedestrians: 4                # people standing around them

weather:
  fog_mor_m: 150.0                # m, meteorological optical range (moderate fog)
  airlight: 0.8                   # fog brightness A, fraction of full white (0..1)

cp:                               # the cooperative-perception session
  volunteers: 8                   # N volunteers asked
  select: 2                       # M helpers selected (M <= N)
  interval_s: 2.0                 # s, CP interval T
  dt_s: 0.1                       # s, time step

radio:                            # the C-V2X sidelink (transport/cv2x) and the ego's budget
  combination: independent        # PDR = prod(1 - delta_k) | paper: 1 - delta_COL delta_SEN
  collision_model: gonzalez_martin  # SPS collisions by distance | paper: 1 - (1 - 1/w_T)^(M-1)
  pathloss_model: winner_b1       # winner_b1 | generic (10 gamma log10 d + L0)
  ideal: false                    # true: perfect communication, nothing is lost
  control_power_dbm: 23.0         # dBm, RequestForHelp / Volunteer / Selection / Grant
  control_rbs: 10                 # resource blocks of control messages
  total_rbs: 50                   # w_T, resource blocks shared out to the helpers
  total_power_mw: 600.0           # P_T, mW, total helper power budget
  p_min_dbm: 0.0                  # dBm, helper power floor
  p_max_dbm: 23.0                 # dBm, helper power cap
  min_rbs: 1                      # w_min, blocks per helper
  allocation: payload             # payload (floors at delivery_target, exact) | paper | exact | uniform | random
  delivery_target: 0.9            # each granted message arrives whole with this probability
  jpeg_quality: 70                # shared frames (episode.share: frames)

episode:                          # one run of `mavsim run`
  steps: 100                      # steps of cp.dt_s (10 s)
  policy: proposed                # proposed | coverage | exact | random | proximity | min-velocity | all | ego-only
  share: detections               # detections (late fusion) | frames (the ego detects on helper images)
  fusion: nms                     # nms | vote | union, in bird's-eye view
  trigger_fog_below_m: 1000.0     # m, ask for help when the fog optical range is below (null: always)
  volunteer_deadline_steps: 2     # steps the ego waits for Volunteer answers
  roi_ahead_m: [5.0, 150.0]       # m, the ego's region of interest ahead of its camera
  height_prior_m: 1.7             # m, typical pedestrian height: a second depth cue (null: ground contact only)
  pose_noise_m: 0.0               # m, std of a helper's position error (back-projection)
  pose_noise_deg: 0.0             # deg, std of a helper's heading error
  transport: inprocess            # inprocess | zenoh (loopback peer)
  agents:                         # classes by registered name (entry points)
    ego: ego
    helper: helper
    detector: tiny_centernet
