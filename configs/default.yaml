# OPAL default configuration: the thesis' values (DESIGN.md table, thesis table 6.2, 4.2.1).
# Every key is optional; a missing key keeps its default, an unknown key is an error.
# Override single values on the command line: opal ... --set stereo.block_size=7

camera:                     # SHRIMP stereo pair, OPAL-INT-04
  image_width_px: 640
  image_height_px: 480
  hfov_rad: 1.1344640137963142   # 65 degrees
  baseline_m: 0.040
  height_m: 0.10            # low perspective: 10 cm above the ground
  pitch_rad: 0.0            # about rover +y, positive looks down
  roll_rad: 0.0             # about rover +x

preprocess:                 # thesis 6.2: bilateral filter, then CLAHE (OPAL-FUN-02)
  bilateral_diameter_px: 5
  bilateral_sigma_color: 25.0
  bilateral_sigma_space_px: 5.0
  clahe_clip_limit: 2.0
  clahe_tile_grid: 8

roi:                        # thesis 6.4: Canny horizon cut with a 30 px margin
  horizon_margin_px: 30
  canny_low: 50.0
  canny_high: 150.0
  side_margin_px: 8
  bottom_fraction: 0.125    # table 6.1: the bottom 12.5 % is removed

stereo:                     # thesis table 6.2 (StereoSGBM) and its WLS post-filter
  min_disparity: 0
  num_disparities: 96
  block_size: 5
  p1_per_block_area: 8      # P1 = 8 * blockSize^2
  p2_per_block_area: 64     # P2 = 64 * blockSize^2
  disp12_max_diff: 0
  uniqueness_ratio: 5
  speckle_window_size: 0
  speckle_range: 0
  pre_filter_cap: 0
  mode: HH                  # SGBM | HH | SGBM_3WAY | HH4
  wls_lambda: 8000.0
  wls_sigma_color: 1.5
  wls_min_confidence: 0.5   # WLS values below this confidence stay invalid

stereo_error:               # sigma_z = k * z^2 / (f * b), thesis eq. 7.3 (4.8 cm at 0.486 m)
  k_px: 4.08

classify:                   # thesis 6.8 and 6.9
  obstacle_height_m: 0.030  # OPAL-FUN-03
  histogram_bin_m: 0.01
  histogram_min_points: 100

zones:                      # thesis 4.2.1, judged on distance - sigma_margin * sigma
  stop_m: 0.534
  danger_m: 0.486
  blind_m: 0.346
  corridor_half_width_m: 0.15
  sigma_margin: 2.0
