# OGM -> PGBM with the reference implementation's laser: 360 beams at 1 deg, 10 m.
# Any field of ogm2pgbm_jax.pgbm.PgbmConfig may be set here; the rest keep their defaults.
# Use: ogm2pgbm MAP.yaml --config reference_laser
lidar:
  num_beams: 360
  fov_deg: 360
  range_max: 10.0
  name: reference_360
robot_radius: 0.2        # m
motion_max_distance: 0.2 # m   (Cartographer's motion filter)
motion_max_angle_deg: 1.0
num_range_data: 90       # scans per submap (each submap ends with 2 x 90)
