# Graph-based localizer for real logs: odometry that drifts with distance, scans far apart.
# The defaults (gbl.yaml) trust the simulator's odometry (1 % of the distance, 0.1 deg per
# node) and search 0.15 m / 4 deg around each prediction; real wheel odometry drifts a few
# percent and a few degrees per metre, slips now and then, and with a node every scan
# 0.5-1 m apart the window then bends away from the map.  Here the odometry factors allow
# 1 cm + 6 % of the distance and 0.02 rad + 10 % of the turn + 0.04 rad per metre (about
# twice the wheel odometry of ogm2pgbm_jax.sim.odometry) and the correlative search covers
# 0.3 m / 15 deg (a slip of 10 deg); everything else is gbl.yaml's.  Chosen on the Intel log
# only (with that odometry, and with 10 % of its steps slipping by a further 10 deg); ACES
# held out: see the README.  `localize` picks it for a differential robot.
# Use: localize --method gbl --gbl-config gbl_logs
odom_sigma_xy: [0.01, 0.06]
odom_sigma_yaw: [0.02, 0.10]
odom_sigma_yaw_per_m: 0.04
csm_xy: 0.3
csm_yaw_deg: 15.0
