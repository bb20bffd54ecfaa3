# OPAL default configuration: the thesis' values (DESIGN.md table, thesis table 6.2, 4.2.1).
# Every key is optional; a missing key keeps its default, an unknown key is an error.
# Override single values on the command line: opal ... --set stereo.block_size=7

camera:                     # SHRIMP stereo pair, OPAL-INT-04
  image_width_px: 640       # SHRIMP (OPAL-INT-04): with the 65 deg view, f = 502 px
  image_height_px: 480      # SHRIMP (OPAL-INT-04): a 51 deg vertical view
  hfov_rad: 1.1344640137963142   # 65 degrees
  baseline_m: 0.040         # 40 mm (OPAL-INT-04): f B = 20.1 px m; 1 px of disparity at 1 m is 5 cm of depth
  height_m: 0.10            # low perspective: 10 cm above the ground
  pitch_rad: 0.0            # about rover +y, positive looks down
  roll_rad: 0.0             # about rover +x

preprocess:                 # thesis 6.2: bilateral filter, then CLAHE (OPAL-FUN-02)
  bilateral_diameter_px: 5  # a 5 px disc (1 cm at 1 m): OpenCV's real-time size; thesis 6.2 gives no value
  bilateral_sigma_color: 25.0 # grey levels: a 25-level step keeps 0.61 of the weight, a 50-level edge 0.14; a choice
  bilateral_sigma_space_px: 5.0 # px: the weight is nearly flat over the 5 px disc (the diameter sets the reach)
  clahe_clip_limit: 2.0     # a tile's histogram clipped at 2x its mean bin: local contrast gain bounded; a choice
  clahe_tile_grid: 8        # 8 x 8 tiles, 80 x 60 px on 640 x 480 (OpenCV's default); a choice

roi:                        # thesis 6.4: Canny horizon cut with a 30 px margin
  horizon_margin_px: 30     # 3.4 deg above the horizon line: 6 cm over the camera's height at 1 m (thesis 6.4)
  canny_low: 50.0           # Canny's hysteresis on the equalized image, Sobel L1: about a 12-grey-level step; a choice
  canny_high: 150.0         # an edge starts at Sobel L1 150, about a 37-grey-level step (the skyline); a choice
  side_margin_px: 8         # 8 px cut each side (1.6 cm at 1 m), more than the 5 px block's 2 px overhang; a choice
  bottom_fraction: 0.125    # table 6.1: the bottom 12.5 % is removed
  crop_before_matching: true # match the ROI's rows only (false: match all, cut afterwards)

stereo:                     # thesis table 6.2 (StereoSGBM) and its WLS post-filter
  min_disparity: 0          # px: searched from 0, out to infinity (thesis table 6.2)
  num_disparities: 96       # px: the nearest range f B / 96 px = 0.21 m, inside the 0.346 m blind line (table 6.2)
  block_size: 5             # px: 1 cm at 1 m, 2.5 cm at 2.5 m, under the 3 cm obstacle (thesis table 6.2)
  p1_per_block_area: 8      # P1 = 8 * blockSize^2
  p2_per_block_area: 64     # P2 = 64 * blockSize^2
  disp12_max_diff: 0        # thesis table 6.2; in SGBM_3WAY 0, 1 and -1 gave one map (OpenCV 5.1, a rendered pair)
  uniqueness_ratio: 5       # percent: the best cost 5% under any other disparity's (thesis table 6.2)
  speckle_window_size: 0    # px: SGBM's speckle filter off (thesis table 6.2)
  speckle_range: 0          # px: unused while the window is 0 (thesis table 6.2)
  pre_filter_cap: 0         # thesis table 6.2; OpenCV clips the x-derivative at max(cap, 15): 0 and 15 gave one map
  mode: SGBM_3WAY           # SGBM | HH | SGBM_3WAY | HH4; thesis: HH. 3WAY measured: same recall,
                            # better precision, 2-3x faster, O(W D) memory (README)
  wls_lambda: 500.0         # measured: 8000 / 1.5 (sample code) doubled bad-2.0 on Middlebury
  wls_sigma_color: 0.8      # and on rendered regolith; 500 / 0.8 lowered it on both
  wls_min_confidence: 0.5   # WLS left-right confidence below this: no obstacle evidence
  wls_discontinuity_radius_px: null # confidence zero this far round a depth edge; null: OpenCV's,
                            # (block + 1) / 2 = 3 px. 2 px: P 0.89 / R 0.81, seed 7 0.74 / 0.76 (README)
  restore_rock_tops: true   # restore the rows that radius takes off an obstacle's top, where their
                            # disparity continues the face's. false: R 0.87 -> 0.79 (README)
  left_right: wls           # wls: a right matcher for the WLS confidence (two SGBMs); sgbm: SGBM's own check,
                            # one matcher, the depth-edge confidence from the left view: the speed option
                            # (a third fewer instructions; test split, 2026-12-18: the same unsafe frames,
                            # recall +0.015-0.02; 2 phantoms more in the named scenes, Middlebury bad-2.0
                            # 0.077 -> 0.081: benchmarks/RESULTS.md)
  downscale: 1              # match at 1/2 or 1/4 resolution, disparity scaled back (speed option)
  right_downscale: 1        # 2: the right view (the WLS confidence's left-right check only) at half
                            # resolution, 1/8 of the right SGBM's work; a speed option: on the test
                            # split (2026-12-18) the same unsafe frames, 20 false positives more
                            # (P -0.011), 25 more unknown frames (benchmarks/RESULTS.md)
  threads: 0                # OpenCV threads, set when the detector is built; 0: one per core
  min_gradient: 1.5         # RMS grey levels a pixel along the rows (raw image): texture to match
  min_texture_snr: 1.0      # the corridor's evidence (opal/corridor.py): texture whose RMS gradient
                            # along the rows is at least the frame's own sensor noise's (estimated
                            # each frame, opal.stereo.noise_sigma_dn); under it the match is the noise's
  obstacle_min_gradient: 3.0 # obstacle points need twice that (they are few, the ground is many):
                            # measured on the 8 scenarios, precision 0.13 -> 0.68 at equal recall
  faint_texture_range_m: 1.0 # nearer, a match on texture at min_texture_snr of the noise counts for
                            # obstacles too (a dark or smooth rock's face: the fixed grey-level gates
                            # drop it); farther, SGBM smooths faint far ground into upright patches
                            # (true disparity 3-10 px matched up to 9 px near, i.e. never inside
                            # 20 px = 1 m at f B = 20 px m; benchmarks/RESULTS.md). 0: off
  faint_faces: true         # farther, a found rock's faint face is joined to its points at their disparity
                            # (opal.faces.grow_faint_faces): development split P 0.757 -> 0.808, R 0.715
                            # -> 0.746, the named scenarios' totals unchanged (RESULTS.md). false: the fixed gates
  hollow_faces: true        # a run of a row between a rock's outline at one depth, with no match at another depth
                            # and closed by the outline above or below, is its face (opal.faces), unmatched pixels
                            # at the nearest a round rock can come: a dark or smooth face has no texture under any
                            # gate, its outline has. Test split P 0.809 -> 0.826, R 0.729 -> 0.744 (RESULTS.md)
  texture_window_px: 7      # px: the RMS gradient's window, 7 x 7 (1.4 cm at 1 m), over the 5 px block; a choice

ground:                     # thesis 6.6 + 7.3: Hough per strip, RANSAC plane, profile, plausibility
  sample_stride_px: 3       # every 3rd row and column fitted (1/9 of the pixels, 6 mm apart at 1 m): speed; a choice
  hough_votes_fraction: 0.15 # a V-disparity ground line needs votes from 15% of the rows below the horizon; a choice
  band_px: 3.0              # px round the Hough line go to RANSAC: 1.3 cm of height at 1 m (h dd / (d + dd)); a choice
  ransac_residual_px: 0.8   # px from the plane is an inlier: 4 mm of height at 1 m, 9 mm at 2.5 m; a choice
  ransac_max_trials: 200    # 99% sure of one all-inlier 3-point sample down to 28% inliers (log 0.01 / log(1 - w^3))
  min_inlier_fraction: 0.15  # a 50 cm rock 0.3-0.4 m ahead leaves 18-28% of the disparities on the ground
  suspect_inlier_fraction: 0.3 # under it, a pair is first checked for swapped halves (the swapped-pair test's plane held 15-30%)
  height_tolerance: 0.4     # the fitted camera height within 10 cm +- 40% (6-14 cm): the mount's +-2 cm, legs; a choice
  attitude_tolerance_rad: 0.14 # 8 deg: the plane's pitch and roll this near the IMU's (level ground assumed); a choice
  attitude_range_rad: 0.21  # 12 deg round the mount without an IMU (the randomized slopes reach 12 deg); a choice
  profile_bin_px: 8         # rows a profile band: 4 cm of ground at 0.5 m, 16 cm at 1 m (z^2 / (f h) a row); a choice
  profile_min_support: 0.4  # a band counts when 40% of its samples (and 15) lie near the plane or the profile so far; a choice
  profile_max_slope_rad: 0.5 # the profile rises at most 29 deg: crater rims and slopes, not rock faces
  profile_max_offset_m: 0.3 # the profile within +-0.3 m of the plane (three camera heights): craters, hills; a choice
  local_cell_m: 0.05        # 5 x 5 cm top-view cells of the local ground; a choice
  local_window_m: 0.7       # the opening's window, wider than any rock the rover must see: it keeps ground only
  local_max_offset_m: 0.08  # the local ground within +-8 cm of the plane and the profile; a choice
  local_min_support: 0.25   # share of a window's cells with points for its minimum to be the ground
  max_rock_depth_m: 0.5     # a 0.5 m deep rock's disparity spread: 20 px at 0.5 m, 6.7 px at 1 m; a choice
  min_band_px: 1.5          # the band at least +-1.5 px (binds only past 2.35 m); a choice

cluster:                    # thesis 6.7 + 6.8: top view of lateral metres x disparity
  method: grid              # 8-connected top-view cells; dbscan (thesis 6.7) measured as accurate and slower (RESULTS)
  cell_lateral_m: 0.02      # a top-view cell across: 2 cm, under the 3 cm obstacle (10 px at 1 m); a choice
  cell_disparity_px: 0.5    # in depth: 0.5 px (2.5 cm at 1 m, 10 cm at 2 m), the matcher's error over a face
  min_area_m2: 0.0009       # rock face above the base line: a 4 cm rock's; 2.5 cm pebbles have less.
                            # measured (P / R): 6 cm2 0.88 / 0.80, 9 cm2 0.91 / 0.79, 12 cm2 0.94 / 0.75 (README)
  min_obstacle_area_m2: 0.0001 # of it above the obstacle line: a cap, not a few stray points
                            # nearer than corridor.check_m (where a clear frame vouches for the ground) both
                            # floors are at most a dome's of the cluster's own height (opal.cluster.dome_face_m2):
                            # a 3.2 cm rock needs 6.9 / 0.3 cm2, not 9 / 1 (benchmarks/RESULTS.md)
  split_valley_fraction: 0.25 # a cluster whose disparities thin out to this share between two peaks is two rocks
                            # measured (P / R) 0.15: 0.951 / 0.900 (386 of 429), seed 7 0.759 / 0.785;
                            # 0.25: 0.951 / 0.907, seed 7 0.753 / 0.798; tracked, seed 7 pays (README)
  silhouette_min_share: 0.1 # the pieces of a cluster, in the image, holding less than this share are
                            # stray pixels the top view joined to it (0: keep all). 0.05-0.3 measured alike
  merge_containment: 0.7    # two boxes at one depth merge when 70% of one lies inside the other; a choice
  nms_iou: 0.5              # boxes at one depth overlapping over IoU 0.5 are one rock (thesis 6.8's NMS); a choice

stereo_error:               # sigma^2 = (k z^2 / (f b))^2 + point_sigma^2 (thesis eq. 7.3 + a floor)
  k_px: 1.0                 # the thesis' 4.08 was its pipeline's; this one measured 0.5 (README)
  point_sigma_m: 0.015      # the measured point wanders over the rock's face, frame to frame

classify:                   # thesis 6.8 and 6.9
  obstacle_height_m: 0.03   # the obstacle line: 3 cm, what the rover cannot step over (thesis 4.2.1, OPAL-FUN-03)
  base_height_m: 0.015      # the base line: half the obstacle line, above the ground fit's noise (box and width)
  max_height_m: 1.0         # no rock on the path is taller: higher points are matching errors
  max_float_m: 0.02         # a cluster whose base ends over 2 cm above the ground floats (a lit sky); a choice
  max_range_m: 2.5          # farther, 1 px of disparity is over 31 cm of depth (f B / 2.5 m = 8 px): not measured
  histogram_bin_m: 0.01     # 1 cm distance bins (SGBM's 1/16 px: 3 mm of depth at 1 m, 2 cm at 2.5 m); a choice
  histogram_min_points: 100 # the first bin with 100 points is the rock's front (thesis 6.9)
  histogram_min_fraction: 0.1 # or 10% of a cluster's points: far and small rocks have few; a choice
  height_percentile: 98.0   # height: the 98th percentile, not the thesis' peak (one wild point); a choice
  shaded_face_share: 0.8    # a box grows over the columns beside it unmatched in 80% of its rows
                            # (below the horizon): the rock's shaded face. 0.7-0.95 measured (README)
  face_tolerance_px: 0.5    # and over those matched at the rock's disparity within 0.5 px (the matcher's
                            # measured error over a face, stereo_error), above the base line in half the
                            # box's rows: a faint face the obstacle gates drop (development split: P
                            # 0.690 -> 0.740, R 0.647 -> 0.699; benchmarks/RESULTS.md). 0: off

corridor:                   # what a frame must have seen to vouch for a clear path (opal/corridor.py)
  check_m: 1.0              # ground checked to 1 m ahead: past stop (0.534) + margin + 2 sigma
  cell_m: 0.02              # top-view cell, under the smallest obstacle's 3 cm
  lateral_m: 0.5            # the grid's half width: the corridor (0.15) and rocks beside it
  verify_margin_m: 0.05     # seen clear to stop_m + one 5 cm step between photos (thesis 4.2.1)

visual_turn:                # the turn between two frames as the left camera sees it (opal/visual_turn.py)
  enabled: true             # a heading measurement that neither wanders with the legs nor drifts with the gyro
  max_corners: 300          # corners tracked a frame: a few hundred fix a rotation to hundredths of a degree
  min_spacing_px: 10.0      # corners this far apart: spread over the view, not bunched on one rock's edge
  corner_quality: 0.01      # a corner's strength relative to the frame's strongest (a ratio: any brightness)
  window_px: 15             # Lucas-Kanade's window: 15 px tracked the development clips' turns as well as 21
  pyramid_levels: 3         # 8x coarser at the top: finds a corner tens of px from the guess (a frame lost, a bad guess)
  iterations: 30            # a level's iterations at most (10: less work, the walks' heading 0.19 deg off, not 0.10)
  step_px: 0.01             # ... and it stops once a step is under this: a fiftieth of the tracking's precision
  back_track_px: 0.5        # tracked back, a corner lands this close to its start: the tracker's precision
  inlier_px: 1.0            # reprojection error of an inlier: tracking and disparity errors, under a pixel
  min_inliers: 20           # fewer: no measurement (6 unknowns need many more than 3 corners to be sure)
  min_disparity_px: 1.0     # corners beyond focal x baseline / 1 px (20 m) left out: their depth unknown
  sigma_floor_rad: 0.0008   # the least doubt of a frame's yaw (0.05 deg): a quarter pixel of image error common to all corners

tracking:                   # tracking/: static rocks, gated GNN, a cautious lifecycle
  gate_probability: 0.99    # chi-square gate, 3 dof: 11.34
  process_noise_m_per_sqrt_s: 0.003 # a static rock's random walk: 3 mm in the first second (slow drift); a choice
  confirm_hits: 3           # confirmed after 3 hits within 5 frames of birth
  confirm_window: 5         # frames from birth: 25 cm walked; a choice
  lost_after_misses: 2      # expected-but-missed frames in a row
  delete_after_misses: 5    # expected-but-missed frames in a row before a track is deleted (25 cm); a choice
  merge_probability: 0.5    # two tracks nearer than this chi-square quantile (3 dof: 2.37) are one rock; a choice
  min_range_m: 0.35         # nearer, the rock's foot is below the view: no miss counts
  max_range_m: 2.5          # no miss counts farther: detections stop at classify.max_range_m (keep them equal)
  miss_range_per_height: 20.0   # a rock h tall is expected to be seen within 20 h (5 cm: 1 m)
  fov_margin_rad: 0.05235987755982989 # 3 deg: a rock this near the view's edge may be cut, so its misses do not count; a choice
  max_point_height_m: 0.6   # a measurement over 0.6 m above the ground is no rock (a lit sky, a skyline); a choice
  min_point_height_m: -0.15 # or over 15 cm below it (a mismatch); a choice

odometry:                   # mapping/odometry.py: an error-state Kalman filter of attitude, position, gyro bias
  stride_m: 0.14            # ground per leg revolution at full grip
  track_width_m: 0.16       # between the two sides' feet (the synth's): (right - left) ground / this = yaw
  slip: 0.06                # expected slip: the ground gives (1 - slip) of the stride
  slip_sigma: 0.03          # its spread, correlated over a stride: along-track variance slip_sigma^2 x stride per metre
  legs_yaw_noise_rad_per_sqrt_m: 0.015  # the legs' heading random walk, per sqrt(m) walked: the sides' slips
                            # differing by 1% a 2.5 cm step (synth.slip_side_std) give sqrt(2 x 0.01^2 x 0.025) / 0.16
                            # = 0.014; measured on 300 straight synth walks 0.015 (1.50 deg at 3 m)
  legs_turn_scale_sigma: 0.06   # turning on the spot the legs' differential reads (1 + k) x the turn: the
                            # scuffing legs slip more than walking (the synth: 5% more); k's spread
  legs_turn_scale_time_s: 10.0  # k forgets at this time constant: the gait's slip changes between turns
  gyro_noise_rad_s: 0.002   # white noise of one gyro reading (the synth's)
  gyro_bias_sigma_rad_s: 0.005  # the bias before any is learnt: a MEMS gyro keeps 0.1-0.5 deg/s after its
                            # start-up calibration (DESIGN.md); 0.29 deg/s a axis
  gyro_bias_walk_rad_s_per_sqrt_s: 2.0e-06  # in-run bias instability: 25 deg/h of random walk over an hour
  turn_scale_sigma: 0.01    # gyro scale-factor uncertainty: heading variance 0.01^2 per radian turned
  gravity_tilt_sigma_rad: 0.03  # tilt error of the accelerometer's direction averaged over a half stride on
                            # the walking rover: its body accelerations / g; 0.05 m/s^2 of gait jolts on the
                            # Moon's 1.62 m/s^2 are 1.8 degrees
  gravity_correlation_s: 1.4    # the jolts repeat with the gait (a half stride: 0.07 m at 0.05 m/s): the readings
                            # of this long are one measurement, not many (their mean updates once a window)
  gate_probability: 0.999   # chi-square gate of every update: beyond it an update pulls gate / NIS of a full one
                            # (a side slipping alone, a bump while standing); an accelerometer reading, left out
  max_gap_s: 0.5            # a log older than this at a frame: pose predicted, status 12
  standing_rev_per_s: 0.01  # legs slower than this: standing still (zero-rate update of the gyro bias)
  max_heading_sigma_rad: 0.047  # heading sigma above this: status 13 (pose uncertain). 2 sigma of it swings a
                            # rock at the stop distance (0.534 m) sideways by 5 cm, a third of the corridor's
                            # half width (0.15 m): 0.05 / (2 x 0.534)

map:                        # mapping/rockmap.py and the report
  behind_radius_m: 3.0      # rocks farther behind are forgotten
  capacity: 256             # rocks remembered, the nearest kept (256 tracks: about a 1 MB checkpoint, RESULTS)
  unknown_after_failed_frames: 5   # this many unusable frames in a row: zone unknown
  checkpoint_every_frames: 10 # opal run saves its memory every 10 frames: a crash redoes at most 10 from the clip

zones:                      # thesis 4.2.1, judged on distance - sigma_margin * sigma
  stop_m: 0.534             # the danger line + its 4.8 cm stereo error (thesis 4.2.1)
  danger_m: 0.486           # the blind line + one worst-case 14 cm step (thesis 4.2.1)
  blind_m: 0.346            # nearer, the rock may be out of the view: only memory knows it (thesis 4.2.1)
  corridor_half_width_m: 0.15 # rocks reaching within 15 cm of the path's centreline count: half the rover + margin
  sigma_margin: 2.0         # the near edge of the doubt, distance - 2 sigma: doubt never makes the rover bolder
  unseen_length_factor: 1.5 # a passed rock counts until its front is this x its size behind

synth:                      # opal synth: the synthetic clip generator
  step_m: 0.05              # a photo every 5 cm walked (thesis 4.2.1)
  video_fps: 10.0           # --video-rate: continuous walking filmed at this rate
  speed_m_s: 0.05           # so a frame every step_m / speed_m_s = 1 s
  turn_step_rad: 0.2617993877991494   # 15 degrees a frame when turning on the spot
  stand_s: 2.0              # standing still before the first frame; 0: walking from it (no standstill)
  stride_m: 0.14            # per leg revolution at full grip
  track_width_m: 0.16       # the feet 16 cm apart side to side: the legs' differential turns the walk
  slip_mean: 0.06           # legs turn 1 / (1 - slip) times what the ground gives
  slip_std: 0.03            # a step's slip spread, common to both sides (the soil under the rover)
  slip_side_std: 0.01       # each side's own part of it: feet 16 cm apart stand on nearly one soil
  slip_max: 0.45            # a step's drawn slip is clipped to [0, this]
  bob_roll_rad: 0.04363323129985824   # 2.5 degrees of gait roll
  bob_pitch_rad: 0.03490658503988659  # 2 degrees of gait pitch
  bob_height_m: 0.004       # the gait's bob of the camera, 4 mm twice a leg revolution; a choice
  heading_drift_rad_per_m: 0.03 # the walk's own heading wander (legs, gyro and truth all see it); a choice
  odometry_rate_hz: 20.0    # leg log rate: a row every 50 ms; a choice
  imu_rate_hz: 50.0         # IMU log rate: a row every 20 ms; a choice
  gyro_noise_rad_s: 0.002   # white noise of one gyro reading: 0.11 deg/s (about 1 deg/sqrt(h) at 50 Hz); a choice
  gyro_bias_rad_s: 0.004    # spread of the per-clip gyro bias, per axis (0.23 deg/s)
  gyro_bias_uniform: false  # true: uniform in +-gyro_bias_rad_s per axis; false: normal with that std
  log_clock_offset_s: 0.0   # the logs' clock behind the camera's: rows stamped t - this (opal run --log-offset-s)
  accel_noise_m_s2: 0.02    # white noise of one accelerometer reading: 1.2% of lunar g; a choice
  gravity_m_s2: 1.62        # the Moon
  image_noise: 1.5          # read noise, grey levels (shot noise on top)
  lens_blur_px: 0.6         # Gaussian lens blur sigma (the randomized scenes draw 0.4-1.0 px); a choice
  exposure_gain: 900.0      # the named scenes' fixed exposure: grey level (0-255, linear) of a sunlit white surface
  distortion_k1: -0.03      # lens distortion, so undistortion is exercised
  right_yaw_rad: 0.002617993877991494   # right camera mis-aligned by 0.15 degrees...
  right_roll_rad: 0.0017453292519943296 # ...and rolled 0.1 degrees: rectification has work
  supersample: 1            # rays a pixel per side; 2: the pixel's area integrated (no aliasing), 4.5x slower
  sun_elevation_rad: 0.3490658503988659 # 20 degrees: long, harsh shadows
  sun_azimuth_rad: 2.356194490192345    # 135 degrees: behind-left of the start heading
  ambient: 0.03             # shadows are nearly black on the Moon
  sky: black                # black | cloudy (a bright analogue sky like the thesis' test yard)
  regolith_albedo: 0.12     # the ground's mean albedo (lunar maria 0.07-0.12, highlands to 0.2)
  regolith_contrast: 0.3    # relative amplitude of the ground's albedo texture
  rock_contrast: 0.45       # relative amplitude of a rock's surface texture
  vignetting: 0.0           # lens light falloff: the corners get 1 - this of the centre's light
  jpeg_quality: 0           # 0: images as the sensor gives them; 1-100: through a JPEG camera
  auto_exposure_target: 0.3 # randomized scenes' automatic exposure: the lower half's mean at 30% of
                            # full scale (linear, ~108 grey); the named scenes' fixed gain gives ~0.45

serve:                      # opal serve: the socket service for the master program
  host: 127.0.0.1           # loopback: the master program runs on the same computer
  port: 7460                # TCP port of opal serve on loopback (--port; 0: any free one)
  max_message_bytes: 8388608  # header + payload (two raw 640x480 BGR images are 1.8 MB)
  max_header_bytes: 1048576 # the JSON header, odometry and IMU rows included
  read_timeout_s: 5.0       # a message must arrive whole within this of its first byte; a reply be sent
  idle_timeout_s: 600.0     # a silent client is disconnected after this (0: never)
  checkpoint_every_frames: 1  # save before each reply: a frame answered survives a kill (6-28 ms a save, 0-20 rocks)

label:                      # opal label: CSRT carries hand-placed boxes through a clip
  psr_threshold: 0.035      # CSRT's own confidence test (OpenCV's default): below it the box is lost
  min_inside_fraction: 0.6  # less of the box inside the image: it left the view

bag:                        # ROS bags read as clips (opal run/reconstruct/inspect BAG); "" = found in the bag
  left_topic: ""            # sensor_msgs/msg/Image or CompressedImage; found by "left" in its name
  right_topic: ""           # the right camera's image topic; found by "right" in its name
  stereo_topic: ""          # one side-by-side (left|right) image topic instead of the two
  imu_topic: ""             # sensor_msgs/msg/Imu in the rover frame (x forward, y left, z up)
  legs_topic: ""            # sensor_msgs/msg/JointState with the tripods' shaft angles
  left_joint: left_tripod   # joint names in it; angle in radians, revolutions = angle / 2 pi
  right_joint: right_tripod # the right tripod's shaft angle in the legs' JointState
  pair_tolerance: 0.25      # left/right stamps this fraction of the frame interval apart are a pair:
                            # synchronised cameras are ms apart; a quarter refuses the neighbour frame

video:                      # annotated.mp4: H.264 (yuv420p) that browsers play
  min_fps: 2.0              # played at the clip's rate held in [min, max]: half a second a frame
  max_fps: 10.0             # reads the banner; a 1 fps rover clip plays at 2, a 30 fps video at 10
  crf: 20                   # x264 quality (23 its default): keeps 1-px boxes and small text sharp

limits:                     # bounds on every input, checked before it is parsed or believed
  max_yaml_bytes: 1048576   # clip.yaml, calibration.yaml, a config: the default config is 12 KB
  max_yaml_nodes: 10000     # values once aliases are expanded: the default config has 371
  max_nesting: 32           # JSON / YAML depth: our formats nest 6 deep at most (truth.json)
  max_json_bytes: 67108864  # truth.json: a mission (4,000 frames, thesis 4.2.1) of synth scenes is 22-55 MB
  max_json_elements: 4000000  # values in one JSON document: that truth has 1.1-2.7 M
  max_checkpoint_bytes: 67108864  # 256 tracks are 1.1 MB; 100,000 pending odometry rows 15 MB
  max_image_bytes: 16777216 # one encoded image: 640x480 BGR stored uncompressed is 0.92 MB
  max_image_pixels: 8388608 # a clip's or calibration's image size: the StereoPi's IMX219 is 3280x2464
  max_clip_frames: 1000000  # frames.csv rows: a 6-hour walking cycle filmed at 30 fps is 648,000
  max_log_rows: 1200000     # odometry.csv / imu.csv rows: 6 hours of IMU at 50 Hz is 1.08 M (67 MB)
  max_clock_s: 4294967296.0 # |t_s|: 2^32 s, a clock of seconds since 1970 runs until 2106
  max_frame_step_s: 21600.0 # between two frames: a walking day pauses 5.25 h to charge (thesis 4.2.1)
  max_log_lead_s: 80.0      # log rows after their frame: 6 s to take and send a pair + 73 s to process
  max_camera_fps: 120.0     # frame numbers advance at most this fast: the camera's fastest mode
  max_leg_rev_per_s: 5.0    # a leg's top speed: the Zebro walks at ~0.4 rev/s; 5 rev/s is 0.7 m/s
  leg_rev_jitter: 0.05      # revolutions a row may differ beyond that speed: the hall sensor's jitter
  max_leg_revolutions: 1000000.0  # |cumulative revolutions|: a mission's 200 m is 1,430
  max_gyro_rad_s: 34.9      # per axis: 2000 deg/s, the widest full scale of a MEMS gyro
  max_accel_m_s2: 235.4     # per axis: 24 g, the widest full scale of a MEMS accelerometer
