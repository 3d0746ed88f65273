# Control for foggy_highway.yaml: the same scene (same seed) in clear weather.
# The ego (lane 1) asks its N = 10 volunteers for help and selects M = 3 helpers. Pedestrians
# stand on the shoulder and cross the carriageway ahead, among poles, signs and trees that a
# detector must not take for people.
# Units are in the field names: _m metres, _s seconds, _mps metres per second, _deg degrees,
# _px pixels, _mm millimetres, _um micrometres, _dn digital numbers.
# Only weather.fog_mor_m differs from foggy_highway.yaml (and dense_fog.yaml):
# keep them in step. `mavsim scene show FILE` prints any scene fully resolved.
name: clear_highway
description: >-
  Control: foggy_highway in clear weather (no fog); same seed, traffic and pedestrians.
seed: 1                           # master seed: same seed, same traffic and pedestrians

road:
  kind: straight                  # straight | curved | winding
  lanes: 3                        # lanes, all one direction
  lane_width_m: 3.5               # m
  length_m: 3000.0                # m of arc length
  shoulder_width_m: 2.5           # m, paved shoulder on each side

traffic:
  density_per_km_per_lane: 20.0   # vehicles per km per lane (PPP rate rho)
  interval_m: [-150.0, 900.0]     # [a, b] in m of arc length relative to the ego's start
  min_gap_m: 10.0                 # m between vehicle centres in one lane (hard core)
  speed:                          # truncated Gaussian, m/s
    mean_mps: 27.0                # 97 km/h
    std_mps: 6.0                  # spread speeds: motion blur (f3) differs between volunteers
    min_mps: 15.0
    max_mps: 38.0
  types:                          # share (0..1) and size in m
    car: {share: 0.55, length_m: 4.5, width_m: 1.8, height_m: 1.5}
    van: {share: 0.20, length_m: 5.5, width_m: 2.0, height_m: 2.3}
    truck: {share: 0.25, length_m: 12.0, width_m: 2.5, height_m: 3.6}

ego:
  lane: 1                         # lane index, 0 = rightmost
  speed_mps: 25.0                 # m/s (90 km/h)
  start_m: 200.0                  # m of arc length
  type: car                       # car | van | truck

pedestrians:
  count: 24                       # people (or count: null and density_per_km: per km)
  interval_m: [15.0, 420.0]       # m ahead of the ego's start: its 10 s of travel plus the ROI
  placement:                      # shares, normalised to sum to 1
    roadside: 0.2                 # beyond the shoulder
    shoulder: 0.5                 # on the paved shoulder
    crossing: 0.3                 # on the carriageway, crossing
  walking_speed_mps: [0.8, 1.8]   # m/s, uniform in [min, max]
  height_m: [1.5, 1.95]           # m, uniform in [min, max]
  walking_share: 0.6              # fraction walking; the rest stand

distractors:
  density_per_km: 60.0            # poles, signs and trees per km, both sides together
  tree_share: 0.4                 # fraction of trees
  sign_share: 0.3                 # fraction of signs; the rest are poles

incidents:                        # stopped vehicles on the shoulder lane: they hide what lies behind
  - {at_m: 190.0, lane: 0, vehicles: 2, pedestrians: 2}

weather:
  fog_mor_m: null                 # clear weather; a number is the optical range in m
  contrast_threshold: 0.05        # defines the MOR: beta = -ln(0.05) / MOR = 0.037 1/m
  airlight: 0.8                   # fog brightness A, fraction of full white (0..1)
  daylight: 1.0                   # illumination factor on surface colours

camera:                           # forward camera on every vehicle
  width_px: 320
  height_px: 192
  focal_length_mm: 3.6            # mm (r); with pixel_size_um 13 gives f = 277 px, 60 deg HFOV
  pixel_size_um: 13.0             # um (u), binned sensor
  exposure_s: 0.005               # s (e), drives motion blur
  mount_height_m: 1.4             # m above the road
  pitch_deg: 2.0                  # deg, downward
  noise_std_dn: 2.0               # digital numbers, Gaussian sensor noise
  max_range_m: 400.0              # m, nothing is drawn beyond

cp:                               # the cooperative-perception session
  volunteers: 10                  # N volunteers asked
  select: 3                       # M helpers selected (M <= N)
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
