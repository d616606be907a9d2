# Graph-based localizer for real logs: drifting odometry, scans far apart, maps from the log.
# The defaults (gbl.yaml) trust the simulator's odometry (1 % of the distance, 0.1 deg per
# node); real wheel odometry drifts a few percent and a few degrees per metre, and with a
# node every scan 0.5-1 m apart the window then bends away from the map.  Here the odometry
# factors allow 1 cm + 6 % of the distance and 0.01 rad + 6 % of the turn + 0.04 rad per
# metre (about twice the wheel odometry of ogm2pgbm_jax.sim.odometry).
# No local map: it is there for furniture and debris a BIM lacks; a map built from the log
# already holds them, and with nodes 1 m apart the window's own scans then pull the newest
# node back along a featureless corridor (ACES: 1.1 m behind after 10 m, one run lost).
# GMCL's offers after the hand-off (offer_check 1.3): on a map from the log GMCL's confidence
# is trustworthy, and one Intel run that GMCL handed off at a look-alike place 20 m off is
# then brought back once GMCL finds the truth (off in gbl.yaml: in disaster worlds GMCL is
# confidently wrong).
# The free-space check, the faster verification of a lost pose and the recent-score rule
# (free_space, verify_lost, verify_early, verify_recent) are off here: they came after the
# logs were measured and were not tried on them.
# Everything else is gbl.yaml's.  Chosen on the Intel log; the local map was switched off
# after that failure on ACES (README, "Real logs").  Odometry that slips by 10 deg or more
# (ACES's own) needs a wider correlative search (csm_xy 0.3, csm_yaw_deg 15), which loses
# more runs with ordinary odometry.
# `localize` picks it for a differential robot.
# Use: localize --method gbl --gbl-config gbl_logs
odom_sigma_xy: [0.01, 0.06]
odom_sigma_yaw: [0.01, 0.06]
odom_sigma_yaw_per_m: 0.04
local_map: false
offer_check: 1.3
free_space: 0.0
verify_lost: 0.0
verify_early: 0.0
verify_recent: 0.0
